"""Learning curves drawn from run folders (never from numbers typed by hand)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mbrl_lib.experiments.run_folder import read_metrics

BOOK_STYLE = Path(__file__).with_name("book.mplstyle")
"""The book's matplotlib style (``plt.style.use(BOOK_STYLE)``): font sizes that stay readable at
the width of the book's text column, a light grid, one look for every chapter."""

METHOD_COLORS = {
    # planners (chapters 03, 05, 07 and 08)
    "random shooting": "tab:gray",
    "CEM, 2 iterations": "tab:orange",
    "CEM, 4 iterations": "tab:red",
    "CEM": "tab:red",  # the assignment's CEM, 4 iterations
    "iCEM": "tab:blue",
    "MPPI": "tab:green",
    "PETS-style (Gaussian, TS-inf)": "tab:purple",
    # the policy learners of chapter 06 (the rollout length k of MBPO)
    "SAC (k = 0)": "tab:olive",
    "Dyna-style (k = 1)": "tab:cyan",
    "MBPO (k = 10)": "tab:brown",
}
"""One colour per method, the same in every chapter that draws it (a reader who met CEM in red in
chapter 05 finds it red in chapter 08). Colours that no method owns (blue, pink, black) are left
for the other lines of a figure: data, targets, bands."""

MIN_SCREEN_TEXT_PX = 11.0
"""The smallest text a figure of the book may show on screen, in CSS pixels, at any window
width (the browser test measures it; the book's script keeps phone figures at least this)."""


def _book_style_settings() -> dict[str, str]:
    """``key: value`` pairs of :data:`BOOK_STYLE`, comments dropped."""
    settings = {}
    for line in BOOK_STYLE.read_text().splitlines():
        key, sep, value = line.split("#")[0].partition(":")
        if sep:
            settings[key.strip()] = value.strip()
    return settings


def book_style_smallest_font() -> float:
    """The smallest font size (pt) :data:`BOOK_STYLE` sets: the size every figure's smallest text
    has, which the tests hold chapters to and measure on screen."""
    return min(float(v) for k, v in _book_style_settings().items()
               if k.endswith("size") and "figsize" not in k)


def book_figure_least_scale() -> float:
    """The least shown / drawn width at which a figure saved in :data:`BOOK_STYLE` keeps its
    smallest text at :data:`MIN_SCREEN_TEXT_PX`: that text is ``pt / 72 * savefig.dpi`` pixels
    tall as drawn (10.5 pt at 100 dpi: 14.6 px, so a figure may shrink to 0.754 of its width).

    >>> round(book_figure_least_scale(), 3)
    0.754
    """
    dpi = float(_book_style_settings()["savefig.dpi"])
    return MIN_SCREEN_TEXT_PX / (book_style_smallest_font() / 72 * dpi)


def draw_gaussian_ellipse(ax, mean, std, **style):
    """Draw the 1-sigma ellipse of a 2-D diagonal Gaussian on ``ax``: axis-aligned, half-axes ``std``.

    ``mean`` and ``std`` are length-2 sequences or tensors; ``style`` goes to matplotlib's
    ``Ellipse`` (``fill=False`` unless given). Returns the patch.
    """
    from matplotlib.patches import Ellipse

    mean, std = [float(v) for v in mean], [float(v) for v in std]
    style.setdefault("fill", False)
    return ax.add_patch(Ellipse((mean[0], mean[1]), 2 * std[0], 2 * std[1], **style))


LABELS = {
    "eval_return": "evaluation return (mean over episodes)",
    "dynamics_loss": "dynamics loss (normalized MSE)",
    "train_return": "return of the collected episodes",
    "env_steps": "environment steps",
    "iteration": "iteration",
}


def _label_of(run_dir: Path) -> str:
    import yaml

    from mbrl_lib.experiments.run_lock import holder

    under_way = ", under way" if holder(run_dir) is not None else ""   # read without waiting
    cfg_path = run_dir / "config.yaml"
    if cfg_path.exists():
        cfg = yaml.safe_load(cfg_path.read_text())
        return f"{cfg.get('name', run_dir.name)} (seed {cfg.get('seed')}{under_way})"
    return run_dir.name + (" (under way)" if under_way else "")


