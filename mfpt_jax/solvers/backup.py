"""Bellman backups of every state at once, in a layout that XLA CPU runs fast.

`mdp.q_values` gathers `V[next_state]` as one [S, A, K] block; XLA CPU does not
fuse that gather into the sum over K and materialises S*A*K values per sweep
(measured 47 ms for 9 * 10^6 gathers at 10^6 states, against 5.6 ms for the same
gathers taken one 1-D column at a time and fused into the sum). Jacobi value
iteration repeats the backup ~10^3 times, so it pays to transpose the model once
into [..., S] columns and to use the structure a model has:

  * shared successors: next_state[s, a, :] is the same for every action (grid
    worlds list the outcome of every action): K gathers per state, not A * K;
  * shared probabilities: prob[s] is the same for every state: an [A, K]
    constant instead of an [S, A, K] array read on every sweep; with the slip
    form prob[a, k] = beta + alpha [a == k] the sum over k costs 2 operations;
  * state rewards: reward[s, a, k] depends only on the successor state
    (r = rho[s']), so Q = sum_k p (rho + gamma V)[s'_k] and no [S, A] reward
    array is read either.

`layout_of` finds the structure of a concrete model in plain Python (on the
device, once per solve); a traced model gets the general layout. Results equal
`mdp.q_values` up to the order of floating-point additions (|diff| ~ eps |Q|).
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax import _checks
from mfpt_jax.mdp import TabularMDP

_MAX_UNROLL = 256  # gathers written out one by one up to A * K of this size
_UNROLL = 2  # scan steps per loop iteration of `gs_sweep` (measured best on CPU)


class Layout(NamedTuple):
    """Static structure flags of a model (hashable: a jit static argument)."""

    shared_succ: bool = False  # next_state[s, a, :] equal for all a
    shared_prob: bool = False  # prob[s] equal for all s
    slip: bool = False  # prob[a, k] = beta + alpha [a == k] with alpha >= 0
    state_reward: bool = False  # reward[s, a, k] = rho[next_state[s, a, k]]


GENERAL = Layout()


class Backup(NamedTuple):
    """A model laid out for whole-state backups (S last, contiguous)."""

    succ: jax.Array  # int32 [K, S] (shared successors) or [A, K, S]
    prob: jax.Array  # float [A, K] (shared probabilities) or [A, K, S]
    rew: jax.Array  # float [S] rho (state rewards) or [A, S] sum_k p r
    live: jax.Array  # bool [S] non-terminal states
    gamma: jax.Array  # float []
    coef: jax.Array  # float [2] (alpha, beta) of the slip form, else [0]


def _state_reward(succ, p0, r0):
    """rho [S] with rho[s'] = the reward of some positive-probability slot into
    s', from the slots of one action (succ, p0, r0 [S, K])."""
    S = succ.shape[0]
    return jnp.zeros(S, r0.dtype).at[jnp.where(p0 > 0, succ, S)].set(r0, mode="drop")


@jax.jit
def _structure(mdp):
    ns, p, r = mdp.next_state, mdp.prob, mdp.reward
    succ = ns[:, 0, :]
    shared_succ = jnp.all(ns == succ[:, None, :])
    shared_prob = jnp.all(p == p[:1])
    # State rewards are only looked for with shared successors (one scatter of
    # S * K slots); every positive-probability slot must then pay rho[s'].
    rho = _state_reward(succ, jnp.max(p, 1), jnp.max(jnp.where(p > 0, r, -jnp.inf), 1))
    state_reward = shared_succ & jnp.all((p == 0) | (r == rho[succ][:, None, :]))
    return shared_succ, shared_prob, state_reward, rho


_CACHE: dict = {}  # (tag, ids of the arrays) -> (weak references to them, value)


def memo(mdp: TabularMDP, tag: str, fn):
    """fn(mdp), remembered per model arrays and `tag` while the arrays live.

    jax arrays are immutable, so repeated solves of one model pay `fn` (a check
    on the device and a transfer of its result) once.
    """
    arrays = (mdp.next_state, mdp.prob, mdp.reward, mdp.terminal)
    if not all(isinstance(a, jax.Array) for a in arrays):  # mutable: no cache
        return fn(mdp)
    key = (tag,) + tuple(id(a) for a in arrays)
    hit = _CACHE.get(key)
    if hit is not None and all(r() is a for r, a in zip(hit[0], arrays, strict=True)):
        return hit[1]
    value = fn(mdp)
    try:
        _CACHE[key] = (tuple(weakref.ref(a) for a in arrays), value)
    except TypeError:  # not weak-referenceable: no cache
        pass
    if len(_CACHE) > 32:
        _CACHE.pop(next(iter(_CACHE)))
    return value


def layout_of(mdp: TabularMDP) -> Layout:
    """The structure of a concrete model (`GENERAL` if it is traced)."""
    return model_info(mdp)[0]


def model_info(mdp: TabularMDP):
    """(Layout, rho [S] or None): the structure of a concrete model and, with
    state rewards, the reward rho[s'] of entering each state.

    Remembered per model arrays (`memo`). A traced model gets (`GENERAL`, None).
    """
    if not _checks.is_concrete(*mdp):
        return GENERAL, None
    with jax.ensure_compile_time_eval():  # also for a model captured inside jit
        return memo(mdp, "layout", _model_info)


def _model_info(mdp: TabularMDP):
    shared_succ, shared_prob, state_reward, rho = _structure(mdp)
    shared_succ, shared_prob, state_reward = (
        bool(x) for x in (shared_succ, shared_prob, state_reward)
    )
    slip = False
    S, A, K = mdp.next_state.shape
    if shared_prob and A == K:
        p0 = jax.device_get(mdp.prob[0])
        eye = np.eye(A, dtype=bool)
        off, diag = p0[~eye], p0[eye]
        beta = off[0] if off.size else 0.0
        same = (off == beta).all() and (diag == diag[0]).all()
        slip = bool(same and diag[0] >= beta)  # alpha >= 0
    layout = Layout(shared_succ, shared_prob, slip and shared_succ, state_reward)
    return layout, (rho if state_reward else None)


def prepare(mdp: TabularMDP, layout: Layout, rho=None) -> Backup:
    """Transposes the model into `layout` (inside jit: done once per solve).

    `rho` is the state reward of `model_info` (found here when not given)."""
    S, A, K = mdp.next_state.shape
    ns, p = mdp.next_state, mdp.prob
    succ = ns[:, 0, :].T if layout.shared_succ else jnp.transpose(ns, (1, 2, 0))
    prob = p[0] if layout.shared_prob else jnp.transpose(p, (1, 2, 0))
    if layout.state_reward and rho is not None:
        rew = rho
    elif layout.state_reward:  # implies shared successors
        pm = jnp.max(p, 1)
        rm = jnp.max(jnp.where(p > 0, mdp.reward, -jnp.inf), 1)
        rew = _state_reward(ns[:, 0, :], pm, rm)
    else:
        rew = jnp.sum(p * mdp.reward, -1).T
    if layout.slip and layout.shared_prob and layout.shared_succ:
        beta = p[0, 0, 1] if A > 1 else jnp.zeros((), p.dtype)
        coef = jnp.stack([p[0, 0, 0] - beta, beta])  # (alpha, beta)
    else:
        coef = jnp.zeros(0, p.dtype)  # shape (0,): not the slip form
    return Backup(succ, prob, rew, ~mdp.terminal, mdp.gamma, coef)


def _rows(bk: Backup, v: jax.Array):
    """Q[:, a] for a = 0..A-1, as a list (terminal states not yet zeroed)."""
    A, K = bk.prob.shape[:2]
    state_reward = bk.rew.ndim == 1
    shared = bk.succ.ndim == 2
    u = bk.rew + bk.gamma * v if state_reward else v  # the value read at s'

    def finish(acc, a):
        return acc if state_reward else bk.rew[a] + bk.gamma * acc

    if A * K > _MAX_UNROLL:  # wide models: gather whole blocks
        un = u[bk.succ][None] if shared else u[bk.succ]  # [1 or A, K, S]
        p = bk.prob[..., None] if bk.prob.ndim == 2 else bk.prob
        acc = jnp.sum(p * un, 1)
        return [finish(acc[a], a) for a in range(A)]
    if shared:
        cols = [u[bk.succ[k]] for k in range(K)]
    if bk.coef.shape == (2,):  # slip form: sum_k p[a, k] u_k = beta sum u + alpha u_a
        alpha, beta = bk.coef[0], bk.coef[1]
        total = cols[0]
        for k in range(1, K):
            total = total + cols[k]
        return [finish(beta * total + alpha * cols[a], a) for a in range(A)]
    rows = []
    for a in range(A):
        acc = None
        for k in range(K):
            uk = cols[k] if shared else u[bk.succ[a, k]]
            term = bk.prob[a, k] * uk
            acc = term if acc is None else acc + term
        rows.append(finish(acc, a))
    return rows


def q_columns(bk: Backup, v: jax.Array) -> jax.Array:
    """Q^T [A, S]: Q[s, a] = sum_k p (r + gamma V[s'_k]); 0 on terminal states."""
    return jnp.stack([jnp.where(bk.live, q, 0.0) for q in _rows(bk, v)])


def backup(bk: Backup, v: jax.Array) -> jax.Array:
    """max_a Q[s, a] for every state: [S] (0 on terminal states)."""
    A, K = bk.prob.shape[:2]
    if bk.coef.shape == (2,) and bk.rew.ndim == 1 and A * K <= _MAX_UNROLL:
        # slip form with state rewards: Q[s, a] = beta sum_k u_k + alpha u_a, so
        # max_a Q = beta sum_k u_k + alpha max_k u_k (alpha >= 0; rounding is
        # monotone in u_a, so this is the same number as the max of the rows).
        # Two fused reductions, no per-action rows.
        u = bk.rew + bk.gamma * v
        total = u[bk.succ[0]]
        top = total
        for k in range(1, K):
            total = total + u[bk.succ[k]]
        for k in range(1, K):
            top = jnp.maximum(top, u[bk.succ[k]])
        alpha, beta = bk.coef[0], bk.coef[1]
        return jnp.where(bk.live, beta * total + alpha * top, 0.0)
    rows = _rows(bk, v)
    out = rows[0]
    for q in rows[1:]:
        out = jnp.maximum(out, q)
    return jnp.where(bk.live, out, 0.0)


# ----------------------------------------------------------------------------------
# Gauss-Seidel sweeps in windows


class Rows(NamedTuple):
    """A model laid out per state for Gauss-Seidel sweeps, with one extra dummy
    state S (terminal, its own successor) that pads the last window."""

    slots: jax.Array  # int32 [S + 1, M] successors (M = K shared, else A * K)
    prob: jax.Array  # float [A, K] shared, or [S + 1, A, K]
    rew: jax.Array  # float [S + 1] rho (state rewards) or [S + 1, A] sum_k p r
    live: jax.Array  # bool [S + 1] non-terminal (False on the dummy)
    gamma: jax.Array  # float []
    coef: jax.Array  # float [2] slip (alpha, beta), or [0]


def rows_of(bk: Backup) -> Rows:
    """Per-state rows of a `Backup` (done once per solve, outside the loop)."""
    S = bk.live.shape[0]
    if bk.succ.ndim == 2:
        slots = bk.succ.T
    else:
        a, k, _ = bk.succ.shape
        slots = jnp.transpose(bk.succ, (2, 0, 1)).reshape(S, a * k)
    slots = jnp.concatenate([slots, jnp.full((1, slots.shape[1]), S, slots.dtype)])
    prob = bk.prob
    if prob.ndim == 3:
        prob = jnp.concatenate([jnp.transpose(prob, (2, 0, 1)), prob[None, :, :, 0]])
    rew = bk.rew if bk.rew.ndim == 1 else bk.rew.T
    rew = jnp.concatenate([rew, jnp.zeros((1,) + rew.shape[1:], rew.dtype)])
    live = jnp.concatenate([bk.live, jnp.zeros(1, bool)])
    return Rows(slots, prob, rew, live, bk.gamma, bk.coef)


def _state_backup(rw: Rows, u, p, r):
    """max_a Q of one state from its slot values u [M] (rho + gamma V at s' with
    state rewards, else V at s'), its probabilities p [A, K] (or the shared
    ones) and expected rewards r [A] (unused with state rewards)."""
    state_reward = rw.rew.ndim == 1
    A, K = rw.prob.shape[-2:]
    if rw.coef.shape == (2,) and state_reward:
        return rw.coef[1] * jnp.sum(u) + rw.coef[0] * jnp.max(u)
    if rw.coef.shape == (2,):
        q = rw.coef[1] * jnp.sum(u) + rw.coef[0] * u
    elif rw.slots.shape[1] == K:  # shared successors
        q = jnp.sum(p * u[None, :], -1)
    else:
        q = jnp.sum(p * u.reshape(A, K), -1)
    return jnp.max(q if state_reward else r + rw.gamma * q)


def window_of(S: int) -> int:
    """Window length of `gs_sweep` for S states (static)."""
    return int(max(1, min(S, 8192)))


def gs_sweep(rw: Rows, v: jax.Array, order: jax.Array, pos: jax.Array, *, window):
    """One in-place Gauss-Seidel sweep over `order`, a permutation of [0, S).

    The same sweep as `solvers.vi.gs_sweep` (every state sees the latest values
    of all states before it in `order`), computed in windows of `window`
    consecutive states: a window's successor positions and the values of
    successors outside it are gathered at once, then a scan updates the states
    one by one carrying only the window's values. XLA CPU runs a scan step ~10x
    slower once its loop-carried arrays pass ~0.5 MB (docs/design.md, "Facts
    measured on this machine"); here they are `window` floats, and all of V is
    written back once per window.

    Args:
      rw: `rows_of(prepare(mdp, layout))`.
      v: [S] values.
      order: int32 [S] a permutation of the states.
      pos: int32 [S] its inverse (pos[order[i]] = i).
      window: static window length W.

    Returns:
      (V [S], change [S]: |dV| of each state in this sweep).
    """
    S = v.shape[0]
    W = int(window)
    nw = -(-S // W)
    order_p = jnp.concatenate([order, jnp.full(nw * W - S, S, order.dtype)])
    v = jnp.concatenate([v, jnp.zeros(1, v.dtype)])
    pos = jnp.concatenate([pos, jnp.array([nw * W], pos.dtype)])  # dummy: outside
    state_reward = rw.rew.ndim == 1
    shared_p = rw.prob.ndim == 2

    def one_window(w, v):
        lo = w * W
        idx = lax.dynamic_slice(order_p, (lo,), (W,))
        sn = rw.slots[idx]  # [W, M]
        at = pos[sn] - lo
        inside = (at >= 0) & (at < W)
        local = jnp.clip(at, 0, W - 1)
        rho = rw.rew[sn] if state_reward else None
        outu = v[sn] if rho is None else rho + rw.gamma * v[sn]
        p_w = rw.prob if shared_p else rw.prob[idx]
        r_w = None if state_reward else rw.rew[idx]
        live_w = rw.live[idx]
        win0 = v[idx]

        def step(win, x):
            j, local_j, inside_j, outu_j, rho_j, p_j, r_j, live_j = x
            u_in = win[local_j]
            if state_reward:
                u_in = rho_j + rw.gamma * u_in
            u = jnp.where(inside_j, u_in, outu_j)
            new = _state_backup(rw, u, p_w if shared_p else p_j, r_j)
            new = jnp.where(live_j, new, 0.0)
            return lax.dynamic_update_index_in_dim(win, new, j, 0), None

        xs = (
            jnp.arange(W),
            local,
            inside,
            outu,
            rho,
            None if shared_p else p_w,
            r_w,
            live_w,
        )
        win, _ = lax.scan(step, win0, xs, unroll=_UNROLL)
        return v.at[idx].set(win), None

    v0 = v
    v, _ = lax.scan(lambda v, w: one_window(w, v), v, jnp.arange(nw))
    return v[:S], jnp.abs(v[:S] - v0[:S])
