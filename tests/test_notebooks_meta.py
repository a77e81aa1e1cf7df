"""Conventions every notebook chapter keeps (checked without executing them)."""

from __future__ import annotations

import ast
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from mbrl_lib.experiments.plots import book_style_smallest_font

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
def test_set_up_is_one_hidden_first_cell(nb):
    # Readers meet the lesson, not 40 lines of imports: the set-up is the first code cell,
    # folded away ("hide-input"), and no later cell imports the library's modules again.
    code = [c for c in cells(nb) if c["cell_type"] == "code"]
    first = code[0]
    assert "hide-input" in first.get("metadata", {}).get("tags", []) or "remove-input" in first.get(
        "metadata", {}
    ).get("tags", []), f"{nb.name}: the first code cell (the set-up) should be tagged hide-input"
    # No cell installs the library from a git URL: the book has no public repository yet
    # (book/setup.md says how to install it on Colab once repository.url is set).
    for i, c in enumerate(code):
        assert not re.search(r"pip.*install.*git\+", source(c)), (
            f"{nb.name}: code cell {i} installs mbrl_lib from git")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_nbval_markers_are_tags_not_comments(nb):
    # nbval reads cell tags (nbval-check-output, ...); "# NBVAL_..." comments would show in the
    # code the reader sees.
    for i, c in enumerate(cells(nb)):
        if c["cell_type"] == "code":
            assert "NBVAL_" not in source(c), (
                f"{nb.name}: cell {i} has an NBVAL comment; use the nbval-* cell tag instead")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_figure_output_has_a_caption(nb):
    # A code cell that outputs an image gets a numbered caption from its metadata
    # (mystnb.figure.caption and .name); the browser test checks that it renders.
    for i, c in enumerate(cells(nb)):
        if c["cell_type"] != "code":
            continue
        images = [o for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
        if not images:
            continue
        figure = c.get("metadata", {}).get("mystnb", {}).get("figure", {})
        assert figure.get("caption") and figure.get("name"), (
            f"{nb.name}: cell {i} outputs a figure without mystnb.figure caption and name")
        assert len(images) == 1, (
            f"{nb.name}: cell {i} outputs {len(images)} figures under one caption; split it")


SOURCE_REFERENCES = re.compile(
    r"\b(first|second) text\b|\bsection \d+(\.\d+)* of the\b|\beq\. \(\d+\) of\b",
    re.IGNORECASE)


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_no_references_the_reader_cannot_follow(nb):
    # The book restates what it uses from the two assignments; it never sends the reader to
    # "section 3.4 of the second text" or "eq. (8) of ...".
    for i, c in enumerate(cells(nb)):
        if c["cell_type"] == "markdown":
            m = SOURCE_REFERENCES.search(source(c))
            assert m is None, f"{nb.name}: markdown cell {i} says '{m.group(0)}'"


# A chapter is its notebook, plus a second page (notebooks/NN_*.ipynb, a section of NN in the
# toc) where the chapter is too long for one page.
CHAPTERS = sorted({nb.stem[:2] for nb in NOTEBOOKS})


def chapter_pages(chapter: str) -> list[Path]:
    return [nb for nb in NOTEBOOKS if nb.stem[:2] == chapter]


def test_a_chapters_second_page_is_a_section_of_it_in_the_toc():
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    sections = {entry["file"]: [s["file"] for s in entry.get("sections", [])]
                for part in toc["parts"] for entry in part["chapters"]}
    for chapter in CHAPTERS:
        pages = [f"notebooks/{nb.stem}" for nb in chapter_pages(chapter)]
        assert len(pages) <= 2, f"chapter {chapter} has {len(pages)} notebooks: {pages}"
        if len(pages) == 2:
            chapter_file = [p for p in pages if p in sections]   # the second page is no chapter of its own
            assert len(chapter_file) == 1 and sections[chapter_file[0]] == [p for p in pages if p not in chapter_file], (
                f"chapter {chapter}: the second of {pages} should be listed as the first's section in _toc.yml")


@pytest.mark.parametrize("chapter", [c for c in CHAPTERS if c != "00"])
def test_chapter_has_exercises_with_solutions_in_dropdowns(chapter):
    # on one of its pages (the getting-started tour, chapter 00, has none)
    text = "\n".join(source(c) for nb in chapter_pages(chapter) for c in cells(nb) if c["cell_type"] == "markdown")
    assert "## Exercises" in text, f"chapter {chapter} has no Exercises section"
    assert ":class: dropdown" in text, f"chapter {chapter}: solutions should be hidden in dropdowns"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_outputs_are_committed(nb):
    code = [c for c in cells(nb) if c["cell_type"] == "code"]
    executed = [c for c in code if c.get("execution_count") is not None]
    assert len(executed) == len(code), (
        f"{nb.name}: {len(code) - len(executed)} code cells have no stored output; run "
        "`make notebooks`")


PAGE_WIDTH = 88
"""Characters of a monospace output line that fit the book's content column at 1280 px."""


def visible_text_outputs(cell: dict) -> list[str]:
    """The text a reader sees printed under a cell: its streams and plain-text results (not
    those with a rich form, which render as tables or figures); none for a removed cell."""
    if {"remove-cell", "remove-output"} & set(cell["metadata"].get("tags", [])):
        return []
    texts = []
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream":
            texts.append("".join(out["text"]))
        elif "data" in out and "text/plain" in out["data"] and not (
                set(out["data"]) & {"image/png", "text/html", "text/markdown",
                                     "application/vnd.jupyter.widget-view+json"}):
            texts.append("".join(out["data"]["text/plain"]))
    return texts


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_outputs_are_quiet_and_fit_the_page(nb):
    # no traceback, no "nan +- nan", no printed line wider than the page (it would scroll)
    wide, nans = [], []
    for i, cell in enumerate(c for c in cells(nb) if c["cell_type"] == "code"):
        assert not any(o.get("output_type") == "error" for o in cell.get("outputs", [])), f"{nb.name}: a traceback"
        for text in visible_text_outputs(cell):
            wide += [(i, len(line), line[:60]) for line in text.splitlines() if len(line) > PAGE_WIDTH]
            nans += [line for line in text.splitlines() if "nan +- nan" in line or "nan ± nan" in line]
    assert not nans, f"{nb.name}: {nans[:3]}"
    assert not wide, f"{nb.name}: {len(wide)} output lines wider than {PAGE_WIDTH} characters: {wide[:4]}"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_glued_text_renders_as_written(nb):
    """myst-nb shows a {glue:text} value by reading its text/plain repr back as a Python literal
    and does not parse Markdown in it: "1,200" would show as "(1, 200)" and `code` with its
    backticks. Every glued value must be a plain scalar when read back, and free of backticks."""
    for i, cell in enumerate(cells(nb)):
        for out in cell.get("outputs", []):
            text = out.get("data", {}).get("application/papermill.record/text/plain")
            if text is None:
                continue
            name = out.get("metadata", {}).get("scrapbook", {}).get("name")
            text = "".join(text) if isinstance(text, list) else text
            try:
                value = ast.literal_eval(text)
            except (ValueError, SyntaxError):
                value = text   # shown as it is
            assert isinstance(value, str | int | float), f"{nb.name} cell {i}: glue {name!r} shows as {value!r}"
            assert "`" not in str(value), f"{nb.name} cell {i}: glue {name!r} has backticks, shown literally"


def test_make_test_runs_every_notebook_once_and_chapter_01_strictly():
    # make test names the notebooks itself (longest first, for the two workers): a notebook
    # added later must still run, each runs once, in the one session beside the unit tests and
    # the docstrings' examples.
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    dry = subprocess.run(["make", "-s", "-n", "test-checks"], cwd=ROOT, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "HOME": str(ROOT)}, timeout=60)
    assert dry.returncode == 0, dry.stderr
    runs = [line for line in dry.stdout.replace("\\\n", " ").splitlines() if "pytest" in line]
    assert len(runs) == 1, runs
    session = runs[0]
    assert "--nbval-lax" in session and "--doctest-modules" in session and session.rstrip().endswith("tests mbrl_lib")
    in_session = re.findall(r"notebooks/(\w+)\.ipynb", session)
    assert sorted(in_session) == [nb.stem for nb in NOTEBOOKS]   # each once
    assert "-n 2" in session and "--dist loadfile" in session


