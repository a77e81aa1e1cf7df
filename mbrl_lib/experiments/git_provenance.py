"""Which code made a run: the library's git commit, whether it had uncommitted edits, and which
of a list of files changed since a commit (edits that cannot reach a result left out).

The report prefers a run's behavioural fingerprint (:mod:`mbrl_lib.experiments.fingerprint`);
the file lists here stand in where no fingerprint can be compared.
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[2]
"""The checkout the library runs from."""


def _git(*args: str, root: Path = _ROOT) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=5)
        return out.stdout if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _git_commit() -> str | None:
    out = _git("rev-parse", "HEAD")
    return (out.strip() or None) if out is not None else None


def code_version() -> dict[str, Any]:
    """The library's git commit and whether its tracked files differ from it (None: not a checkout).

    Taken when a run STARTS: the code that runs is the code of that moment, whatever is
    committed by the time the run finishes.
    """
    status = _git("status", "--porcelain", "--untracked-files=no", "--", "mbrl_lib")
    return {"git_commit": _git_commit(),
            "git_dirty": None if status is None else bool(status.strip())}


def changed_since(commit: str | None, paths: tuple[str, ...], root: Path = _ROOT,
                  until: str | None = None) -> list[str] | None:
    """Files under ``paths`` (relative to the repository at ``root``, by default the library's
    checkout) whose code differs between ``commit`` and the checked-out tree, or the commit
    ``until`` when given; None when that cannot be told (no git, or an unknown commit).

    Files added since are left out: a file that did not exist when the run was made cannot
    have changed it, and code that starts using one changes an existing file, which counts.
    So are files whose change cannot reach a result (:func:`same_code`: comments, docstrings
    and layout of Python; comments and layout of YAML). Any other change counts, including
    ones that happen not to change a number: telling those apart would need the run again.
    """
    if not commit:
        return None
    target = () if until is None else (until,)
    out = _git("diff", "--name-only", "--diff-filter=a", commit, *target, "--", *paths, root=root)
    if out is None:
        return None
    changed = []
    for name in (line for line in out.splitlines() if line.strip()):
        old = _git("show", f"{commit}:{name}", root=root)
        if until is None:
            new = (root / name).read_text() if (root / name).exists() else None
        else:
            new = _git("show", f"{until}:{name}", root=root)
        if old is None or new is None or not same_code(name, old, new):
            changed.append(name)
    return changed


def same_code(name: str, old: str, new: str) -> bool:
    """Whether two versions of file ``name`` differ at most in what cannot change a result.

    Python: equal syntax trees once every bare string statement (docstrings, field docstrings)
    is dropped; comments, blank lines and line breaks never reach the tree. YAML: equal parsed
    values. Anything else, or a file that does not parse: equal text only.

    >>> same_code("a.py", "def f(x):\\n    'Doc.'\\n    return x  # why", "def f(x):\\n    return (x)")
    True
    >>> same_code("a.py", "def f(x):\\n    return x", "def f(x):\\n    return -x")
    False
    >>> same_code("c.yaml", "lr: 0.001  # the assignment's", "lr: 1.0e-3")
    True
    """
    if old == new:
        return True
    if name.endswith(".py"):
        try:
            return _python_code(old) == _python_code(new)
        except SyntaxError:
            return False
    if name.endswith((".yaml", ".yml")):
        import yaml

        try:
            return yaml.safe_load(old) == yaml.safe_load(new)
        except yaml.YAMLError:
            return False
    return False


def _python_code(source: str) -> str:
    """The syntax tree of ``source`` without its bare string statements, as text (no line numbers)."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody"):
            body = getattr(node, field, None)
            if isinstance(body, list) and body and all(isinstance(b, ast.stmt) for b in body):
                kept = [b for b in body if not (isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                                                and isinstance(b.value.value, str))]
                setattr(node, field, kept or [ast.Pass()])
    return ast.dump(tree)


__all__ = ["changed_since", "code_version", "same_code"]
