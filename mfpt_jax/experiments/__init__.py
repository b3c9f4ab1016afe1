"""Experiments: worlds as specs, resumable sweeps, summaries, rollouts."""

from mfpt_jax.experiments.claims import Claims
from mfpt_jax.experiments.landscape import landscape_stages, learned_landscape
from mfpt_jax.experiments.metrics import median_coverage, median_interval, summarize
from mfpt_jax.experiments.paper import (
    AUTHORS_TRIALS_30X30,
    SIZED,
    SIZED_PAIRS,
    crossovers,
    default_budget,
    rename_sized,
    scaling_sweep,
    sized_plan_every,
)
from mfpt_jax.experiments.progress import Progress
from mfpt_jax.experiments.results import (
    ResultsFile,
    ResultsFormatError,
    ResultsWarning,
    config_key,
)
from mfpt_jax.experiments.rollout import rollout
from mfpt_jax.experiments.sweep import Cell, grid, run_cell, run_sweep
from mfpt_jax.experiments.worlds import (
    BLOCKS_2D,
    WALLS_3D,
    ModelWorld,
    box_world,
    describe,
    dyna_maze_world,
    gymnasium_world,
    make_env,
    make_mdp,
    movingai_world,
    random_grid,
    rasterize,
)

__all__ = [
    "AUTHORS_TRIALS_30X30",
    "BLOCKS_2D",
    "SIZED",
    "SIZED_PAIRS",
    "WALLS_3D",
    "Cell",
    "Claims",
    "ModelWorld",
    "Progress",
    "ResultsFile",
    "ResultsFormatError",
    "ResultsWarning",
    "box_world",
    "config_key",
    "crossovers",
    "default_budget",
    "describe",
    "dyna_maze_world",
    "grid",
    "gymnasium_world",
    "landscape_stages",
    "learned_landscape",
    "make_env",
    "make_mdp",
    "median_coverage",
    "median_interval",
    "movingai_world",
    "random_grid",
    "rename_sized",
    "rasterize",
    "rollout",
    "run_cell",
    "run_sweep",
    "scaling_sweep",
    "sized_plan_every",
    "summarize",
]
