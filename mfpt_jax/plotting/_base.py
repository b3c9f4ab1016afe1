"""What every figure family shares: the figure class, names, colours, `save`."""

from __future__ import annotations

import io
import os
from typing import Any

from matplotlib.figure import Figure

NAMES = {
    "q_learning": "Q-learning",
    "mfpt_q": "MFPT-Q",
    "dyna_q": "Dyna-Q",
    "mfpt_dyna": "MFPT-DYNA",
    "prioritized_sweeping": "prioritized sweeping",
    "mfpt_q_sized": "MFPT-Q (plan_every S/2)",
    "mfpt_dyna_sized": "MFPT-DYNA (plan_every S/2)",
}
COLORS = {
    "q_learning": "tab:blue",
    "dyna_q": "tab:orange",
    "prioritized_sweeping": "tab:purple",
    "mfpt_q": "tab:green",
    "mfpt_dyna": "darkgreen",
    "mfpt_q_sized": "tab:red",
    "mfpt_dyna_sized": "darkred",
}
LABELS = {
    "compute_time_s": "compute time to optimal [s]",
    "iterations_to_optimal": "iterations to optimal",
    "trials": "trials to optimal",
    "backups": "planning backups",
    "paper_iterations": "iterations (paper criterion)",
    "training_time_s": "training time [s]",
}
Q_FAMILY = ("q_learning", "mfpt_q", "mfpt_q_sized")
DYNA_FAMILY = ("dyna_q", "mfpt_dyna", "mfpt_dyna_sized", "prioritized_sweeping")
MFPT_CLIP = 600.0  # the paper's colour-scale clip of Fig. 1
OBSTACLE = "0.55"
INLINE_DPI = 100


class InlineFigure(Figure):
    """A matplotlib `Figure` that shows itself as a PNG in Jupyter.

    Figures built without pyplot have no notebook formatter of their own; this one
    has `_repr_png_`, so it renders inline in a fresh kernel (as the last expression
    of a cell, or through `IPython.display.display`), with or without
    `%matplotlib inline`.
    """

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        self.savefig(buf, format="png", dpi=INLINE_DPI, bbox_inches="tight")
        return buf.getvalue()


def new_figure(figsize: tuple[float, float]) -> InlineFigure:
    """An empty `InlineFigure` with constrained layout."""
    return InlineFigure(figsize=figsize, layout="constrained")


def _fig(
    nrows: int = 1,
    ncols: int = 1,
    size: tuple[float, float] = (5.0, 3.6),
    **kw: Any,
) -> tuple[InlineFigure, Any]:
    fig = new_figure((size[0] * ncols, size[1] * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save(fig: Figure, path: str | os.PathLike[str], dpi: int = 110) -> str:
    """Writes a figure (format by the file name) and creates its folder.

    Returns:
      The path written, as a string.
    """
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