def test_chapter_01_is_checked_as_strictly_as_nbval_would():
    # --nbval-lax compares a cell's outputs only where the cell is tagged nbval-check-output;
    # --nbval compares every cell but those tagged nbval-ignore-output. With every code cell of
    # chapter 01 (both its pages) carrying one of the two, the lax session checks it exactly as
    # --nbval would. Ignored: the interactive explorer (its widget state) and each page's run-time
    # cell, nothing else.
    pages = sorted((ROOT / "notebooks").glob("01_*.ipynb"))
    assert [p.stem for p in pages] == ["01_dependence_at_work", "01_simulation_lemma"], pages
    ignored = []
    for nb in pages:
        for i, c in enumerate(c for c in cells(nb) if c["cell_type"] == "code"):
            tags = set(c["metadata"].get("tags", []))
            assert len(tags & {"nbval-check-output", "nbval-ignore-output"}) == 1, (
                f"code cell {i} of {nb.name} needs exactly one of nbval-check-output / nbval-ignore-output: {sorted(tags)}")
            if "nbval-ignore-output" in tags:
                ignored.append(source(c).splitlines()[0])
    assert len(ignored) == 3 and sum(line.startswith("def explore(") for line in ignored) == 1, ignored
    assert sum("How long the chapter took" in line for line in ignored) == 2, ignored


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_each_chapter_states_its_run_time_computed_not_typed(nb):
    # The line under the title glues the time the chapter's last cell measured since its set-up
    # cell started the clock; no number is typed.
    all_cells = cells(nb)
    head = source(all_cells[0])
    assert head.startswith("# ") and "{glue:text}`chapter_run_time` on 2 CPU cores" in head.split("\n\n")[1], (
        f"{nb.name}: the line under the title should state the run time (glue chapter_run_time)")
    code = [c for c in all_cells if c["cell_type"] == "code"]
    assert "CHAPTER_START = time.perf_counter()" in source(code[0]), f"{nb.name}: the set-up cell starts the clock"
    last = code[-1]
    assert last is all_cells[-1] and re.search(r'glue(_text)?\("chapter_run_time"', source(last)) and "CHAPTER_START" in source(last)
    assert {"remove-cell", "nbval-ignore-output"} <= set(last["metadata"].get("tags", []))
    assert not any(re.search(r"chapter (executed in|run time)", source(c)) for c in code[:-1])


