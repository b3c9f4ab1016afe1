"""The toy-text transition table `P[s][a] = [(p, s', r, terminated), ...]` as arrays.

The reader behind `TabularMDP.from_gymnasium` and `mfpt_jax.envs.gymnasium`'s
`from_transition_table`: it validates the table and returns successor lists and the
terminal mask by the rule that `mfpt_jax.envs.gymnasium` documents (flagged entries
into a "mixed" state go to an extra absorbing state at index S). It imports neither
gymnasium (only to check an env's spaces, on use) nor the model class.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _rows(table, name, length=None):
    """A dict {0..n-1: x} or a sequence -> list of values, validated."""
    if isinstance(table, Mapping):
        keys = list(table.keys())
        n = len(keys)
        ok = all(
            isinstance(k, numbers.Integral) and not isinstance(k, bool) for k in keys
        ) and sorted(int(k) for k in keys) == list(range(n))
        if not ok:
            raise ValueError(f"{name} keys must be exactly 0..{n - 1}")
        values = [table[k] for k in range(n)]
    elif isinstance(table, Sequence) and not isinstance(table, str | bytes):
        values = list(table)
    else:
        raise TypeError(
            f"{name} must be a dict or list indexed by 0..n-1, got "
            f"{type(table).__name__}"
        )
    if length is not None and len(values) != length:
        raise ValueError(f"{name} must have {length} entries, got {len(values)}")
    return values


def _real(x, what):
    if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real):
        raise TypeError(f"{what} must be a real number, got {x!r}")
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"{what} must be finite, got {x}")
    return x


def successor_arrays(
    P, num_states: int | None = None, num_actions: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Successor lists and terminal mask of a toy-text table, validated.

    Args:
      P: dict (or list) over states 0..S-1 of dicts (or lists) over actions 0..A-1
        of lists of (probability, next_state, reward, terminated) tuples.
      num_states, num_actions: expected S and A (e.g. from the env's spaces).

    Returns:
      (next_state int [N, A, K], prob float64 [N, A, K], reward float64 [N, A, K],
      terminal bool [N]) with N = S, or S + 1 with the extra absorbing state.

    Raises:
      TypeError: P or an entry has the wrong type.
      ValueError: inconsistent sizes, out-of-range states, negative or
        non-normalised probabilities, NaN/inf rewards.
    """
    states = _rows(P, "P", num_states)
    S = len(states)
    if S == 0:
        raise ValueError("P must describe at least one state")
    entries = []  # (s, a, p, s', r, done)
    A = None
    for s, acts in enumerate(states):
        acts = _rows(acts, f"P[{s}]", A if A is not None else num_actions)
        if A is None:
            A = len(acts)
            if A == 0:
                raise ValueError(f"P[{s}] must list at least one action")
        for a, outcomes in enumerate(acts):
            where = f"P[{s}][{a}]"
            if isinstance(outcomes, str | bytes) or not isinstance(outcomes, Sequence):
                raise TypeError(
                    f"{where} must be a list of (prob, next_state, reward, "
                    f"terminated) tuples, got {type(outcomes).__name__}"
                )
            if len(outcomes) == 0:
                raise ValueError(f"{where} must list at least one outcome")
            for i, out in enumerate(outcomes):
                if isinstance(out, str | bytes) or not isinstance(out, Sequence):
                    raise TypeError(
                        f"{where}[{i}] must be a (prob, next_state, reward, "
                        f"terminated) tuple, got {type(out).__name__}"
                    )
                if len(out) != 4:
                    raise ValueError(
                        f"{where}[{i}] must have 4 fields (prob, next_state, "
                        f"reward, terminated), got {len(out)}"
                    )
                p, nxt, r, done = out
                p = _real(p, f"{where}[{i}] probability")
                if p < 0:
                    raise ValueError(f"{where}[{i}] probability must be >= 0, got {p}")
                if isinstance(nxt, bool | np.bool_) or not isinstance(
                    nxt, numbers.Integral
                ):
                    raise TypeError(
                        f"{where}[{i}] next_state must be an int, got {nxt!r}"
                    )
                if not 0 <= int(nxt) < S:
                    raise ValueError(
                        f"{where}[{i}] next_state must lie in [0, {S}), got {nxt}"
                    )
                r = _real(r, f"{where}[{i}] reward")
                if not isinstance(done, bool | np.bool_) and not (
                    isinstance(done, numbers.Integral) and int(done) in (0, 1)
                ):
                    raise TypeError(
                        f"{where}[{i}] terminated must be a bool, got {done!r}"
                    )
                entries.append((s, a, p, int(nxt), r, bool(done)))
            total = sum(e[2] for e in entries[-len(outcomes) :])
            if abs(total - 1.0) > 1e-8:
                raise ValueError(
                    f"{where} probabilities must sum to 1 (within 1e-8), got {total!r}"
                )
    e = np.array([x[:2] + (x[3],) for x in entries], np.int64)  # s, a, s'
    p = np.array([x[2] for x in entries], np.float64)
    r = np.array([x[4] for x in entries], np.float64)
    done = np.array([x[5] for x in entries], bool)
    live = p > 0
    e, p, r, done = e[live], p[live], r[live], done[live]
    into_done = np.zeros(S, bool)
    into_done[e[done, 2]] = True
    into_live = np.zeros(S, bool)
    into_live[e[~done, 2]] = True
    terminal = into_done & ~into_live
    mixed = into_done & into_live
    n_states = S
    if mixed.any():
        n_states = S + 1  # one absorbing sink for the flagged entries
        redirect = done & mixed[e[:, 2]]
        e[redirect, 2] = S
        terminal = np.append(terminal, True)
    assert A is not None  # set by the first state (S >= 1)
    # Merge duplicates (s, a, s'): probabilities add, rewards average by probability.
    key = (e[:, 0] * A + e[:, 1]) * n_states + e[:, 2]
    uniq, inv = np.unique(key, return_inverse=True)
    mp = np.bincount(inv, p, len(uniq))
    mr = np.bincount(inv, p * r, len(uniq)) / mp
    us, rest = np.divmod(uniq, A * n_states)
    ua, un = np.divmod(rest, n_states)
    pair = us * A + ua
    slot = np.arange(len(uniq)) - np.searchsorted(pair, pair)  # rank within the pair
    K = int(slot.max()) + 1
    next_state = np.repeat(np.arange(n_states), A * K).reshape(n_states, A, K)
    prob = np.zeros((n_states, A, K))
    reward = np.zeros((n_states, A, K))
    next_state[us, ua, slot] = un
    prob[us, ua, slot] = mp
    reward[us, ua, slot] = mr
    if n_states > S:
        prob[S, :, 0] = 1.0  # the sink: a self-loop
    # Renormalise the 1e-8 slack of float tables (FrozenLake's thirds).
    prob /= prob.sum(-1, keepdims=True)
    return next_state, prob, reward, terminal


