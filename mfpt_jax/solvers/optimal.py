"""Optimal values and an optimal *proper* policy, at any discount (gamma = 1 too).

A greedy argmax of V* is not enough at gamma = 1: on a task that pays only at the
goal (FrozenLake), bumping into a wall keeps V* unchanged, so it ties with the
moves that lead on, and a lowest-index argmax can pick the wall forever (its value
is then 0, not V*). The optimal policy here is chosen among the value-optimal
actions so that it reaches the target (the terminal states) almost surely where
that is possible, with the fewest expected steps (the library's MFPT) as the
tie-breaker:

    V = value_iteration(mdp).values                  # dtype-appropriate tol
    repeat:                                          # policy iteration, 1-2 rounds
        optimal[s, a] = Q(s, a; V) >= max_a Q(s, a; V) - tol_s
        pi = a proper policy among the optimal actions, where one exists
             (almost-sure winning set of the optimal pairs, by breadth-first
             search on the host, only if VI's greedy policy is not proper),
             then policy improvement on expected steps (`mfpt`) among them
        V = policy_evaluation(mdp, pi)              # exact
    until no action improves on V by more than tol_s

with tol_s = rtol * max(|V(s)|, max |expected reward|) (rtol 1e-9 in float64,
1e-5 in float32). The values are those of one exact linear solve, as before: at
gamma < 1 they equal the exact value of value iteration's greedy policy up to
rounding (or up to tol_s where near-ties are broken differently). At gamma = 1
they follow `policy_evaluation`'s convention (a loop that never terminates on zero
reward earns 0; +inf / -inf where rewards of one sign go on forever). Value
iteration is the warm start: at gamma = 1 it skips the states that cannot reach a
terminal state at all (they are valued by the exact evaluation), so it does not
run to its sweep cap on a loop that pays -1 forever.

These run once per training run on a concrete model, on the host, outside jit.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mfpt_jax import _checks
from mfpt_jax.mdp import TabularMDP, policy_evaluation
from mfpt_jax.solvers.mfpt import mfpt
from mfpt_jax.solvers.vi import value_iteration

__all__ = ["optimal_policy", "optimal_values"]

_MAX_ROUNDS = 50  # policy-iteration rounds on values (1-2 after value iteration)
_MFPT_ROUNDS = 10  # policy-improvement rounds on expected steps


def optimal_values(mdp: TabularMDP) -> jax.Array:
    """V* [S]: the exact value of `optimal_policy` (see the module docstring).

    Args:
      mdp: a concrete model (not traced), any gamma in (0, 1].

    Returns:
      [S] optimal values; terminal states 0. At gamma = 1: 0 where the best one can
      do is never terminate on zero reward, +inf / -inf as in `policy_evaluation`.
    """
    return _solve(mdp)[1]


def optimal_policy(mdp: TabularMDP) -> jax.Array:
    """An optimal deterministic policy that reaches the terminal states almost
    surely wherever some value-optimal policy does, with the fewest expected
    steps among those (up to `_MFPT_ROUNDS` rounds of policy improvement).

    Args:
      mdp: a concrete model (not traced), any gamma in (0, 1].

    Returns:
      int32 [S] action of each state (terminal states: the lowest-index action).
    """
    return _solve(mdp)[0]


def _tolerances(dtype):
    """(value-iteration tol, relative tie tolerance) per dtype."""
    return (1e-10, 1e-9) if jnp.dtype(dtype).itemsize >= 8 else (1e-4, 1e-5)


def _solve(mdp):
    _checks.mdp(mdp)
    if not _checks.is_concrete(*mdp):
        raise TypeError(
            "optimal_values/optimal_policy need a concrete mdp: call them outside "
            "jit/vmap (they run once per training run, on the host)"
        )
    vi_tol, rtol = _tolerances(mdp.dtype)
    m = _HostModel(mdp)
    vi_mdp = mdp
    if m.gamma >= 1.0 and m.terminal.any():
        # states with no path to a terminal state are valued exactly below; in
        # value iteration they would only drift (e.g. by -1 per sweep forever)
        can = m.reaches(m.live, m.terminal) >= 0
        vi_mdp = mdp._replace(terminal=jnp.asarray(m.terminal | ~can))
    sol = value_iteration(vi_mdp, tol=vi_tol, max_sweeps=100_000)
    v, pi = np.asarray(sol.values), np.asarray(sol.policy)
    for _ in range(_MAX_ROUNDS):
        q = m.q(v)
        best = q.max(-1)
        allowed = q >= (best - m.tie_tol(best, rtol))[:, None]
        pi = np.where(allowed[m.states, pi], pi, q.argmax(-1))
        if m.terminal.any():
            pi = _proper_tiebreak(mdp, m, allowed, pi, rtol)
        pi_jax = jnp.asarray(pi, jnp.int32)
        v = np.asarray(policy_evaluation(mdp, pi_jax))
        q = m.q(v)
        if not np.any(q > (v + m.tie_tol(v, rtol))[:, None]):
            return pi_jax, jnp.asarray(v)
        pi = np.asarray(pi_jax)
    warnings.warn(
        f"optimal_values: policy iteration did not settle in {_MAX_ROUNDS} rounds",
        RuntimeWarning,
        stacklevel=3,
    )
    return jnp.asarray(pi, jnp.int32), jnp.asarray(v)


class _HostModel:
    """The model as NumPy arrays, with the few host-side operations needed."""

    def __init__(self, mdp):
        self.next_state = np.asarray(mdp.next_state)
        self.prob = np.asarray(mdp.prob)
        self.reward = np.asarray(mdp.reward)
        self.terminal = np.asarray(mdp.terminal)
        self.gamma = float(mdp.gamma)
        S = self.next_state.shape[0]
        self.states = np.arange(S)
        self.live = self.prob > 0  # [S, A, K]
        b = np.sum(self.prob * self.reward, -1)
        unit = np.max(np.abs(np.where(self.terminal[:, None], 0, b)), initial=0)
        self.unit = unit if unit > 0 else 1.0  # the value scale of one step

    def q(self, v):
        """Q [S, A] of values that may be +-inf: padding slots read nothing, and a
        pair that can reach both +inf and -inf gets -inf (never NaN)."""
        succ = self.reward + self.gamma * v[self.next_state]
        with np.errstate(invalid="ignore"):
            q = np.sum(np.where(self.live, self.prob * succ, 0), -1)
        q = np.where(np.isnan(q), -np.inf, q)
        return np.where(self.terminal[:, None], 0.0, q)

    def tie_tol(self, v, rtol):
        """rtol * max(|v|, unit) [S] (the finite part of v)."""
        scale = np.where(np.isfinite(v), np.abs(v), 0)
        return rtol * np.maximum(scale, self.unit)

    def reaches(self, pairs, seed):
        """Backward breadth-first search through the live slots of `pairs`
        (bool [S, A, K]): hops from each state into `seed`, -1 if none [S]."""
        S = self.states.size
        s, _, _ = np.nonzero(pairs)
        t = self.next_state[pairs]
        order = np.argsort(t, kind="stable")
        src = s[order]
        start = np.searchsorted(t[order], np.arange(S + 1))
        level = np.where(seed, 0, -1)
        frontier = np.flatnonzero(seed)
        d = 0
        while frontier.size:
            lo, hi = start[frontier], start[frontier + 1]
            n = hi - lo
            offset = np.repeat(lo - np.cumsum(n) + n, n)
            pred = src[np.arange(n.sum()) + offset]
            pred = np.unique(pred[level[pred] < 0])
            d += 1
            level[pred] = d
            frontier = pred
        return level


def _proper_tiebreak(mdp, m, allowed, pi, rtol):
    """Among the allowed pairs, a policy that reaches the terminal states almost
    surely wherever one exists, then fewer expected steps (policy improvement on
    MFPT, restricted to allowed pairs that stay in the winning set W)."""
    target = mdp.terminal
    mu = np.asarray(mfpt(mdp, jnp.asarray(pi, jnp.int32), target))
    ok, win = allowed, np.ones(pi.shape, bool)
    if not np.all(np.isfinite(mu)):
        pi, ok, win = _make_proper(m, allowed, pi, np.isfinite(mu))
        mu = np.asarray(mfpt(mdp, jnp.asarray(pi, jnp.int32), target))
    for _ in range(_MFPT_ROUNDS):
        with np.errstate(invalid="ignore"):
            cost = 1.0 + np.sum(np.where(m.live, m.prob * mu[m.next_state], 0), -1)
        cost = np.where(ok, cost, np.inf)  # [S, A]; inf if a successor has mu inf
        best = cost.argmin(-1)
        with np.errstate(invalid="ignore"):
            gain = mu - cost[m.states, best]
        switch = win & ~m.terminal & np.isfinite(mu) & (gain > rtol * mu)
        if not switch.any():
            break
        pi = np.where(switch, best, pi)
        mu = np.asarray(mfpt(mdp, jnp.asarray(pi, jnp.int32), target))
    return pi


def _make_proper(m, allowed, pi, sure):
    """Proper policy on the almost-sure winning set of the allowed pairs.

    The winning set W (states from which some policy using allowed pairs only
    reaches the target with probability 1) is the usual fixed point::

        W = all states
        while W changes:
            ok = allowed pairs whose every successor lies in W
            W = W & (states with a path into the target through ok pairs)

    On W, states that already reach the target almost surely under `pi` (`sure`)
    keep it; the others take an ok pair with a successor closer to the target
    (in hops through ok pairs), which makes the policy proper on W: each step
    gets closer with positive probability and never leaves W. Outside W `pi` is
    kept. Policy improvement on expected steps from a proper policy stays proper
    (stochastic shortest path with unit cost per step).

    Returns:
      (pi int [S], ok bool [S, A], W bool [S]).
    """
    win = np.ones(pi.shape, bool)
    while True:
        ok = allowed & np.all(~m.live | win[m.next_state], -1)
        level = m.reaches(m.live & ok[:, :, None], m.terminal)
        new = win & (level >= 0)
        if np.array_equal(new, win):
            break
        win = new
    lv = np.where(level >= 0, level, np.iinfo(level.dtype).max)
    closer = ok & np.any(m.live & (lv[m.next_state] < lv[:, None, None]), -1)
    step = np.where(closer[m.states, pi], pi, closer.argmax(-1))
    keep = sure | ~win | m.terminal
    return np.where(keep, pi, step), ok, win
