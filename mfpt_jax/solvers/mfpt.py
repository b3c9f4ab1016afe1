"""Mean first passage times of a policy's chain (paper Eq. 5-7).

For a deterministic policy pi and a target set G, mu[s] is the expected number of
steps to first enter G from s in the chain P_pi[s, s'] = P[s, pi(s), s']; mu = 0 on
G. Where G is reached with probability < 1, mu = inf. The almost-sure set is found
by graph analysis first (`chain.almost_sure`), then

    mu[s] = 1 + sum_{s'} P_pi[s, s'] mu[s']      for s in the almost-sure set \\ G

is solved on those states only: a nonsingular system, so no leak or clipping is
ever needed, and no NaN can appear.

Methods (accuracy per dtype; S states, K successors per state):
  * "dense": `jnp.linalg.solve` on the masked S x S system. O(S^2) memory and
    O(S^3) time; exact up to rounding: relative error ~ cond * eps, in practice
    ~1e-12 (float64) and ~1e-4..1e-3 (float32) on grid chains whose MFPTs reach
    10^3..10^4. `auto` picks it for S <= `chain.DENSE_MAX_STATES`.
  * "block_gs": block Gauss-Seidel on the successor lists (`chain.solve_ordered`),
    in the order of the path lengths that the reachability analysis returns, so
    under a goal-directed policy most successors are updated before the states
    that read them. O(S K) memory and work per sweep, never an S x S array.
    Stops when the largest change of a sweep is <= tol, which bounds the true
    residual, and with it EVERY state's relative error: |mu_hat - mu| <= tol * mu
    (default tol 1e-10 in float64, 1e-6 in float32), but never below the rounding
    floor 16 eps max(mu) (float64: ~4e-12 for MFPTs of 10^3; float32: ~2e-4
    relative at MFPTs of 10^2, ~2e-3 at 10^3; bounds, the errors seen are
    smaller) or after `max_iters` sweeps. Measured on open grids with slip 0.1
    under a goal-directed policy: ~80 sweeps (316 x 316) and ~190 (1000 x 1000)
    to 1e-10, answers within 1e-13 of SciPy's spsolve. Slow for near-random
    walks (as any stationary iteration: then cap `max_iters`). `auto` picks it
    above `chain.DENSE_MAX_STATES`.
  * "jacobi": plain fixed-point iteration x <- 1 + P x (`chain.solve_iterative`),
    stopping at relative change `tol` (change / max(1, max mu)) or `max_iters`;
    kept as a reference, typically 5x more sweeps than "block_gs".
"iterative" is a deprecated alias of "block_gs" (DeprecationWarning).
Reachability (the exact inf pattern) is graph analysis, exact for every method
(`chain.almost_sure_levels`: pointer doubling along the most probable successor,
then BFS steps, until closed).
Terminal states of the MDP that are not targets are absorbing in the chain, so
they (and states that can be trapped in them) get inf.

Under `jit`. `mfpt` can be called inside a jitted function. A policy or target
captured from outside is checked on the host as usual; traced ones are checked
for shape and dtype only, so an out-of-range traced action gives unspecified
values (NaN, inf or garbage) rather than an error. With `checked=True`, traced
values are checked by `jax.experimental.checkify`; run the call under
`checkify.checkify` and throw its error::

    from jax.experimental import checkify
    f = checkify.checkify(jax.jit(lambda pi: mfpt(mdp, pi, goal, checked=True)))
    err, mu = f(pi)
    err.throw()   # JaxRuntimeError: policy entries must lie in [0, A), got ...
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from mfpt_jax import _checks, chain
from mfpt_jax.mdp import TabularMDP, policy_chain

# "iterative": deprecated alias of "block_gs" (still accepted, and what
# `AgentConfig.mfpt_method` spells it until it is renamed there).
METHODS = ("auto", "dense", "block_gs", "jacobi", "iterative")


def _default_tol(dtype):
    return 1e-10 if jnp.dtype(dtype).itemsize >= 8 else 1e-6


def absorbing_chain(mdp: TabularMDP, policy, target):
    """The policy's chain with terminal and target states made absorbing.

    Returns (next_state [S, K], prob [S, K]); absorbing rows are a self-loop in
    slot 0.
    """
    nxt, prob, _ = policy_chain(mdp, policy)
    stop = mdp.terminal | target
    S, K = nxt.shape
    self_loop = jnp.zeros((S, K), prob.dtype).at[:, 0].set(1)
    nxt = jnp.where(stop[:, None], jnp.arange(S)[:, None], nxt)
    prob = jnp.where(stop[:, None], self_loop, prob)
    return nxt, prob


@functools.partial(jax.jit, static_argnames=("method", "max_iters"))
def _mfpt(mdp, policy, target, tol, *, method, max_iters):
    nxt, prob = absorbing_chain(mdp, policy, target)
    sure, level = chain.almost_sure_levels(nxt, prob, target)
    active = sure & ~target
    ones = jnp.ones(prob.shape[0], prob.dtype)
    if method == "dense":
        mu = chain.solve_dense(nxt, prob, ones, active, 1.0)
    elif method == "jacobi":
        mu, _, _ = chain.solve_iterative(
            nxt, prob, ones, active, 1.0, tol=tol, max_iters=max_iters
        )
    else:  # "block_gs" (or its old name "iterative")
        mu, _, _ = chain.solve_ordered(
            nxt, prob, ones, active, 1.0, level, tol=tol, max_iters=max_iters
        )
    mu = jnp.where(target, 0.0, mu)
    return jnp.where(sure, mu, jnp.inf)


def mfpt(
    mdp: TabularMDP,
    policy,
    target,
    *,
    method: str = "auto",
    tol: float | None = None,
    max_iters: int = 1_000_000,
    checked: bool = False,
) -> jax.Array:
    """Mean first passage times into `target` under a deterministic policy.

    Args:
      mdp: the model.
      policy: int [S] action of each state.
      target: a state index, or a bool mask [S] of target states.
      method: "auto" | "dense" | "block_gs" | "jacobi" (see the module docstring;
        "iterative" is a deprecated alias of "block_gs").
      tol: relative tolerance of the iterative methods.
      max_iters: sweep cap of the iterative methods.
      checked: add checkify checks of traced policy and target values (see the
        module docstring, "Under jit").

    Returns:
      mu [S]: 0 on the target, inf where it is reached with probability < 1.
    """
    _checks.mdp(mdp)
    S, A, _ = mdp.next_state.shape
    _checks.choice(method, "method", METHODS)
    if method == "iterative":
        import warnings

        warnings.warn(
            'mfpt: method="iterative" is deprecated, use method="block_gs"',
            DeprecationWarning,
            stacklevel=2,
        )
        method = "block_gs"
    policy = _checks.policy(policy, S, A, checked=checked)
    target = _checks.target_mask(target, S, checked=checked)
    max_iters = _checks.positive_int(max_iters, "max_iters")
    if tol is None:
        tol = _default_tol(mdp.dtype)
    tol = _checks.positive_float(tol, "tol")
    if method == "auto":
        method = "dense" if S <= chain.DENSE_MAX_STATES else "block_gs"
    return _mfpt(mdp, policy, target, tol, method=method, max_iters=max_iters)


def mfpt_order(mu: jax.Array) -> jax.Array:
    """States sorted by increasing MFPT, inf last, ties by state index: int32 [S]."""
    return jnp.argsort(mu, stable=True).astype(jnp.int32)
