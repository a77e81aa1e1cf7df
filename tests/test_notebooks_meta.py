"""Conventions every notebook chapter keeps (checked without executing them)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def cells(path: Path) -> list[dict]:
    return json.loads(path.read_text())["cells"]


def source(cell: dict) -> str:
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def test_there_are_notebooks_and_all_are_in_the_toc():
    toc = (ROOT / "_toc.yml").read_text()
    assert NOTEBOOKS
    for nb in NOTEBOOKS:
        assert f"notebooks/{nb.stem}" in toc, f"{nb.name} is not listed in _toc.yml"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_colab_install_cell_points_at_the_books_repository(nb):
    # "Open in Colab" opens the notebook from the repository in _config.yml; its first code
    # cell must install the library from that same repository.
    url = yaml.safe_load((ROOT / "_config.yml").read_text())["repository"]["url"].rstrip("/")
    first_code = next(source(c) for c in cells(nb) if c["cell_type"] == "code")
    found = re.findall(r"git\+(https://[^\s\"']+)", first_code)
    assert found, f"{nb.name}: the first code cell does not install mbrl_lib from git"
    assert all(u.rstrip("/") == url for u in found), (
        f"{nb.name}: installs from {found}, but _config.yml's repository.url is {url}; "
        "change both together")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_chapter_has_exercises_with_solutions_in_dropdowns(nb):
    text = "\n".join(source(c) for c in cells(nb) if c["cell_type"] == "markdown")
    if nb.stem.startswith("00_"):
        pytest.skip("the getting-started tour has no exercises")
    assert "## Exercises" in text, f"{nb.name} has no Exercises section"
    assert ":class: dropdown" in text, f"{nb.name}: solutions should be hidden in dropdowns"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_outputs_are_committed(nb):
    code = [c for c in cells(nb) if c["cell_type"] == "code"]
    executed = [c for c in code if c.get("execution_count") is not None]
    assert len(executed) == len(code), (
        f"{nb.name}: {len(code) - len(executed)} code cells have no stored output; run "
        "`make notebooks`")
