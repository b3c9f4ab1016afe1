"""Dense models in and out of the successor-list form of `TabularMDP`.

`compress` turns `P [S, A, S]` (or pymdptoolbox's `[A, S, S]`) into successor lists,
`expand` does the reverse, `to_mdptoolbox` gives pymdptoolbox's float64 form. They
work on arrays (and on a model's fields), so `mdp.py` builds on them without this
module importing it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from mfpt_jax import _checks

if TYPE_CHECKING:
    from mfpt_jax.mdp import TabularMDP


def compress(P, R, layout: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A dense model as successor lists, validated: (next_state, prob, reward).

    Args:
      P: float [S, A, S] with layout "SAS", [A, S, S] with layout "ASS".
      R: float [S, A], or [S, A, S] / [A, S, S] as P.
      layout: "SAS" | "ASS".

    Returns:
      (next_state int [S, A, K], prob [S, A, K] of P's dtype, reward [S, A, K]),
      K the largest number of nonzeros in a row of P (at least 1), the nonzero
      successors first in increasing state order.
    """
    _checks.choice(layout, "layout", ("SAS", "ASS"))
    P = _checks.host_array(P, "P")
    want = "[S, A, S]" if layout == "SAS" else "[A, S, S]"
    square = (0, 2) if layout == "SAS" else (1, 2)
    if P.ndim != 3 or P.shape[square[0]] != P.shape[square[1]]:
        raise ValueError(
            f"P must have shape {want} (layout {layout!r}), got shape {P.shape}"
        )
    if min(P.shape) < 1:
        raise ValueError(
            f"P must have at least one state and action, got shape {P.shape}"
        )
    _checks.entries(P.shape, "P", _checks.MAX_DENSE_ENTRIES)
    if not np.issubdtype(P.dtype, np.number) or np.iscomplexobj(P):
        raise TypeError(f"P must hold real numbers, got dtype {P.dtype}")
    if layout == "ASS":
        P = np.swapaxes(P, 0, 1)
        R = _checks.host_array(R, "R")
        if R.ndim == 3:
            if R.shape != P.shape[1::-1] + P.shape[2:]:
                raise ValueError(
                    f"R must have shape [S, A] or [A, S, S] = "
                    f"{P.shape[1::-1] + P.shape[2:]} (layout 'ASS'), got "
                    f"{R.shape}"
                )
            R = np.swapaxes(R, 0, 1)
    S, A, _ = P.shape
    R = _checks.reward_array(R, (S, A, S), "R")
    _checks.probabilities(P, axis=-1, name="P")
    nonzero = P != 0
    K = max(int(nonzero.sum(-1).max()), 1) if P.size else 1
    # Stable sort puts nonzero successors first, in increasing state order.
    order = np.argsort(~nonzero, axis=-1, kind="stable")[..., :K]
    prob = np.take_along_axis(P, order, -1)
    reward = np.take_along_axis(R, order, -1)
    return order, prob, reward


def expand(next_state, prob, reward, dtype) -> tuple[jax.Array, jax.Array]:
    """Successor lists [S, A, K] as dense (P [S, A, S], R [S, A, S]) of `dtype`.

    Duplicate successors are summed into P; R is the probability-weighted mean
    reward of the slots that lead to s' (0 where P is 0).
    """
    S, A, _ = next_state.shape
    rows = jnp.arange(S)[:, None, None]
    cols = jnp.arange(A)[None, :, None]
    prob = prob.astype(dtype)
    P = jnp.zeros((S, A, S), dtype).at[rows, cols, next_state].add(prob)
    PR = (
        jnp.zeros((S, A, S), dtype)
        .at[rows, cols, next_state]
        .add(prob * reward.astype(dtype))
    )
    R = jnp.where(P > 0, PR / jnp.where(P > 0, P, 1), 0)
    return P, R


def dense_dtype(dtype) -> np.dtype:
    """A float dtype that JAX can hold as asked (no silent float64 -> float32)."""
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise TypeError(f"dtype must be a float dtype, got {dtype!r}") from None
    if not np.issubdtype(dt, np.floating):
        raise TypeError(f"dtype must be a float dtype, got {dt}")
    if dt.itemsize == 8 and not jax.config.read("jax_enable_x64"):
        raise ValueError(
            "dtype float64 needs 64-bit JAX: set JAX_ENABLE_X64=1 or "
            "jax.config.update('jax_enable_x64', True) first, or use "
            "to_mdptoolbox(mdp) for float64 NumPy arrays"
        )
    return dt


def to_mdptoolbox(mdp: TabularMDP) -> tuple[np.ndarray, np.ndarray]:
    """The model in pymdptoolbox's form: (P [A, S, S], R [S, A]), float64 NumPy.

    `R[s, a]` is the expected reward sum_k p_k r_k. Terminal states become
    absorbing rows (`P[a, s, s] = 1` for every a) with reward 0, so their value
    is 0 as in this library. Rows are renormalised in float64 (pymdptoolbox
    checks that they sum to 1 to ~1e-15, which float32 probabilities miss).
    Pass `float(mdp.gamma)` as the toolbox's discount:

        P, R = mj.to_mdptoolbox(mdp)
        vi = mdptoolbox.mdp.ValueIteration(P, R, float(mdp.gamma))

    Args:
      mdp: the model (S x S per action must fit in memory).

    Returns:
      (P [A, S, S], R [S, A]).
    """
    _checks.mdp(mdp)
    S, A, K = mdp.next_state.shape
    _checks.entries((A, S, S), "the dense model", _checks.MAX_DENSE_ENTRIES)
    nxt = np.asarray(mdp.next_state)
    prob = np.asarray(mdp.prob, np.float64)
    reward = np.asarray(mdp.reward, np.float64)
    term = np.asarray(mdp.terminal)
    P = np.zeros((A, S, S))
    s_idx = np.broadcast_to(np.arange(S)[:, None, None], nxt.shape)
    a_idx = np.broadcast_to(np.arange(A)[None, :, None], nxt.shape)
    np.add.at(P, (a_idx, s_idx, nxt), prob)
    R = (prob * reward).sum(-1)
    P[:, term, :] = 0.0
    P[:, term, np.flatnonzero(term)] = 1.0
    R[term] = 0.0
    P /= P.sum(-1, keepdims=True)
    return P, R
