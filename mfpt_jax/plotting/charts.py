"""Curves and bars: scaling with the number of states (paper Fig. 3 and 5),
training time (Fig. 7), optimality gap against iterations, per-algorithm bars."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from mfpt_jax.plotting._base import (
    COLORS,
    DYNA_FAMILY,
    LABELS,
    NAMES,
    Q_FAMILY,
    _fig,
)

# -- scaling curves (Fig. 3 and 5) ---------------------------------------------


def scaling(
    summary: Sequence[dict],
    metric: str = "iterations_to_optimal",
    algorithms: Sequence[str] = Q_FAMILY,
    *,
    x: str = "num_states",
    ax=None,
    title: str | None = None,
):
    """Median (line) and interval (band) of `metric` against `x`, log-log.

    Args:
      summary: rows of `experiments.summarize` (fields m, m_lo, m_hi).
      metric: which figure to plot.
      algorithms: one line each; MFPT variants are drawn thick and green.
      ax: draw into this Axes (a new Figure otherwise).

    Returns:
      The Figure.
    """
    if ax is None:
        fig, axes = _fig()
        ax = axes[0, 0]
    for alg in algorithms:
        pts = sorted(
            (
                s
                for s in summary
                if s.get("algorithm") == alg
                and s.get(metric) is not None
                and math.isfinite(s[metric])
            ),
            key=lambda s: s[x],
        )
        if not pts:
            continue
        xs = np.array([s[x] for s in pts], float)
        med = np.array([s[metric] for s in pts], float)
        lo = np.array([s.get(metric + "_lo", np.nan) for s in pts], float)
        hi = np.array([s.get(metric + "_hi", np.nan) for s in pts], float)
        thick = alg.startswith("mfpt")
        color = COLORS.get(alg)
        ax.plot(
            xs,
            med,
            "o-",
            lw=3.0 if thick else 1.5,
            ms=4,
            color=color,
            label=NAMES.get(alg, alg),
        )
        ax.fill_between(xs, lo, hi, color=color, alpha=0.2, lw=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())  # no overlapping 2x10^2 labels
    _label_short_log_axis(ax)
    ax.set_xlabel("number of states" if x == "num_states" else x)
    ax.set_ylabel(LABELS.get(metric, metric))
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    return ax.figure


def _label_short_log_axis(ax: Any) -> None:
    """A log x axis spanning under ~2.5 decades gets ticks at 1, 2 and 5 times
    the powers of ten, labelled as plain numbers (else it may show one label)."""
    xs = [x for line in ax.lines for x in np.asarray(line.get_xdata(), float)]
    xs = [x for x in xs if x > 0 and math.isfinite(x)]
    if xs and math.log10(max(xs) / min(xs)) < 2.5:
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))


def _panel_title(letter: str, names: Sequence[str], width: int) -> str:
    """'(a) A vs B vs C', wrapped at `width` characters so that neighbouring
    panels' titles never run into each other."""
    glued = [n.replace(" ", "\u00a0") for n in names]  # break between names only
    text = textwrap.fill(
        f"({letter}) " + " vs ".join(glued),
        width,
        break_on_hyphens=False,
        break_long_words=False,
    )
    return text.replace("\u00a0", " ")


def scaling_panels(
    summary: Sequence[dict],
    metrics: Sequence[str] = ("compute_time_s", "iterations_to_optimal"),
    families: Sequence[Sequence[str]] = (Q_FAMILY, DYNA_FAMILY),
    suptitle: str | None = None,
) -> Figure:
    """The paper's 2 x 2 layout: rows are metrics, columns algorithm families.

    Each panel's title names the algorithms of its family that `summary` holds
    (wrapped to the panel's width); the legend tells the lines apart.
    """
    panel_w = 4.6
    fig, axes = _fig(len(metrics), len(families), size=(panel_w, 3.3))
    present = {s.get("algorithm") for s in summary}
    width = int(panel_w * 9)  # characters of a fontsize-10 title over one panel
    for i, m in enumerate(metrics):
        for j, fam in enumerate(families):
            names = [NAMES.get(a, a) for a in fam if a in present] or [
                NAMES.get(a, a) for a in fam
            ]
            scaling(
                summary,
                m,
                fam,
                ax=axes[i, j],
                title=_panel_title(chr(97 + i * len(families) + j), names, width),
            )
    if suptitle:
        text = suptitle + "  (median, band: 95 % CI of the median)"
        wrap = int(panel_w * len(families) * 11)
        fig.suptitle(textwrap.fill(text, wrap), fontsize=11)
    return fig


