"""Dtype policy: how deep a goal-directed problem each float dtype can solve.

Why depth matters. In a task that pays a step reward c every step and R on
entering the goal, the optimal value of a state d steps from the goal is (no slip)

    V(d) = c (1 - gamma^(d-1)) / (1 - gamma) + gamma^(d-1) R,

so the Q-value gap that tells the optimal action (advance to depth d - 1) from one
that does not is

    margin(d) = gamma^(d-1) (|c| + (1 - gamma) R)          (exact without slip)

while the values themselves stay of size |V(d)| ~ |c| / (1 - gamma). Floating point
resolves a difference only down to ~eps |V|. Once margin(d) < ~eps |V(d)| the two
Q-values round to the same number and the greedy action at depth d is noise (ties
go to the lowest action index). The margin is absolute, the values have a large
common offset c / (1 - gamma): that offset is what eats the precision. A task with
c = 0 (pure discounting) has no such limit (relative precision is scale-free).

With slip probability p (a uniformly random action replaces the chosen one), the
value differences between depth levels decay per level by rho instead of gamma:
rho is the smallest root of rho = gamma (q_minus + q_zero rho + q_plus rho^2), the
generating function of one level's passage time, with q_minus / q_zero / q_plus the
probabilities of moving one level closer / staying / one level away when heading
for the goal (2D king moves: 1 - p + 3p/9, 3p/9, 3p/9; 3D face moves, worst case
on an axis: 1 - p + p/7, p/7, 5p/7), and the chosen action only moves the
(1 - p) part. So

    margin(d) ~ (1 - p) gamma (R - V_inf) (1 - rho) rho^(d-2),  V_inf = c / (1 - gamma).

The rule. The greedy action at depth d is reliable iff

    margin(d) >= KAPPA * eps(dtype) * (|V_inf| + |R - V_inf| rho^(d-2)),   KAPPA = 2,

and a problem is within a dtype's reach iff every state that reaches the goal is
at most `max_reliable_depth` steps (shortest path) from it.

Measured (benchmarks/precision_rule.py; open 3 x L strips and 256 x 256 squares,
step reward -1, goal reward 100, value iteration to its fixed point; oracle: the
action must advance one level). First wrong level, measured / rule:

    dtype    slip   gamma 0.9    gamma 0.95   gamma 0.99
    float32  0      161 / 146    304 / 274    1300 / 1129
    float32  0.1    145 / 133    260 / 248    1092 / 1017
    float32  0.5     87 / 81     148 / 145     605 / 571
    float64  0      352 / 337    696 / 666    >2599 / 3129
    float64  0.1    314 / 306    630 / 602    >2599 / 2818
    float64  0.5    192 / 186    358 / 351    1633 / 1582

Squares gave the same levels as strips. At the first wrong level the ratio
margin / (eps |V|) was 0.26-0.45 over 13 reward settings (R in 0..10^4, c in
-5..-0.1), so KAPPA = 2 keeps the rule below every measurement.

What each dtype guarantees (default rewards R = 100, c = -1, no slip; slip lowers
the numbers as in the table):
  * float64: optimal greedy policies to depth ~337 (gamma 0.9), ~666 (0.95),
    ~3129 (0.99); for gamma = 1 to ~10^15 (the offset only grows linearly).
  * float32: ~146 (0.9), ~274 (0.95), ~1129 (0.99); gamma = 1 to ~4 * 10^6. A
    30 x 30 grid at gamma 0.99 is far inside; a 150-step maze at gamma 0.9 is not.
  * float16 / bfloat16: ~60 / ~39 at gamma 0.9; not for planning.
Near ties are another matter: two actions whose exact values differ by less than
~eps |V| (with slip, the moves that all advance a level differ only through where
the slips land) are decided by rounding at any depth. Such a choice loses at most
~eps |V| per state: optimal to the dtype's precision, not exactly. In float32 with
slip 0.1 the first choice losing more than eps |V(s)| came at level 78 / 122 / 241
(max loss 2e-6..2e-5 on values of size 10..100).

Solver tolerance is a second limit, in every dtype: a solver that stops once a
sweep changes V by <= tol has |V - V*| <= tol gamma / (1 - gamma), which hides
the margin beyond the depth where margin(d) < 2 tol gamma / (1 - gamma). With the
default tol = 1e-6 that bound is 127 / 234 / 918 (gamma 0.9 / 0.95 / 0.99); Jacobi
VI from V = 0 measured first wrong at 178 / 363 / 1836 *in float64* (no slip) and
153 / 303 / 1380 (slip 0.1). `max_reliable_depth(..., tol=tol)` includes it; use a
tol well below the margin for deep tasks.

`GridWorld.to_mdp` and `TabularMDP.from_gymnasium` warn (`PrecisionWarning`) when
the model's deepest goal-reaching state is beyond the rule for the requested dtype;
`check_mdp` runs the same check on any model.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

KAPPA = 2.0

__all__ = [
    "KAPPA",
    "PrecisionWarning",
    "X64Warning",
    "check_depth",
    "check_mdp",
    "depth_decay",
    "goal_depths",
    "grid_goal_depth",
    "max_reliable_depth",
]


class PrecisionWarning(UserWarning):
    """The requested float dtype cannot resolve the optimal policy everywhere."""


class X64Warning(PrecisionWarning):
    """float64 was requested while JAX runs without x64: float32 is used.

    Enable 64-bit floats with `JAX_ENABLE_X64=1` in the environment or
    `jax.config.update("jax_enable_x64", True)` before creating arrays.
    """


def _eps(dtype) -> float:
    import jax.numpy as jnp

    return float(jnp.finfo(jnp.dtype(dtype)).eps)


def _depth(x):
    """floor(x) as an int >= 1; math.inf beyond 2^53 (no grid is that deep)."""
    x = float(x)
    if not x >= 1.0:  # also NaN
        return 1
    return math.inf if x >= 2.0**53 else int(math.floor(x))


def depth_decay(gamma, slip=0.0, *, ndim=2):
    """Per-level decay rho of value differences (see the module docstring).

    Args:
      gamma: discount in (0, 1].
      slip: probability that a uniformly random action replaces the chosen one.
      ndim: 2 (9 king moves incl. stay) or 3 (7 face moves incl. stay; worst
        case, on an axis to the goal).

    Returns:
      (rho, q_minus, q_plus): the decay and the per-step probabilities of moving
      one level closer / farther when heading for the goal.
    """
    p = float(slip)
    if ndim == 2:
        q_minus, q_zero, q_plus = 1 - p + 3 * p / 9, 3 * p / 9, 3 * p / 9
    else:
        q_minus, q_zero, q_plus = 1 - p + p / 7, p / 7, 5 * p / 7
    g = float(gamma)
    a, b, c = g * q_plus, g * q_zero - 1.0, g * q_minus
    # Smallest root of a rho^2 + b rho + c = 0 (b < 0), in the cancellation-free form.
    rho = 2 * c / (-b + math.sqrt(max(b * b - 4 * a * c, 0.0)))
    return min(rho, 1.0), q_minus, q_plus


def max_reliable_depth(
    gamma,
    *,
    goal_reward=100.0,
    step_reward=-1.0,
    dtype="float32",
    slip=0.0,
    ndim=2,
    tol=None,
):
    """The deepest level (steps to the goal) whose greedy action the rule trusts.

    Args:
      gamma: discount in (0, 1].
      goal_reward, step_reward: R and c of the task.
      dtype: the float dtype of the model.
      slip: slip probability; ndim: 2 or 3 (move set, see `depth_decay`).
      tol: if given, also the limit of a solver stopped at sweep change `tol`
        (module docstring).

    Returns:
      An int >= 1, or `math.inf` where no depth is limited (c = 0 and gamma < 1
      up to underflow, or gamma = 1 beyond 2^53).
    """
    eps = _eps(dtype)
    g = float(gamma)
    R, c, p = float(goal_reward), float(step_reward), float(slip)
    rho, q_minus, q_plus = depth_decay(g, p, ndim=ndim)
    if p >= 1.0:
        return math.inf  # every action is replaced: all policies are equal
    if g >= 1.0 or rho >= 1.0:
        # Undiscounted: V(d) ~ R + c tau (d - 1), margin ~ (1 - p) |c| tau with tau
        # the expected steps per level; fails once d ~ (1 - p) / (KAPPA eps).
        if c == 0.0:
            return math.inf
        drift = max(q_minus - q_plus, 1e-12)
        tau = 1.0 / drift
        with np.errstate(all="ignore"):
            d = (
                1
                + (
                    np.float64((1 - p) * tau) / (KAPPA * eps)
                    - np.float64(abs(R)) / np.float64(abs(c))
                )
                / tau
            )
        d_prec = _depth(d)
    else:
        v_inf = c / (1 - g)
        amp = abs(R - v_inf)
        bracket = amp * ((1 - p) * g * (1 - rho) - KAPPA * eps)
        if amp == 0.0 or bracket <= 0.0:
            d_prec = 1
        elif v_inf == 0.0:
            d_prec = math.inf
        else:
            logs = math.log(bracket) - math.log(KAPPA * eps) - math.log(abs(v_inf))
            d_prec = _depth(2 + logs / -math.log(rho))
    if tol is None:
        return d_prec
    if g >= 1.0 or rho >= 1.0:
        return d_prec  # no contraction bound without discounting
    # A solver stopped at sweep change tol has |V - V*| <= tol gamma / (1 - gamma);
    # the action at depth d is safe while margin(d) exceeds twice that.
    amp = abs(R - c / (1 - g))
    head = (1 - p) * g * amp * (1 - rho) * (1 - g) / (2 * g * float(tol))
    if not head > 1.0:
        return 1
    return min(d_prec, _depth(2 + math.log(head) / -math.log(rho)))


def check_depth(depth, dtype, where="", *, stacklevel=2, **rule):
    """Warns with `PrecisionWarning` if `depth` exceeds `max_reliable_depth`.

    Returns:
      True if within reach.
    """
    limit = max_reliable_depth(dtype=dtype, **rule)
    if depth <= limit:
        return True
    import jax.numpy as jnp

    name = jnp.dtype(dtype).name
    warnings.warn(
        f"{where}a goal-reaching state is at least {depth} steps from the goal, "
        f"but {name} resolves the optimal action only to depth ~{limit} at "
        f"gamma={rule.get('gamma')}: value differences shrink like gamma^d below "
        f"{name}'s eps * |V| (see mfpt_jax.precision). Use float64 "
        "(jax_enable_x64), a gamma closer to 1, or a shallower map.",
        PrecisionWarning,
        stacklevel=stacklevel + 1,
    )
    return False


def goal_depths(succ, goal) -> np.ndarray:
    """Shortest-path steps from every state to the goal set: int64 [S], -1 where
    unreachable.

    Breadth-first search backwards from the goal over the edges s -> succ[s, j]
    (any successor slot), O(S J) time and memory.

    Args:
      succ: int [S, J] successors of each state (all actions/outcomes).
      goal: int index or bool mask [S].
    """
    succ = np.asarray(succ)
    S = succ.shape[0]
    src = np.repeat(np.arange(S), succ.shape[1])
    dst = succ.reshape(-1)
    keep = src != dst
    src, dst = src[keep], dst[keep]
    order = np.argsort(dst, kind="stable")
    src, dst = src[order], dst[order]
    starts = np.searchsorted(dst, np.arange(S + 1))
    depth = np.full(S, -1, np.int64)
    mask = np.zeros(S, bool)
    mask[goal] = True
    frontier = np.flatnonzero(mask)
    depth[frontier] = 0
    level = 0
    while frontier.size:
        level += 1
        lo, hi = starts[frontier], starts[frontier + 1]
        counts = hi - lo
        total = int(counts.sum())
        if total == 0:
            break
        offsets = np.repeat(lo - np.cumsum(counts) + counts, counts)
        preds = np.unique(src[offsets + np.arange(total)])
        preds = preds[depth[preds] < 0]
        depth[preds] = level
        frontier = preds
    return depth


def check_mdp(mdp, target=None, *, slip=0.0, ndim=2, stacklevel=2):
    """Applies the rule to any `TabularMDP` (concrete arrays only).

    The depth is the shortest positive-probability path into `target` (default:
    the terminal states); R is the largest |reward| of a transition into the
    target, c the largest |reward| of any other transition (as a cost); gamma is
    the model's. Without `slip` the rule assumes deterministic levels, so it can
    miss the earlier limit of very noisy models.

    Returns:
      True if within reach (otherwise warns with `PrecisionWarning`).
    """
    ns = np.asarray(mdp.next_state)
    pr = np.asarray(mdp.prob)
    rw = np.asarray(mdp.reward)
    S = ns.shape[0]
    goal = np.asarray(mdp.terminal) if target is None else np.asarray(target)
    if goal.ndim == 0:
        goal = np.arange(S) == int(goal)
    if not goal.any():
        return True
    live = pr > 0
    into = goal[ns] & live
    R = float(np.abs(rw[into]).max()) if into.any() else 0.0
    other = ~goal[ns] & live
    c = -float(np.abs(rw[other]).max()) if other.any() else 0.0
    gamma = float(mdp.gamma)
    limit = max_reliable_depth(
        gamma, goal_reward=R, step_reward=c, dtype=mdp.dtype, slip=slip, ndim=ndim
    )
    if S - 1 <= limit:
        return True
    succ = np.where(live, ns, np.arange(S)[:, None, None]).reshape(S, -1)
    depth = goal_depths(succ, goal)
    return check_depth(
        int(depth.max()),
        mdp.dtype,
        "check_mdp: ",
        stacklevel=stacklevel + 1,
        gamma=gamma,
        goal_reward=R,
        step_reward=c,
        slip=slip,
        ndim=ndim,
    )


def grid_goal_depth(free, goal_cell, moves, stop_after=None) -> int:
    """Largest shortest-path distance (in moves) from a goal-reaching cell to the
    goal of a grid map: a breadth-first search backwards from the goal on the map
    itself (no edge lists), O(S A) time.

    Args:
      free: bool map, 2D or 3D.
      goal_cell: the goal's coordinates.
      moves: int [A, ndim] cell offsets of the actions (blocked moves stay put).
      stop_after: stop (returning stop_after + 1) once deeper cells exist.
    """
    free = np.asarray(free, bool)
    shape = np.array(free.shape)
    seen = np.zeros(free.shape, bool)
    frontier = np.array([goal_cell], np.int64)
    seen[tuple(frontier.T)] = True
    moves = np.asarray([m for m in np.asarray(moves) if np.any(m)], np.int64)
    level = 0
    while True:
        # predecessors t - m of the frontier cells t: free, inside, not yet seen
        cand = (frontier[:, None, :] - moves[None, :, :]).reshape(-1, free.ndim)
        inside = np.all((cand >= 0) & (cand < shape), 1)
        cand = cand[inside]
        ok = free[tuple(cand.T)] & ~seen[tuple(cand.T)]
        cand = cand[ok]
        if not cand.size:
            return level
        if stop_after is not None and level >= stop_after:
            return level + 1
        flat = np.unique(np.ravel_multi_index(tuple(cand.T), free.shape))
        cand = np.stack(np.unravel_index(flat, free.shape), 1)
        seen[tuple(cand.T)] = True
        frontier = cand
        level += 1
