"""Learners: Q-learning, Dyna-Q, MFPT-Q, MFPT-DYNA and prioritized sweeping.

Layout: `agent` (the functional `Agent`: init / act / observe / end_trial /
greedy / model, learning from any environment), `core` (its state and the update
every learner shares), the planner components `dyna`, `mfpt_planner`,
`sweeping`, `table` (the packed storage), `model` (the learned model), `policy`
(action choice), `step` / `learn` / `batch` (the compiled training loop on a
known world, seeds in batches, timing), `progress` (a tqdm bar fed from inside
that loop), `reach` (the unreachable-target warning), `online` (learning from a
functional environment, evaluation by returns), `config`, `cpu`, `_random`.
"""

from mfpt_jax.agents.agent import Agent
from mfpt_jax.agents.batch import time_train, train_batch
from mfpt_jax.agents.config import ALGORITHMS, AgentConfig
from mfpt_jax.agents.core import AgentState
from mfpt_jax.agents.cpu import fast_cpu_loops
from mfpt_jax.agents.learn import (
    TrainResult,
    UnreachableTargetWarning,
    optimal_values,
    train,
)
from mfpt_jax.agents.model import (
    LearnedModel,
    canonical_slots,
    estimate,
    init_model,
    learned_mdp,
    observe,
    tried,
)

__all__ = [
    "ALGORITHMS",
    "Agent",
    "AgentConfig",
    "AgentState",
    "LearnedModel",
    "TrainResult",
    "UnreachableTargetWarning",
    "canonical_slots",
    "estimate",
    "fast_cpu_loops",
    "init_model",
    "learned_mdp",
    "observe",
    "optimal_values",
    "time_train",
    "train",
    "train_batch",
    "tried",
]
