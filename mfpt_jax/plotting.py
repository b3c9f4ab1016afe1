"""Figures of the paper: scaling curves, reachability landscapes, policies, 3D worlds.

The only module that imports matplotlib. Every function builds a
`matplotlib.figure.Figure` directly (no pyplot state, no GUI backend needed) and
returns it; save it with `save(fig, path)` or `fig.savefig(path)`. In a notebook,
`display(fig)` shows it.

    fig = plotting.scaling_panels(ex.summarize(rows))
    fig = plotting.landscape(env, mu)                   # clipped at 600 as in Fig. 1
    fig = plotting.policy_arrows(env, policy, path)     # Fig. 1b
    fig = plotting.world_3d(env, path)                  # Fig. 4
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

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
MFPT_CLIP = 600.0
OBSTACLE = "0.55"


def _fig(nrows=1, ncols=1, size=(5.0, 3.6), **kw):
    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save(fig: Figure, path, dpi: int = 110) -> str:
    """Writes a figure (PNG by the file name); creates the folder. Returns path."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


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
    ax.set_xlabel("number of states" if x == "num_states" else x)
    ax.set_ylabel(LABELS.get(metric, metric))
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    return ax.figure


def scaling_panels(
    summary: Sequence[dict],
    metrics: Sequence[str] = ("compute_time_s", "iterations_to_optimal"),
    families: Sequence[Sequence[str]] = (Q_FAMILY, DYNA_FAMILY),
    suptitle: str | None = None,
) -> Figure:
    """The paper's 2 x 2 layout: rows are metrics, columns algorithm families."""
    fig, axes = _fig(len(metrics), len(families), size=(4.6, 3.3))
    for i, m in enumerate(metrics):
        for j, fam in enumerate(families):
            name = " vs ".join(NAMES.get(a, a) for a in fam)
            scaling(
                summary,
                m,
                fam,
                ax=axes[i, j],
                title=f"({chr(97 + i * len(families) + j)}) {name}",
            )
    if suptitle:
        fig.suptitle(suptitle + "  (median, band: 95 % CI of the median)", fontsize=11)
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


# -- 2D maps (Fig. 1) ----------------------------------------------------------


def _require_2d(env):
    if env.ndim != 2:
        raise ValueError(f"env must be a 2D grid for this plot, got {env.ndim}D")


def _cell_image(env, values, fill=np.nan):
    img = np.full(env.shape, fill, float)
    img[env.free] = values
    return img


def _mark_start_goal(ax, env):
    (sr, sc), (gr, gc) = env.cell_of(env.start), env.cell_of(env.goal)
    ax.plot(sc, sr, "s", color="tab:blue", ms=7, mec="w", label="start")
    ax.plot(gc, gr, "s", color="tab:red", ms=7, mec="w", label="goal")


def _obstacles(ax, env):
    ax.imshow(
        np.where(env.free, np.nan, 1.0),
        cmap=ListedColormap([OBSTACLE]),
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )


def landscape(
    env, mu, *, ax=None, vmax: float = MFPT_CLIP, title=None, colorbar: bool = True
):
    """Reachability landscape: MFPT of each free cell, clipped at `vmax` (the
    paper clips at 600; unreachable, inf, shows as `vmax`), obstacles grey.

    Args:
      env: a 2D GridWorld.
      mu: [S] mean first passage times (inf allowed).
    """
    _require_2d(env)
    mu = np.asarray(mu, float)
    if mu.shape != (env.num_states,):
        raise ValueError(f"mu must have shape ({env.num_states},), got {mu.shape}")
    if ax is None:
        fig, axes = _fig(size=(4.2, 3.6))
        ax = axes[0, 0]
    img = _cell_image(env, np.minimum(mu, vmax))
    cmap = colormaps["jet"].copy()
    im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=vmax, interpolation="nearest")
    _obstacles(ax, env)
    _mark_start_goal(ax, env)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    if colorbar:
        ax.figure.colorbar(im, ax=ax, shrink=0.8, label=f"MFPT (clipped at {vmax:g})")
    return ax.figure


def landscapes(env, mus: Sequence, titles: Sequence[str], vmax=MFPT_CLIP) -> Figure:
    """Several landscapes side by side with one colour bar (Fig. 1c-f)."""
    fig, axes = _fig(1, len(mus), size=(3.0, 3.0))
    for ax, mu, t in zip(axes[0], mus, titles, strict=True):
        landscape(env, mu, ax=ax, vmax=vmax, title=t, colorbar=False)
    fig.colorbar(
        axes[0, 0].images[0],
        ax=list(axes[0]),
        shrink=0.8,
        label=f"MFPT (clipped at {vmax:g})",
    )
    return fig


