"""Figures of the paper: scaling curves, reachability landscapes, policies, 3D worlds.

The only part of the package that imports matplotlib. Every function builds a
figure directly (no pyplot state, no GUI backend needed) and returns it; save it
with `save(fig, path)` or `fig.savefig(path)`. The figures are `InlineFigure`s:
in Jupyter they render as PNGs in a fresh kernel, as a cell's last expression or
through `display(fig)`.

    fig = plotting.scaling_panels(ex.summarize(rows))   # Fig. 3 / 5
    fig = plotting.landscape(env, mu)                   # Fig. 1c-f (scale adapts)
    fig = plotting.policy_arrows(env, policy, path)     # Fig. 1b
    fig = plotting.world_3d(env, path)                  # Fig. 4

Three families, one module each: `heatmaps` (the 2D map and MFPT landscapes),
`policies` (policy arrows, trajectories, 3D voxel worlds), `charts` (scaling,
training time, optimality gap, bars).
"""

from mfpt_jax.plotting._base import (
    COLORS,
    DYNA_FAMILY,
    LABELS,
    MFPT_CLIP,
    NAMES,
    OBSTACLE,
    Q_FAMILY,
    InlineFigure,
    save,
)
from mfpt_jax.plotting.charts import (
    bars,
    curves,
    scaling,
    scaling_panels,
    training_time,
)
from mfpt_jax.plotting.heatmaps import (
    CLIP_PERCENTILE,
    color_limit,
    landscape,
    landscapes,
    world_2d,
)
from mfpt_jax.plotting.policies import (
    policy_arrows,
    trajectories_3d,
    world_3d,
    world_and_policy,
)

__all__ = [
    "CLIP_PERCENTILE",
    "COLORS",
    "DYNA_FAMILY",
    "InlineFigure",
    "LABELS",
    "MFPT_CLIP",
    "NAMES",
    "OBSTACLE",
    "Q_FAMILY",
    "bars",
    "color_limit",
    "curves",
    "landscape",
    "landscapes",
    "policy_arrows",
    "save",
    "scaling",
    "scaling_panels",
    "trajectories_3d",
    "training_time",
    "world_2d",
    "world_3d",
    "world_and_policy",
]
