"""Test configuration and independent NumPy/SciPy oracles.

Everything below is written from the definitions in docs/design.md ("Semantics"),
in plain NumPy/SciPy and Python loops, without importing the library's solvers, so
the tests compare the library against something it cannot share a bug with. Test
modules import the helpers with `from conftest import ...`.
"""

from __future__ import annotations

import gc
import os
from pathlib import Path

# JAX's persistent compilation cache, for this process and the ones the tests
# start (CLI runs, notebooks): a program compiled once in the run is loaded from
# disk by the other pytest-xdist worker and by later test modules (each module
# drops its in-memory cache, below), instead of compiled again (in a cold run it
# saved ~5 % of test time; see docs/design.md, measured facts). Set
# JAX_COMPILATION_CACHE_DIR to use another directory.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache/jax")
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Frees the programs a test module compiled, once it is done.

    Every XLA:CPU executable holds memory mappings of its own, and a Linux process
    may hold at most vm.max_map_count of them (65,530 by default): the whole suite
    in one process compiles enough programs to pass that (seen: 38k mappings after
    two test modules) and then crashes inside the compiler. Dropping JAX's caches
    after each module releases them.
    """
    yield
    jax.clear_caches()
    gc.collect()


# 2D: N, NE, E, SE, S, SW, W, NW, stay as (drow, dcol); 3D: N, E, S, W, up, down,
# stay as (dlayer, drow, dcol). Written out again here on purpose.
MOVES_2D = [
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (0, 0),
]
MOVES_3D = [
    (0, -1, 0),
    (0, 0, 1),
    (0, 1, 0),
    (0, 0, -1),
    (1, 0, 0),
    (-1, 0, 0),
    (0, 0, 0),
]


# ----------------------------------------------------------------------------------
# random models


def random_dense_mdp(rng, S, A, max_succ, n_terminal=1):
    """Dense P [S, A, S] with 1..max_succ successors per pair, R [S, A, S], terminal."""
    P = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            k = rng.integers(1, max_succ + 1)
            succ = rng.choice(S, size=k, replace=False)
            w = rng.uniform(1.0, 2.0, size=k)
            P[s, a, succ] = w / w.sum()
    R = rng.normal(size=(S, A, S)) * (P > 0)
    terminal = np.zeros(S, bool)
    terminal[rng.choice(S, size=n_terminal, replace=False)] = True
    return P, R, terminal


def successor_lists(P, K):
    """Successor-list arrays (int32 [n, K], float [n, K]) of a dense chain P."""
    n = P.shape[0]
    nxt = np.zeros((n, K), np.int32)
    prob = np.zeros((n, K))
    for s in range(n):
        succ = np.flatnonzero(P[s])
        nxt[s, : len(succ)] = succ
        prob[s, : len(succ)] = P[s, succ]
    return jnp.asarray(nxt), jnp.asarray(prob)


def random_chain(rng, S, max_succ):
    """Row-stochastic P [S, S] with 1..max_succ successors per row, every nonzero
    probability >= 1/(2 max_succ - 1), so hitting probabilities below 1 are far
    from 1 in floating point."""
    P = np.zeros((S, S))
    for s in range(S):
        k = rng.integers(1, max_succ + 1)
        succ = rng.choice(S, size=k, replace=False)
        w = rng.uniform(1.0, 2.0, size=k)
        P[s, succ] = w / w.sum()
    return P


# ----------------------------------------------------------------------------------
# value iteration


def oracle_q(P, R, terminal, gamma, V):
    Q = np.einsum("sat,sat->sa", P, R) + gamma * np.einsum("sat,t->sa", P, V)
    Q[terminal] = 0.0
    return Q


def oracle_vi(P, R, terminal, gamma, tol=1e-13, max_sweeps=1_000_000):
    """Jacobi value iteration in NumPy until the sup-norm change is <= tol."""
    V = np.zeros(P.shape[0])
    for _ in range(max_sweeps):
        new = oracle_q(P, R, terminal, gamma, V).max(1)
        if np.max(np.abs(new - V)) <= tol:
            return new
        V = new
    raise RuntimeError("oracle VI did not converge")


def oracle_policy_value(P, R, terminal, gamma, policy):
    """Exact V^pi by numpy.linalg.solve on the non-terminal states (gamma < 1)."""
    S = P.shape[0]
    Pp = P[np.arange(S), policy]  # [S, S]
    r = np.einsum("st,st->s", Pp, R[np.arange(S), policy])
    live = ~terminal
    Pl = Pp[np.ix_(live, live)]
    V = np.zeros(S)
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * Pl, r[live])
    return V


# ----------------------------------------------------------------------------------
# chains: hitting probabilities and mean first passage times


def can_reach(P, target):
    """Bool [S]: states with a positive-probability path into target (Python BFS
    over predecessor sets)."""
    S = P.shape[0]
    preds = [set() for _ in range(S)]
    for s, t in zip(*np.nonzero(P), strict=True):
        preds[t].add(s)
    seen = set(np.flatnonzero(target).tolist())
    todo = list(seen)
    while todo:
        t = todo.pop()
        for s in preds[t]:
            if s not in seen:
                seen.add(s)
                todo.append(s)
    out = np.zeros(S, bool)
    out[list(seen)] = True
    return out


def hit_probability(P, target):
    """Probability h[s] of ever entering target from s, by a linear solve.

    h = 1 on target, 0 where target cannot be reached, and on the remaining set C
    (every state of C has a path out of C) h solves (I - P_CC) h_C = P_CT 1.
    """
    S = P.shape[0]
    target = np.asarray(target, bool)
    C = can_reach(P, target) & ~target
    h = np.zeros(S)
    h[target] = 1.0
    if C.any():
        A = np.eye(C.sum()) - P[np.ix_(C, C)]
        b = P[np.ix_(C, target)].sum(1)
        h[C] = np.linalg.solve(A, b)
    return h


def oracle_mfpt(P, target):
    """MFPT into target with scipy.sparse.linalg.spsolve on the states that hit the
    target with probability 1 (within 1e-12); inf elsewhere; 0 on the target."""
    S = P.shape[0]
    target = np.asarray(target, bool)
    h = hit_probability(P, target)
    sure = (h > 1 - 1e-12) & ~target
    mu = np.full(S, np.inf)
    mu[target] = 0.0
    if sure.any():
        A = sp.identity(int(sure.sum()), format="csc") - sp.csc_matrix(
            P[np.ix_(sure, sure)]
        )
        mu[sure] = spla.spsolve(A, np.ones(int(sure.sum())))
    return mu


def chain_of(P, policy):
    """Dense policy chain P[s, policy[s], :] as [S, S]."""
    return P[np.arange(P.shape[0]), np.asarray(policy)]


def absorbing(Pc, stop):
    """The chain with `stop` states made absorbing."""
    Pc = Pc.copy()
    Pc[stop] = 0.0
    Pc[stop, np.flatnonzero(stop)] = 1.0
    return Pc


# ----------------------------------------------------------------------------------
# grid worlds from their definition


def grid_states(free):
    """Row-major (layer-major) list of free cells and a dict cell -> state."""
    cells = [c for c in np.ndindex(free.shape) if free[c]]
    return cells, {c: i for i, c in enumerate(cells)}


def grid_move(free, cell, move):
    nxt = tuple(c + d for c, d in zip(cell, move, strict=True))
    inside = all(0 <= c < n for c, n in zip(nxt, free.shape, strict=True))
    return nxt if inside and free[nxt] else cell


def grid_dense(free, goal_cell, slip, goal_reward, step_reward):
    """Dense P [S, A, S], R [S, A, S], terminal [S] built cell by cell."""
    moves = MOVES_2D if free.ndim == 2 else MOVES_3D
    cells, index = grid_states(free)
    S, A = len(cells), len(moves)
    goal = index[tuple(goal_cell)]
    P = np.zeros((S, A, S))
    for s, cell in enumerate(cells):
        for a in range(A):
            for b in range(A):
                p = (1 - slip) * (a == b) + slip / A
                P[s, a, index[grid_move(free, cell, moves[b])]] += p
    R = np.full((S, A, S), float(step_reward))
    R[:, :, goal] = goal_reward
    terminal = np.zeros(S, bool)
    terminal[goal] = True
    return P, R * (P > 0), terminal
