"""Policies and trajectories: arrows on a 2D map (paper Fig. 1b), voxel worlds with
trajectories in 3D (Fig. 4 and 6)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from mfpt_jax.plotting._base import _fig, new_figure
from mfpt_jax.plotting.heatmaps import _require_2d, world_2d

# -- 2D policies (Fig. 1b) -----------------------------------------------------


def policy_arrows(
    env: Any,
    policy: Any,
    path: Any = None,
    *,
    ax: Any = None,
    title: str | None = None,
) -> Figure:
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


def world_and_policy(env: Any, policy: Any, path: Any = None) -> Figure:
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


def world_3d(
    env: Any,
    path: Any = None,
    *,
    ax: Any = None,
    title: str | None = None,
    alpha: float = 0.35,
) -> Figure:
    """Voxel world: obstacles green, start pink, goal red, trajectory blue.

    Axes are x = column, y = row, z = layer (up).
    """
    if env.ndim != 3:
        raise ValueError(f"env must be a 3D grid, got {env.ndim}D")
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers '3d')

    if ax is None:
        fig = new_figure((4.4, 4.0))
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


def trajectories_3d(env: Any, paths: Sequence[Any], titles: Sequence[str]) -> Figure:
    """Fig. 6: the greedy trajectory at several stages of learning."""
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401

    fig = new_figure((3.4 * len(paths), 3.4))
    for i, (p, t) in enumerate(zip(paths, titles, strict=True)):
        ax = fig.add_subplot(1, len(paths), i + 1, projection="3d")
        world_3d(env, p, ax=ax, title=t)
    return fig
