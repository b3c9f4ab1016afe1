"""Maps of a 2D world: the world itself and reachability landscapes (paper Fig. 1).

A landscape colours each free cell by its mean first passage time (MFPT) to the
goal. The colour scale adapts to the world (`color_limit`): the paper clipped at
600 steps, which renders a small world (every MFPT below 50) as one flat colour,
so the default clip is the 99th percentile of the finite MFPTs, or 600 when the
values reach it. Unreachable states (MFPT inf) take the top colour, as in the
paper's Fig. 1c.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

from mfpt_jax.plotting._base import MFPT_CLIP, OBSTACLE, _fig

CLIP_PERCENTILE = 99.0


def _require_2d(env: Any) -> None:
    if env.ndim != 2:
        raise ValueError(f"env must be a 2D grid for this plot, got {env.ndim}D")


def _cell_image(env: Any, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
    img = np.full(env.shape, fill, float)
    img[env.free] = values
    return img


def _mark_start_goal(ax: Any, env: Any) -> None:
    (sr, sc), (gr, gc) = env.cell_of(env.start), env.cell_of(env.goal)
    ax.plot(sc, sr, "s", color="tab:blue", ms=7, mec="w", label="start")
    ax.plot(gc, gr, "s", color="tab:red", ms=7, mec="w", label="goal")


def _obstacles(ax: Any, env: Any) -> None:
    ax.imshow(
        np.where(env.free, np.nan, 1.0),
        cmap=ListedColormap([OBSTACLE]),
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )


def color_limit(
    mus: Any, *, percentile: float = CLIP_PERCENTILE, paper_clip: float = MFPT_CLIP
) -> float:
    """The top of a landscape's colour scale, adapted to the world.

    `min(paper_clip, q)` where q is the `percentile`-th percentile of the finite
    MFPTs in `mus`: the paper's 600 where the world's values reach it, the
    world's own range where they do not (so a small world is not one flat
    colour). 1.0 if no state but the target has a finite positive MFPT.

    Args:
      mus: [S] MFPTs, or a sequence of them (one scale for several panels); inf
        allowed.
      percentile: in (0, 100].
      paper_clip: the largest clip used, > 0.

    Returns:
      A positive float.
    """
    if isinstance(percentile, bool) or not isinstance(percentile, numbers.Real):
        raise TypeError(f"percentile must be a real number, got {percentile!r}")
    if not 0 < percentile <= 100:
        raise ValueError(f"percentile must lie in (0, 100], got {percentile}")
    if not paper_clip > 0:
        raise ValueError(f"paper_clip must be > 0, got {paper_clip}")
    if isinstance(mus, np.ndarray) or not isinstance(mus, Sequence):
        mus = [mus]
    values = np.concatenate([np.asarray(m, float).ravel() for m in mus])
    finite = values[np.isfinite(values) & (values > 0)]
    if finite.size == 0:
        return 1.0
    return float(min(paper_clip, np.percentile(finite, percentile)))


def _vmax(vmax: float | str, mus: Any) -> float:
    if isinstance(vmax, str):
        if vmax != "auto":
            raise ValueError(f"vmax must be 'auto' or a positive number, got {vmax!r}")
        return color_limit(mus)
    if isinstance(vmax, bool) or not isinstance(vmax, numbers.Real) or not vmax > 0:
        raise ValueError(f"vmax must be 'auto' or a positive number, got {vmax!r}")
    return float(vmax)


def _colorbar_label(vmax: float) -> str:
    return f"MFPT [steps], clipped at {vmax:.3g} (unreachable: top)"


def landscape(
    env: Any,
    mu: Any,
    *,
    ax: Any = None,
    vmax: float | str = "auto",
    title: str | None = None,
    colorbar: bool = True,
) -> Figure:
    """Reachability landscape: the MFPT of each free cell, obstacles grey.

    Args:
      env: a 2D GridWorld.
      mu: [S] mean first passage times (inf allowed).
      ax: draw into this Axes (a new figure otherwise).
      vmax: top of the colour scale: "auto" (`color_limit(mu)`) or a positive
        number (the paper's Fig. 1 uses `MFPT_CLIP` = 600). Larger values and
        unreachable states (inf) take the top colour.
      title: the panel's title.
      colorbar: draw a colour bar beside the map.

    Returns:
      The Figure.
    """
    _require_2d(env)
    mu = np.asarray(mu, float)
    if mu.shape != (env.num_states,):
        raise ValueError(f"mu must have shape ({env.num_states},), got {mu.shape}")
    top = _vmax(vmax, mu)
    if ax is None:
        fig, axes = _fig(size=(4.2, 3.6))
        ax = axes[0, 0]
    img = _cell_image(env, np.minimum(mu, top))
    cmap = colormaps["jet"].copy()
    im = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=top, interpolation="nearest")
    _obstacles(ax, env)
    _mark_start_goal(ax, env)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    if colorbar:
        ax.figure.colorbar(im, ax=ax, shrink=0.8, label=_colorbar_label(top))
    return ax.figure


def landscapes(
    env: Any,
    mus: Sequence[Any],
    titles: Sequence[str],
    vmax: float | str = "auto",
) -> Figure:
    """Several landscapes side by side on one colour scale (paper Fig. 1c-f).

    Args:
      env: a 2D GridWorld.
      mus: one [S] MFPT array per panel.
      titles: one title per panel.
      vmax: "auto" (`color_limit` over all panels) or a positive number.

    Returns:
      The Figure.
    """
    if len(mus) != len(titles):
        raise ValueError(
            f"mus and titles must have the same length, got {len(mus)} and "
            f"{len(titles)}"
        )
    top = _vmax(vmax, list(mus))
    fig, axes = _fig(1, len(mus), size=(3.0, 3.0))
    for ax, mu, t in zip(axes[0], mus, titles, strict=True):
        landscape(env, mu, ax=ax, vmax=top, title=t, colorbar=False)
    fig.colorbar(
        axes[0, 0].images[0],
        ax=list(axes[0]),
        shrink=0.8,
        label=_colorbar_label(top),
    )
    return fig


def world_2d(env: Any, *, ax: Any = None, title: str | None = None) -> Figure:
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
