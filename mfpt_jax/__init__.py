"""mfpt-jax: goal-directed tabular RL guided by mean first passage times, in JAX."""

from mfpt_jax.agents import (
    Agent,
    AgentConfig,
    AgentState,
    LearnedModel,
    TrainResult,
    UnreachableTargetWarning,
    learned_mdp,
    optimal_values,
    time_train,
    train,
    train_batch,
)
from mfpt_jax.envs import registration as _registration
from mfpt_jax.envs.grid import GridWorld
from mfpt_jax.io import load, save
from mfpt_jax.mdp import (
    TabularMDP,
    bellman_backup,
    greedy,
    policy_chain,
    policy_evaluation,
    q_values,
    to_mdptoolbox,
)
from mfpt_jax.precision import PrecisionWarning, X64Warning
from mfpt_jax.solvers.mfpt import mfpt, mfpt_order
from mfpt_jax.solvers.optimal import optimal_policy
from mfpt_jax.solvers.vi import (
    Solution,
    gauss_seidel,
    mfpt_vi,
    prioritized_vi,
    value_iteration,
)

__version__ = "0.2.0"

# gymnasium.make("mfpt_jax/GridWorld-v0") after `import mfpt_jax`, without
# importing gymnasium here (envs/registration.py).
_registration.install()

# Lazy, and left out of __all__ so that `from mfpt_jax import *` works without the
# optional `gym` extra.
_GYMNASIUM = ("GridWorldEnv", "from_gymnasium")


def __getattr__(name):
    # Gymnasium adapters load on first use, so `import mfpt_jax` never imports
    # gymnasium (an optional extra).
    if name in _GYMNASIUM:
        from mfpt_jax.envs import gymnasium as _gym

        return getattr(_gym, name)
    raise AttributeError(f"module 'mfpt_jax' has no attribute {name!r}")


__all__ = [
    "Agent",
    "AgentConfig",
    "AgentState",
    "GridWorld",
    "LearnedModel",
    "PrecisionWarning",
    "Solution",
    "TabularMDP",
    "TrainResult",
    "UnreachableTargetWarning",
    "bellman_backup",
    "gauss_seidel",
    "greedy",
    "learned_mdp",
    "load",
    "mfpt",
    "mfpt_order",
    "mfpt_vi",
    "optimal_policy",
    "optimal_values",
    "policy_chain",
    "policy_evaluation",
    "prioritized_vi",
    "q_values",
    "save",
    "time_train",
    "to_mdptoolbox",
    "train",
    "train_batch",
    "value_iteration",
    "X64Warning",
]