def world_2d(env, *, ax=None, title=None):
    """The map: free cells white, obstacles grey, start blue, goal red (Fig. 1a)."""
    _require_2d(env)
    if ax is None:
        fig, axes = _fig(size=(3.8, 3.6))
        ax = axes[0, 0]
    ax.imshow(
        np.where(env.free, 1.0, np.nan),
        cmap=ListedColormap(["w"]),
        interpolation="nearest",
    )
    _obstacles(ax, env)
    _mark_start_goal(ax, env)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return ax.figure


def policy_arrows(env, policy, path=None, *, ax=None, title=None):
    """Greedy policy as red arrows on every free non-goal cell (no arrow for
    'stay'), with an optional trajectory (state indices) in blue (Fig. 1b)."""
    _require_2d(env)
    policy = np.asarray(policy)
    if policy.shape != (env.num_states,):
        raise ValueError(
            f"policy must have shape ({env.num_states},), got {policy.shape}"
        )
    fig = world_2d(env, ax=ax, title=title)
    ax = ax or fig.axes[0]
    cells = env.cells
    moves = env.moves[policy].astype(float)  # (drow, dcol)
    keep = np.any(moves != 0, axis=1) & (np.arange(env.num_states) != env.goal)
    r, c = cells[keep, 0], cells[keep, 1]
    dr, dc = moves[keep, 0], moves[keep, 1]
    norm = np.hypot(dr, dc)
    ax.quiver(
        c,
        r,
        dc / norm,
        -dr / norm,
        color="tab:red",
        scale=1.1,
        scale_units="xy",
        angles="xy",
        width=0.004,
        pivot="middle",
    )
    if path is not None and len(path) > 1:
        p = cells[np.asarray(path)]
        ax.plot(p[:, 1], p[:, 0], "-", color="tab:blue", lw=2.0, label="trajectory")
    return fig


def world_and_policy(env, policy, path=None) -> Figure:
    """Fig. 1a/b side by side: the world, and the policy with a trajectory."""
    fig, axes = _fig(1, 2, size=(3.8, 3.6))
    world_2d(env, ax=axes[0, 0], title="world: start blue, goal red")
    policy_arrows(
        env,
        policy,
        path,
        ax=axes[0, 1],
        title="converged policy and a sampled trajectory",
    )
    return fig


# -- 3D voxel worlds (Fig. 4 and 6) --------------------------------------------


def world_3d(env, path=None, *, ax=None, title=None, alpha=0.35):
    """Voxel world: obstacles green, start pink, goal red, trajectory blue.

    Axes are x = column, y = row, z = layer (up).
    """
    if env.ndim != 3:
        raise ValueError(f"env must be a 3D grid, got {env.ndim}D")
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers '3d')

    if ax is None:
        fig = Figure(figsize=(4.4, 4.0), layout="constrained")
        ax = fig.add_subplot(projection="3d")
    # voxels wants (x, y, z) = (col, row, layer)
    vox = np.transpose(~env.free, (2, 1, 0))
    ax.voxels(vox, facecolors=(0.2, 0.7, 0.3, alpha), edgecolor=(0, 0.3, 0, 0.2))
    (sl, sr, sc), (gl, gr, gc) = env.cell_of(env.start), env.cell_of(env.goal)
    ax.scatter(
        [sc + 0.5],
        [sr + 0.5],
        [sl + 0.5],
        color="magenta",
        s=50,
        label="start",
        depthshade=False,
    )
    ax.scatter(
        [gc + 0.5],
        [gr + 0.5],
        [gl + 0.5],
        color="red",
        s=50,
        label="goal",
        depthshade=False,
    )
    if path is not None and len(path) > 1:
        p = env.cells[np.asarray(path)] + 0.5
        ax.plot(
            p[:, 2], p[:, 1], p[:, 0], "-", color="tab:blue", lw=2.5, label="trajectory"
        )
    L, R, C = env.shape
    ax.set_xlim(0, C)
    ax.set_ylim(R, 0)
    ax.set_zlim(0, L)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.view_init(elev=22, azim=-60)
    if title:
        ax.set_title(title, fontsize=9)
    return ax.figure


def trajectories_3d(env, paths: Sequence, titles: Sequence[str]) -> Figure:
    """Fig. 6: the greedy trajectory at several stages of learning."""
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401

    fig = Figure(figsize=(3.4 * len(paths), 3.4), layout="constrained")
    for i, (p, t) in enumerate(zip(paths, titles, strict=True)):
        ax = fig.add_subplot(1, len(paths), i + 1, projection="3d")
        world_3d(env, p, ax=ax, title=t)
    return fig
