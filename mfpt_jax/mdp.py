"""Finite MDPs in successor-list form, Bellman backups, greedy policies.

A `TabularMDP` stores, for each state-action pair, at most K successors with their
probabilities and rewards. That is dense in JAX terms (fixed shapes, jit- and
vmap-friendly) and costs O(S*A*K) memory, so grids of 10^6 states fit. A dense model
`P [S, A, S]` is the K = S case; `from_dense` compresses it to the largest number of
nonzeros per row.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax import _checks, _dense, _toytext, chain, precision
from mfpt_jax._dense import to_mdptoolbox

__all__ = [
    "EVAL_METHODS",
    "TabularMDP",
    "bellman_backup",
    "greedy",
    "policy_chain",
    "policy_evaluation",
    "q_values",
    "to_mdptoolbox",
]


class TabularMDP(NamedTuple):
    """One finite MDP with S states, A actions and at most K successors per pair.

    Padding slots of `next_state` may point anywhere as long as their `prob` is 0.
    Terminal states are absorbing with value 0: they are never backed up.
    """

    next_state: jax.Array  # int32 [S, A, K] successor indices
    prob: jax.Array  # float [S, A, K] transition probabilities, sum 1 over K
    reward: jax.Array  # float [S, A, K] reward of each transition (s, a, s')
    terminal: jax.Array  # bool [S] absorbing states
    gamma: jax.Array  # float [] discount in (0, 1]

    @property
    def num_states(self) -> int:
        return self.next_state.shape[-3]

    @property
    def num_actions(self) -> int:
        return self.next_state.shape[-2]

    @property
    def num_successors(self) -> int:
        return self.next_state.shape[-1]

    @property
    def dtype(self):
        return self.prob.dtype

    @classmethod
    def from_successors(
        cls, next_state, prob, reward, terminal=None, gamma=0.99, dtype=None
    ) -> TabularMDP:
        """Builds an MDP from successor lists, validating every array.

        Args:
          next_state: int [S, A, K] successor indices in [0, S).
          prob: float [S, A, K] probabilities, nonnegative, summing to 1 over K.
          reward: float [S, A, K] rewards, or [S, A] (the same for every successor).
          terminal: bool [S] absorbing states (default: none).
          gamma: discount in (0, 1].
          dtype: float dtype of prob/reward (default: that of `prob`, or jax's
            default float if `prob` is not floating).
        """
        next_state = _checks.host_array(next_state, "next_state")
        prob = _checks.host_array(prob, "prob")
        if next_state.ndim != 3:
            raise ValueError(
                f"next_state must have shape [S, A, K], got shape {next_state.shape}"
            )
        if min(next_state.shape) < 1:
            raise ValueError(
                "next_state must have at least one state, action and successor, "
                f"got shape {next_state.shape}"
            )
        _checks.entries(next_state.shape, "next_state")
        if not np.issubdtype(next_state.dtype, np.integer):
            raise TypeError(
                f"next_state must hold integers, got dtype {next_state.dtype}"
            )
        S, A, K = next_state.shape
        if prob.shape != (S, A, K):
            raise ValueError(
                f"prob must have the shape of next_state {(S, A, K)}, got {prob.shape}"
            )
        reward = _checks.reward_array(reward, (S, A, K), "reward")
        if next_state.size and (next_state.min() < 0 or next_state.max() >= S):
            raise ValueError(
                f"next_state entries must lie in [0, {S}), got range "
                f"[{next_state.min()}, {next_state.max()}]"
            )
        dtype = _checks.float_dtype(dtype, prob)
        _checks.probabilities(prob, axis=-1, name="prob")
        _checks.reward_bound(reward, dtype, "reward")
        terminal = _checks.terminal_mask(terminal, S)
        gamma = _checks.discount(gamma)
        return cls(
            next_state=jnp.asarray(next_state, jnp.int32),
            prob=jnp.asarray(prob, dtype),
            reward=jnp.asarray(reward, dtype),
            terminal=jnp.asarray(terminal),
            gamma=jnp.asarray(gamma, dtype),
        )

    @classmethod
    def from_dense(
        cls, P, R, terminal=None, gamma=0.99, dtype=None, *, layout: str = "SAS"
    ) -> TabularMDP:
        """Builds an MDP from a dense model, compressed to successor lists.

        Args:
          P: float transition probabilities: [S, A, S] `P[s, a, s']` with
            layout "SAS", or [A, S, S] `P[a, s, s']` with layout "ASS"
            (pymdptoolbox's, as `to_mdptoolbox` returns).
          R: float [S, A] expected rewards (either layout), or rewards of each
            transition: [S, A, S] with layout "SAS", [A, S, S] with "ASS".
          terminal: bool [S] absorbing states (default: none).
          gamma: discount in (0, 1].
          dtype: float dtype (default: that of P).
          layout: "SAS" | "ASS", the axis order of P (and of a 3D R).

        The round trips: `from_dense(*mdp.to_dense(with_terminal=True),
        gamma=mdp.gamma)`, and `from_dense(*to_mdptoolbox(mdp), terminal=...,
        layout="ASS")`.
        """
        next_state, prob, reward = _dense.compress(P, R, layout)
        dtype = _checks.float_dtype(dtype, prob)
        return cls.from_successors(next_state, prob, reward, terminal, gamma, dtype)

    @classmethod
    def from_gymnasium(cls, env, gamma=0.99, *, dtype=None) -> TabularMDP:
        """From a Gymnasium env exposing the toy-text table `env.unwrapped.P`
        (FrozenLake, CliffWalking, Taxi). Needs the `gym` extra; terminal states
        are found as `mfpt_jax.envs.gymnasium` documents."""
        P, sizes = _toytext.env_table(env)
        arrays = _toytext.successor_arrays(P, **sizes)
        dtype = _checks.float_dtype(dtype, jnp.zeros(()))
        mdp = cls.from_successors(*arrays, gamma, dtype)
        precision.check_mdp(mdp, stacklevel=3)
        return mdp

    def to_dense(self, dtype=None, *, with_terminal: bool = False):
        """The dense model: (P [S, A, S], R [S, A, S]), or (P, R, terminal [S])
        with `with_terminal=True`.

        R is the probability-weighted mean reward of the slots that lead to s'
        (0 where P is 0); duplicate successors are summed into P. Terminal
        states keep their stored rows (they are absorbing for the solvers,
        which never back them up); the mask tells them apart. Builds S x S
        arrays: only for models that fit in memory.

        Args:
          dtype: float dtype of P and R (default: the model's). float64 needs
            64-bit JAX (`JAX_ENABLE_X64=1`); a float32 model's probabilities are
            widened exactly, not recomputed.
          with_terminal: also return the bool [S] terminal mask.
        """
        dtype = self.dtype if dtype is None else _dense.dense_dtype(dtype)
        P, R = _dense.expand(self.next_state, self.prob, self.reward, dtype)
        if with_terminal:
            return P, R, self.terminal
        return P, R


def q_values(mdp: TabularMDP, values: jax.Array) -> jax.Array:
    """One Bellman backup of every pair: Q[s, a] = sum_k p (r + gamma V[s'_k]).

    Terminal states get Q = 0. Works under `jit`/`vmap` (shapes are checked,
    values are not).

    Args:
      mdp: the model.
      values: [S] state values.

    Returns:
      [S, A] action values.
    """
    _checks.mdp(mdp)
    values = _checks.values(values, mdp.num_states)
    return _q_values(mdp, values)


def _q_values(mdp, values):
    q = jnp.sum(mdp.prob * (mdp.reward + mdp.gamma * values[mdp.next_state]), -1)
    return jnp.where(mdp.terminal[:, None], 0.0, q)


def bellman_backup(mdp: TabularMDP, values: jax.Array) -> jax.Array:
    """max_a Q[s, a] for every state: [S]."""
    return q_values(mdp, values).max(-1)


def greedy(mdp: TabularMDP, values: jax.Array) -> jax.Array:
    """Greedy policy of the values (ties go to the lowest action): int32 [S]."""
    return jnp.argmax(q_values(mdp, values), -1).astype(jnp.int32)


def policy_chain(mdp: TabularMDP, policy: jax.Array):
    """The Markov chain of a deterministic policy in successor-list form.

    Returns:
      (next_state [S, K], prob [S, K], reward [S, K]).
    """
    take = lambda x: jnp.take_along_axis(x, policy[:, None, None], 1)[:, 0]  # noqa: E731
    return take(mdp.next_state), take(mdp.prob), take(mdp.reward)


EVAL_METHODS = ("auto", "dense", "jacobi")


def policy_evaluation(
    mdp: TabularMDP, policy, *, method: str = "auto", checked: bool = False
) -> jax.Array:
    """Exact value of a deterministic policy: V = r_pi + gamma P_pi V.

    Solved on the non-terminal states (terminal states have V = 0). With gamma = 1
    the value is the limit of the expected N-step return: finite where the
    non-zero rewards stop almost surely (a loop that never terminates on zero
    reward earns 0), +inf / -inf where a recurrent class with positive / negative
    mean reward per step can be entered; where both can, the sign of the mean
    reward per step decides, and a zero mean gives -inf (never NaN). See
    `_undiscounted_split`.

    Works inside `jit`: a policy captured from outside is checked on the host as
    usual; a traced policy is not (out-of-range actions give unspecified values)
    unless `checked=True` and the call runs under `jax.experimental.checkify`::

        f = checkify.checkify(jax.jit(lambda pi: policy_evaluation(mdp, pi,
                                                                   checked=True)))
        err, v = f(pi); err.throw()

    Args:
      mdp: the model.
      policy: int [S] action of each state.
      method: "auto" | "dense" (`jnp.linalg.solve`) | "jacobi" (fixed-point
        iteration V <- r + gamma P V on the successor lists); "auto": dense up to
        `chain.EVAL_DENSE_MAX_STATES` states. "iterative" is a deprecated alias
        of "jacobi".
      checked: add checkify checks of traced policy entries.

    Returns:
      [S] values.
    """
    _checks.mdp(mdp)
    S, A, _ = mdp.next_state.shape
    if method == "iterative":
        _deprecated_method("policy_evaluation", "iterative", "jacobi")
        method = "jacobi"
    _checks.choice(method, "method", EVAL_METHODS)
    policy = _checks.policy(policy, S, A, checked=checked)
    if method == "auto":
        method = "dense" if S <= chain.EVAL_DENSE_MAX_STATES else "jacobi"
    return _policy_evaluation(mdp, policy, method=method)


def _deprecated_method(where, old, new):
    import warnings

    warnings.warn(
        f'{where}: method="{old}" is deprecated, use method="{new}"',
        DeprecationWarning,
        stacklevel=3,
    )


@functools.partial(jax.jit, static_argnames=("method",))
def _policy_evaluation(mdp, policy, *, method):
    nxt, prob, rew = policy_chain(mdp, policy)
    b = jnp.where(mdp.terminal, 0, jnp.sum(prob * rew, -1))
    S = nxt.shape[0]

    def discounted():
        return ~mdp.terminal, jnp.zeros(S, jnp.int32)

    def undiscounted():
        return _undiscounted_split(mdp.terminal, nxt, prob, b)

    active, sign = lax.cond(mdp.gamma < 1, discounted, undiscounted)
    if method == "dense":
        v = chain.solve_dense(nxt, prob, b, active, mdp.gamma)
    else:
        tol = 1e-12 if mdp.dtype.itemsize >= 8 else 1e-7
        v, _, _ = chain.solve_iterative(
            nxt, prob, b, active, mdp.gamma, tol=tol, max_iters=10_000_000
        )
    inf = jnp.array(jnp.inf, v.dtype)
    return jnp.where(active, v, jnp.where(sign > 0, inf, jnp.where(sign < 0, -inf, 0)))


def _undiscounted_split(terminal, nxt, prob, b):
    """The gamma = 1 case of `policy_evaluation`: which states have a finite value.

    The value is the limit of the expected N-step return, lim_N E[sum_{t<N} r_t],
    with b the expected reward per step (0 on terminal states, which absorb).

      * A state is *settled* if it cannot reach a state with b != 0: its value is
        0 (terminal states, zero-reward loops that never terminate).
      * A state that reaches the settled set almost surely collects non-zero
        rewards finitely often: its value is finite, the linear solve on the
        *active* set (finite, not settled).
      * Otherwise it enters, with positive probability, a recurrent class whose
        rewards are not all 0, and the return grows like g(s) N with g the
        long-run mean reward per step. If every such class it can enter has
        rewards of one sign only, g(s) has that sign (graph analysis, exact).
        Where both signs can occur (a recurrent class with mixed rewards, or
        classes of both signs), g(s) = lim_t (P_lazy^t b)(s) is computed by power
        iteration on the lazy chain (I + P) / 2 (same recurrent classes, always
        aperiodic): +inf if g(s) > sqrt(eps) max(1, |b|), -inf otherwise. A zero
        mean (an undefined or oscillating expectation, e.g. +inf and -inf equally
        likely) is thus reported as -inf, never NaN.

    Returns:
      (active bool [S], sign int32 [S]): sign is +1 / -1 where the value is
      +inf / -inf, 0 elsewhere.
    """
    S = nxt.shape[0]
    self_loop = jnp.zeros_like(prob).at[:, 0].set(1)
    n = jnp.where(terminal[:, None], jnp.arange(S)[:, None], nxt)
    p = jnp.where(terminal[:, None], self_loop, prob)
    # Three seeds at once: rewards != 0, > 0, < 0. With R1 = "can reach the
    # seed", a state sees the seed only finitely often iff it reaches ~R1 almost
    # surely, i.e. (chain.almost_sure) it is not in R3 = reaches(~R2, blocked=~R1)
    # with R2 = reaches(~R1). Three `reaches` per stage, three stages. (Not a vmap
    # of `reaches`: checkify rejects batched while loops, and `checked=True` runs
    # this under checkify.)
    seeds = jnp.stack([b != 0, b > 0, b < 0])

    def reach(n, p, seed, blocked):
        return jnp.stack(
            [chain.reaches(n, p, seed[j], blocked[j]) for j in range(seed.shape[0])]
        )

    def stage(i, r):
        seed = jnp.where(i == 0, seeds, ~r[jnp.maximum(i - 1, 0)])
        blocked = (i == 2) & ~r[0]
        return r.at[i].set(reach(n, p, seed, blocked))

    r = lax.fori_loop(0, 3, stage, jnp.zeros((3, 3, S), bool))
    settled, finite = ~r[0, 0], ~r[2, 0]
    pos, neg = r[2, 1], r[2, 2]  # rewards of that sign forever, with prob > 0
    both = pos & neg
    g = _mean_reward(n, p, b, jnp.any(both))
    thr = jnp.sqrt(jnp.finfo(b.dtype).eps) * jnp.maximum(1.0, jnp.max(jnp.abs(b)))
    up = jnp.where(both, g > thr, pos)
    sign = jnp.where(finite, 0, jnp.where(up, 1, -1)).astype(jnp.int32)
    return finite & ~settled & ~terminal, sign


def _mean_reward(n, p, b, needed, max_iters=100_000):
    """g = lim_t P_lazy^t b, the long-run mean reward per step [S] (power
    iteration on the lazy chain x <- (x + P x) / 2; no iterations unless
    `needed`). Stops when a step changes x by <= 16 eps max|b|."""
    bscale = jnp.maximum(1.0, jnp.max(jnp.abs(b)))
    goal = 16 * jnp.finfo(b.dtype).eps * bscale

    def cond(c):
        return needed & (c[1] < max_iters) & (c[2] > goal)

    def body(c):
        x, it, _ = c
        new = 0.5 * (x + chain.pdot(n, p, x))
        return new, it + 1, jnp.max(jnp.abs(new - x))

    inf = jnp.array(jnp.inf, b.dtype)
    g, _, _ = lax.while_loop(cond, body, (b, jnp.array(0), inf))
    return g