def training_time(
    summary: Sequence[dict],
    step_time_s: float,
    families: Sequence[Sequence[str]] = (Q_FAMILY, DYNA_FAMILY[:2]),
    *,
    x: str = "num_states",
) -> Figure:
    """Fig. 7: training time = iterations x step_time_s + compute, as stacked bars
    (lower part: time moving in the world; upper, hatched part: compute, also
    written above each bar) per world size. Algorithms absent from `summary` are
    left out."""
    present = {s.get("algorithm") for s in summary}
    families = [[a for a in fam if a in present] or list(fam) for fam in families]
    fig, axes = _fig(1, len(families), size=(4.8, 3.4))
    sizes = sorted({s[x] for s in summary})
    for ax, fam in zip(axes[0], families, strict=True):
        width = 0.8 / len(fam)
        lo, hi = [], []
        for k, alg in enumerate(fam):
            by = {s[x]: s for s in summary if s.get("algorithm") == alg}
            pos = np.arange(len(sizes)) + (k - (len(fam) - 1) / 2) * width
            move = np.array(
                [
                    by[n]["iterations_to_optimal"] * step_time_s if n in by else np.nan
                    for n in sizes
                ]
            )
            comp = np.array(
                [by[n]["compute_time_s"] if n in by else np.nan for n in sizes]
            )
            color = COLORS.get(alg)
            ax.bar(
                pos, move, width, color=color, label=f"{NAMES.get(alg, alg)}: moving"
            )
            ax.bar(
                pos,
                comp,
                width,
                bottom=move,
                color=color,
                alpha=0.45,
                hatch="//",
                edgecolor="k",
                lw=0.3,
                label=f"{NAMES.get(alg, alg)}: compute",
            )
            for px, m, c in zip(pos, move, comp, strict=True):
                if np.isfinite(m + c):
                    ax.text(
                        px,
                        (m + c) * 1.15,
                        f"{c:.2g} s",
                        ha="center",
                        va="bottom",
                        fontsize=6,
                        rotation=90,
                    )
            lo.append(np.nanmin(move))
            hi.append(np.nanmax(move + comp))
        ax.set_xticks(np.arange(len(sizes)), [str(n) for n in sizes])
        ax.set_xlabel("number of states (voxel size shrinks to the right)")
        ax.set_ylabel(f"training time [s] (step = {step_time_s:g} s)")
        ax.set_yscale("log")
        if lo and np.isfinite(min(lo)) and min(lo) > 0:
            ax.set_ylim(min(lo) / 3, max(hi) * 8)  # room for the compute labels
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    return fig


def curves(rows: Sequence[dict], algorithms: Sequence[str] | None = None, ax=None):
    """Optimality gap max_s (V* - V^pi) of each seed against iterations."""
    if ax is None:
        fig, axes = _fig(size=(6.0, 3.8))
        ax = axes[0, 0]
    algs = algorithms or list(dict.fromkeys(r["algorithm"] for r in rows))
    for alg in algs:
        first = True
        for r in rows:
            if r["algorithm"] != alg or not r.get("curve_iterations"):
                continue
            gap = np.array([float(g) for g in r["curve_gap"]])
            it = np.asarray(r["curve_iterations"], float)
            # a gap of 0 (optimal) cannot sit on a log axis: draw it at the floor
            ax.plot(
                it,
                np.maximum(gap, 1e-2),
                color=COLORS.get(alg),
                alpha=0.6,
                lw=1.0,
                label=NAMES.get(alg, alg) if first else None,
            )
            first = False
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("iterations (real transitions)")
    ax.set_ylabel("optimality gap (0 drawn at 1e-2)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax.figure


def bars(summary: Sequence[dict], metric: str, ax=None, title=None):
    """One bar per algorithm: median `metric` with its interval."""
    if ax is None:
        fig, axes = _fig(size=(5.5, 3.4))
        ax = axes[0, 0]
    algs = [s["algorithm"] for s in summary]
    med = np.array([s[metric] for s in summary], float)
    err = np.array(
        [
            [m - s[metric + "_lo"], s[metric + "_hi"] - m]
            for s, m in zip(summary, med, strict=True)
        ]
    ).T
    ax.bar(
        range(len(algs)),
        med,
        yerr=err,
        capsize=3,
        color=[COLORS.get(a, "0.5") for a in algs],
    )
    ax.set_xticks(
        range(len(algs)), [NAMES.get(a, a) for a in algs], rotation=20, fontsize=8
    )
    ax.set_yscale("log")
    ax.set_ylabel(LABELS.get(metric, metric))
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    return ax.figure
