"""Agent configuration: which learner, how it samples, how it plans.

`AgentConfig` is a frozen dataclass, validated in plain Python when it is built.
It is hashable, but `train` does not bake its float fields into the compiled
program: `split_config` separates the static part (algorithm, loop lengths,
schedules) from the float hyperparameters, which travel as array leaves, so a sweep
over alpha or epsilon reuses one compiled program.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from collections.abc import Callable
from typing import Any, NamedTuple

import jax.numpy as jnp

ALGORITHMS = ("q_learning", "dyna_q", "mfpt_q", "mfpt_dyna", "prioritized_sweeping")
SAMPLING = ("episodic", "uniform")
START_MODES = ("random", "start")
MFPT_METHODS = ("auto", "dense", "block_gs", "jacobi")
EVAL_METHODS = ("auto", "dense", "jacobi")
# Old names, still accepted: "iterative" was block Gauss-Seidel for the MFPT solve
# and Jacobi for policy evaluation.
_ALIASES = {"mfpt_method": "block_gs", "eval_method": "jacobi"}
PLAN_ORDERS = ("mfpt", "index", "random", "reverse", "levels")

# An algorithm is the real-experience Q update plus a tuple of planner components
# (modules of mfpt_jax.agents): "dyna" (Dyna replay), "mfpt" (mfpt_planner: the
# MFPT-VI plan), "sweeping" (prioritized sweeping). Any planner needs the model.
COMPONENTS = {
    "q_learning": (),
    "dyna_q": ("dyna",),
    "mfpt_q": ("mfpt",),
    "mfpt_dyna": ("dyna", "mfpt"),
    "prioritized_sweeping": ("sweeping",),
}
_USES_MODEL = {a for a, c in COMPONENTS.items() if c}
_USES_DYNA = {a for a, c in COMPONENTS.items() if "dyna" in c}
_USES_MFPT = {a for a, c in COMPONENTS.items() if "mfpt" in c}
_USES_PS = {a for a, c in COMPONENTS.items() if "sweeping" in c}


def _schedule_or_float(x, name, lo, hi, lo_open):
    if callable(x):
        return x
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise TypeError(f"{name} must be a float or an optax schedule, got {x!r}")
    x = float(x)
    ok_lo = x > lo if lo_open else x >= lo
    if not (ok_lo and x <= hi):
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name} must lie in {bracket}{lo}, {hi}], got {x}")
    return x


def _int(x, name, lo):
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {x!r}")
    if x < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {x}")
    return int(x)


def _float(x, name, *, positive=False, nonnegative=False):
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    if positive and not x > 0:
        raise ValueError(f"{name} must lie in (0, inf), got {x}")
    if nonnegative and not x >= 0:
        raise ValueError(f"{name} must lie in [0, inf), got {x}")
    return x


def _choice(x, name, allowed):
    if x not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {x!r}")
    return x


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """How an agent learns (docs/design.md, "Agents" and "Defaults").

    Every algorithm does the Q-learning update on each real transition; the
    model-based ones add planning on their learned model.

    Attributes:
      algorithm: "q_learning" | "dyna_q" | "mfpt_q" | "mfpt_dyna" |
        "prioritized_sweeping".
      sampling: "episodic" (trials of at most `max_trial_steps` steps, from a
        random non-terminal state or from `start`) | "uniform" (paper Alg. 1/2:
        every iteration a uniformly random non-terminal state; every iteration is
        a one-step trial).
      alpha: learning rate in (0, 1], or an optax schedule of the iteration count.
      epsilon: probability of a uniformly random action, in [0, 1], or an optax
        schedule of the iteration count (default 0.5: "50 % random actions").
      planning_steps: Dyna replays (dyna_q, mfpt_dyna) or prioritized-sweeping
        pops (prioritized_sweeping) per iteration.
      plan_every: MFPT-VI runs on the learned model every `plan_every` trials
        (episodic sampling) or iterations (uniform sampling); mfpt_q, mfpt_dyna.
        100 trials is the authors' protocol; on worlds past a few hundred states
        `experiments.sized_plan_every(S)` (max(100, S // 2)) needs fewer samples
        and far less compute (benchmarks/reproduce_2d.py runs both).
      mfpt_every: the MFPT sweep order is recomputed every `mfpt_every` plans.
      sweeps_per_plan: Gauss-Seidel sweeps in MFPT order per plan (with
        `plan_tol`: the most sweeps of one plan).
      plan_order: the sweep order of a plan (mfpt_q, mfpt_dyna): "mfpt"
        (increasing MFPT of the learned model's greedy policy: the paper),
        "index" (state index), "random" (a fresh random permutation each time the
        order is recomputed), "reverse" (decreasing MFPT, unreachable first). The
        ablation of the paper's claim that the ordering is what accelerates.
        "levels": increasing hop level of the same greedy policy (steps to the
        target along each state's most frequent outcome, by breadth-first
        search; `agents.level_plan`), a plan whose cost is linear in S; equal
        to the MFPT order on deterministic chains up to ties, see
        `level_plan` for where it differs.
      plan_tol: None (the authors' code: exactly `sweeps_per_plan` sweeps per
        plan) or the paper's literal Algorithm 1: each plan repeats {MFPT order
        of the current greedy policy; one sweep} until the sup-norm change of V
        is <= plan_tol (absolute, as the paper's epsilon), at most
        `sweeps_per_plan` times. `AgentConfig.algorithm1()` builds that protocol.
      max_trial_steps: steps after which an episodic trial is cut off.
      start_mode: "random" (trials start at a uniformly random non-terminal state)
        | "start" (trials start at `train(start=...)`).
      tol: relative optimality tolerance: the greedy policy is optimal when
        max_s (V*(s) - V^pi(s)) <= tol * scale on the evaluated states, where
        scale = max |V*(s)| over them (the task's value scale; docs/design.md
        "Convergence"). Multiplying every reward by c > 0 leaves the iterations
        to optimal unchanged. The default 1e-4 is an absolute 0.01 on the
        paper's grids (goal reward 100).
      dq_tol: the paper's criterion: sup-norm change of Q between evaluation
        points below dq_tol * scale (relative, as `tol`).
      q_init: initial Q of every non-terminal pair (terminal rows are 0). None
        (the default): 0.0, the paper's, for every learner except
        prioritized_sweeping, which starts optimistic at the largest reward of
        the world, max(0, max r) (`default_q_init`; for `Agent`, of its
        support): an untried action is assumed to enter the goal. Moore &
        Atkeson's prioritized sweeping explores by optimism too; from 0 its
        exact model backups leave tried pairs above untried ones as soon as the
        goal's reward has spread, and the 50 % random actions are its only
        exploration (README, "Prioritized sweeping against Dyna-Q").
      ps_threshold: prioritized sweeping queues pairs whose priority (|TD error|
        through the learned model) exceeds this, and stops popping below it.
      mfpt_method: "auto" | "dense" | "block_gs" | "jacobi" MFPT solve on the
        learned model ("auto": dense up to `chain.DENSE_MAX_STATES` states, then
        block Gauss-Seidel; "iterative" is a deprecated alias of "block_gs").
      eval_method: "auto" | "dense" | "jacobi" policy evaluation on the true
        model at evaluation points ("auto": dense up to
        `chain.EVAL_DENSE_MAX_STATES` states; "iterative" is a deprecated alias
        of "jacobi").
    """

    algorithm: str = "q_learning"
    sampling: str = "episodic"
    alpha: float | Callable = 0.1
    epsilon: float | Callable = 0.5
    planning_steps: int = 10
    plan_every: int = 100
    mfpt_every: int = 1
    sweeps_per_plan: int = 2
    plan_order: str = "mfpt"
    plan_tol: float | None = None
    max_trial_steps: int = 50
    start_mode: str = "random"
    tol: float = 1e-4
    dq_tol: float = 1e-6
    q_init: float | None = None
    ps_threshold: float = 1e-6
    mfpt_method: str = "auto"
    eval_method: str = "auto"

    def __post_init__(self):
        _choice(self.algorithm, "algorithm", ALGORITHMS)
        _choice(self.sampling, "sampling", SAMPLING)
        _choice(self.start_mode, "start_mode", START_MODES)
        for name, allowed in (
            ("mfpt_method", MFPT_METHODS),
            ("eval_method", EVAL_METHODS),
        ):
            if getattr(self, name) == "iterative":
                warnings.warn(
                    f'{name}="iterative" is deprecated, use "{_ALIASES[name]}"',
                    DeprecationWarning,
                    stacklevel=3,
                )
                object.__setattr__(self, name, _ALIASES[name])
            _choice(getattr(self, name), name, allowed)
        _choice(self.plan_order, "plan_order", PLAN_ORDERS)
        if self.plan_tol is not None:
            _float(self.plan_tol, "plan_tol", nonnegative=True)
        _schedule_or_float(self.alpha, "alpha", 0.0, 1.0, lo_open=True)
        _schedule_or_float(self.epsilon, "epsilon", 0.0, 1.0, lo_open=False)
        _int(self.planning_steps, "planning_steps", 0)
        _int(self.plan_every, "plan_every", 1)
        _int(self.mfpt_every, "mfpt_every", 1)
        _int(self.sweeps_per_plan, "sweeps_per_plan", 1)
        _int(self.max_trial_steps, "max_trial_steps", 1)
        _float(self.tol, "tol", positive=True)
        _float(self.dq_tol, "dq_tol", positive=True)
        if self.q_init is not None:
            _float(self.q_init, "q_init")
        _float(self.ps_threshold, "ps_threshold", nonnegative=True)

    @classmethod
    def algorithm1(
        cls, algorithm: str = "mfpt_q", plan_tol: float = 1e-6, **changes
    ) -> AgentConfig:
        """The paper's literal Algorithm 1 (mfpt_q) / 2 (mfpt_dyna): every
        iteration a uniformly random state, then MFPT-VI on the learned model
        until the sup-norm change of V is <= plan_tol (at most 1000 sweeps)."""
        if algorithm not in _USES_MFPT:
            raise ValueError(
                f"algorithm must be one of {sorted(_USES_MFPT)}, got {algorithm!r}"
            )
        base = dict(
            algorithm=algorithm,
            sampling="uniform",
            plan_every=1,
            mfpt_every=1,
            plan_tol=plan_tol,
            sweeps_per_plan=1000,
        )
        return cls(**{**base, **changes})

    @property
    def uses_model(self) -> bool:
        return self.algorithm in _USES_MODEL

    @property
    def uses_dyna(self) -> bool:
        return self.algorithm in _USES_DYNA

    @property
    def uses_mfpt(self) -> bool:
        return self.algorithm in _USES_MFPT

    @property
    def uses_ps(self) -> bool:
        return self.algorithm in _USES_PS

    @property
    def components(self) -> tuple[str, ...]:
        """The planner components of the algorithm (`COMPONENTS`)."""
        return COMPONENTS[self.algorithm]

    def replace(self, **changes) -> AgentConfig:
        return dataclasses.replace(self, **changes)


class Static(NamedTuple):
    """The part of a config that shapes the compiled program (hashable)."""

    algorithm: str
    sampling: str
    start_mode: str
    planning_steps: int
    plan_every: int
    mfpt_every: int
    sweeps_per_plan: int
    max_trial_steps: int
    mfpt_method: str
    eval_method: str
    plan_order: str
    plan_until: bool  # plan_tol is set (the paper's literal Algorithm 1)
    alpha_fn: Any  # callable schedule, or None (constant in `Hyper.alpha`)
    epsilon_fn: Any
    discounted: bool = False  # the MDP's gamma is known to be < 1 (set by train)

    @property
    def uses_model(self) -> bool:
        return self.algorithm in _USES_MODEL

    @property
    def uses_dyna(self) -> bool:
        return self.algorithm in _USES_DYNA

    @property
    def uses_mfpt(self) -> bool:
        return self.algorithm in _USES_MFPT

    @property
    def uses_ps(self) -> bool:
        return self.algorithm in _USES_PS


class Hyper(NamedTuple):
    """Float hyperparameters, passed to the compiled program as array leaves."""

    alpha: Any  # float [] (ignored when Static.alpha_fn is set)
    epsilon: Any  # float []
    tol: Any  # float []
    dq_tol: Any  # float []
    q_init: Any  # float []
    ps_threshold: Any  # float []
    plan_tol: Any  # float [] (0 when unused)


def default_q_init(cfg: AgentConfig, reward, prob) -> Any:
    """The initial Q of `cfg` on a world with rewards `reward` and probabilities
    `prob` [S, A, K]: its q_init, or when that is None, 0.0, and for
    prioritized_sweeping max(0, the largest reward of a possible outcome), its
    optimism (traceable)."""
    if cfg.q_init is not None:
        return cfg.q_init
    if cfg.algorithm == "prioritized_sweeping":
        return jnp.maximum(jnp.max(jnp.where(prob > 0, reward, -jnp.inf)), 0.0)
    return 0.0


def split_config(cfg: AgentConfig) -> tuple[Static, Hyper]:
    """(static part, float leaves) of a config."""
    if not isinstance(cfg, AgentConfig):
        raise TypeError(f"cfg must be an AgentConfig, got {type(cfg).__name__}")
    alpha_fn = cfg.alpha if callable(cfg.alpha) else None
    epsilon_fn = cfg.epsilon if callable(cfg.epsilon) else None
    static = Static(
        algorithm=cfg.algorithm,
        sampling=cfg.sampling,
        start_mode=cfg.start_mode,
        planning_steps=cfg.planning_steps,
        plan_every=cfg.plan_every,
        mfpt_every=cfg.mfpt_every,
        sweeps_per_plan=cfg.sweeps_per_plan,
        max_trial_steps=cfg.max_trial_steps,
        mfpt_method=cfg.mfpt_method,
        eval_method=cfg.eval_method,
        plan_order=cfg.plan_order,
        plan_until=cfg.plan_tol is not None,
        alpha_fn=alpha_fn,
        epsilon_fn=epsilon_fn,
    )
    hyper = Hyper(
        alpha=0.0 if alpha_fn else cfg.alpha,
        epsilon=0.0 if epsilon_fn else cfg.epsilon,
        tol=cfg.tol,
        dq_tol=cfg.dq_tol,
        q_init=0.0 if cfg.q_init is None else cfg.q_init,
        ps_threshold=cfg.ps_threshold,
        plan_tol=0.0 if cfg.plan_tol is None else cfg.plan_tol,
    )
    return static, hyper