SMALL_FONT = re.compile(r"fontsize\s*=\s*(\d+(?:\.\d+)?|[\"'](?:xx-small|x-small|small|smaller)[\"'])")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_figures_use_the_book_style_and_no_smaller_text(nb):
    # One look for every chapter: the set-up cell applies the book's style, and no cell asks for
    # text smaller than the style's smallest (about 13 px on screen in a 7-inch figure)
    code = [c for c in cells(nb) if c["cell_type"] == "code"]
    assert "plt.style.use(BOOK_STYLE)" in source(code[0]), f"{nb.name}: the set-up cell applies BOOK_STYLE"
    smallest = book_style_smallest_font()
    for i, c in enumerate(code):
        assert "rcParams.update" not in source(c), f"{nb.name} code cell {i}: set the style in book.mplstyle"
        for m in SMALL_FONT.finditer(source(c)):
            size = m.group(1)
            assert not size[0].isalpha() and size[0] not in "\"'" and float(size) >= smallest, (
                f"{nb.name} code cell {i}: {m.group(0)} is smaller than the book style's {smallest:g} pt")


def test_the_librarys_plots_ask_for_no_smaller_text():
    text = (ROOT / "mbrl_lib" / "experiments" / "plots.py").read_text()
    smallest = book_style_smallest_font()
    for m in SMALL_FONT.finditer(text):
        assert m.group(1)[0].isdigit() and float(m.group(1)) >= smallest, m.group(0)
