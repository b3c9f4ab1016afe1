"""Learners: Q-learning, Dyna-Q, MFPT-Q, MFPT-DYNA and prioritized sweeping."""

from mfpt_jax.agents.config import ALGORITHMS, AgentConfig
from mfpt_jax.agents.cpu import fast_cpu_loops
from mfpt_jax.agents.learn import (
    TrainResult,
    UnreachableTargetWarning,
    optimal_values,
    time_train,
    train,
    train_batch,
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
    "AgentConfig",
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