def env_table(env) -> tuple[Any, dict[str, int]]:
    """The table `env.unwrapped.P` and the sizes its Discrete spaces give.

    Returns:
      (P, sizes): sizes maps "num_states" / "num_actions" to the spaces' n.

    Raises:
      TypeError: the env has no transition table `P`, or a space is not Discrete.
      ValueError: a Discrete space does not start at 0.
    """
    base = getattr(env, "unwrapped", env)
    P = getattr(base, "P", None)
    if P is None:
        raise TypeError(
            f"env ({type(base).__name__}) has no transition table: from_gymnasium "
            "needs env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated)]"
            ", as the toy-text envs (FrozenLake, CliffWalking, Taxi) expose"
        )
    sizes = {}
    for name, space in (
        ("num_states", getattr(base, "observation_space", None)),
        ("num_actions", getattr(base, "action_space", None)),
    ):
        if space is not None:
            if not isinstance(space, _discrete()):
                raise TypeError(
                    f"env spaces must be Discrete, got {type(space).__name__}"
                )
            if int(space.start) != 0:
                raise ValueError(f"env Discrete spaces must start at 0, got {space}")
            sizes[name] = int(space.n)
    return P, sizes


def _discrete():
    try:
        from gymnasium import spaces
    except ImportError as e:  # pragma: no cover - depends on the installed extras
        raise ImportError(
            "reading a Gymnasium env needs gymnasium: pip install 'mfpt-jax[gym]'"
        ) from e
    return spaces.Discrete