def plot_runs(
    run_dirs: Sequence[str | Path],
    metric: str = "eval_return",
    x: str = "iteration",
    labels: Sequence[str] | None = None,
    title: str | None = None,
    ax=None,
    band: bool = True,
):
    """Draw ``metric`` against ``x`` for each run folder; returns the matplotlib Axes.

    With ``band`` and a ``<metric>_std`` column, a shaded band shows +- one standard deviation
    over the evaluation episodes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    labels = list(labels) if labels is not None else [_label_of(Path(d)) for d in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError(f"plot_runs: {len(run_dirs)} run folders but {len(labels)} labels")
    for run_dir, label in zip(run_dirs, labels, strict=True):
        path = Path(run_dir) / "metrics.csv"
        if not path.exists():
            raise FileNotFoundError(f"plot_runs: {path} does not exist; is {run_dir} a run folder?")
        rows = read_metrics(path)
        if rows and metric not in rows[0]:
            raise ValueError(f"plot_runs: {path} has no column {metric!r}; it has {sorted(rows[0])}")
        xs = np.array([r[x] for r in rows])
        ys = np.array([r[metric] for r in rows])
        keep = ~np.isnan(ys)
        (line,) = ax.plot(xs[keep], ys[keep], marker="o", ms=3, label=label)
        std_key = f"{metric}_std"
        if band and rows and std_key in rows[0]:
            sd = np.array([r[std_key] for r in rows])[keep]
            ax.fill_between(xs[keep], ys[keep] - sd, ys[keep] + sd, color=line.get_color(), alpha=0.15)
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.set_title(title or f"{LABELS.get(metric, metric)} per {LABELS.get(x, x)}")
    if len(run_dirs) > 1:
        ax.legend()
    ax.grid(alpha=0.3)
    return ax


def plot_model_loss(run_dirs: Sequence[str | Path], labels: Sequence[str] | None = None, ax=None, title=None):
    """Dynamics training loss against gradient step (all iterations chained) per run folder."""
    import csv

    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    labels = list(labels) if labels is not None else [_label_of(Path(d)) for d in run_dirs]
    for run_dir, label in zip(run_dirs, labels, strict=True):
        with (Path(run_dir) / "model_loss.csv").open() as f:
            losses = [float(r["loss"]) for r in csv.DictReader(f)]
        ax.plot(np.arange(1, len(losses) + 1), losses, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("training loss (MSE on normalized state changes)")
    ax.set_title(title or "Dynamics model training loss")
    if len(run_dirs) > 1:
        ax.legend()
    ax.grid(alpha=0.3, which="both")
    return ax


def _save_png(fig, path: Path) -> None:
    """Write the figure to a temporary file, then rename it over ``path``: a full disk leaves
    the previous plot whole and no temporary file behind."""
    import os

    from mbrl_lib.experiments.run_folder import writing

    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with writing(path):
            fig.savefig(tmp, dpi=100, format="png")
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_run_plots(run_dir: str | Path) -> list[Path]:
    """Redraw a run's own plots into ``<run_dir>/plots``; returns the files written.

    Figures are drawn on their own Agg canvas: the caller's matplotlib backend (a notebook's
    inline backend, say) is left alone.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def new_axes():
        fig = Figure(figsize=(6, 4))
        FigureCanvasAgg(fig)
        return fig, fig.add_subplot()

    run_dir = Path(run_dir)
    out = run_dir / "plots"
    out.mkdir(exist_ok=True)
    written = []
    rows = read_metrics(run_dir / "metrics.csv") if (run_dir / "metrics.csv").exists() else []
    if rows and any(not np.isnan(r["eval_return"]) for r in rows):
        fig, ax = new_axes()
        plot_runs([run_dir], "eval_return", ax=ax, title=f"{_label_of(run_dir)}: evaluation return")
        fig.tight_layout()
        _save_png(fig, out / "eval_return.png")
        written.append(out / "eval_return.png")
    if (run_dir / "model_loss.csv").exists() and (run_dir / "model_loss.csv").stat().st_size > 30:
        fig, ax = new_axes()
        plot_model_loss([run_dir], ax=ax, title=f"{_label_of(run_dir)}: dynamics training loss")
        fig.tight_layout()
        _save_png(fig, out / "model_loss.png")
        written.append(out / "model_loss.png")
    return written
