"""Prioritized sweeping's planning loop (agents.sweeping.ps_sweep) against a plain
Python reference of Sutton & Barto's box "Prioritized sweeping for a deterministic
environment" (Section 8.4; Moore & Atkeson 1993): a heapq priority queue of
pairs that keeps the higher priority of a pair already queued, threshold theta,
predecessors from the learned model, and the model's expected update for
stochastic worlds.

Both sides see the same experience and queue the real pair as the book does
(step (e): its |TD error| through the model, no direct update), so the Q tables
and the number of backups must agree after every real step.
"""

import heapq
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax.agents import sweeping as pl
from mfpt_jax.agents.model import canonical_slots

# Example 8.1: S start, G goal, # wall
MAZE = ["..#....#G", "..#....#.", "S.#....#.", ".....#...", ".........", "........."]
MOVES = [(-1, 0), (0, 1), (1, 0), (0, -1)]  # N, E, S, W


def dyna_maze():
    """(next_state int [S, 4], reward [S, 4], terminal [S], start)."""
    grid = np.array([list(r) for r in MAZE])
    cells = [c for c in np.ndindex(grid.shape) if grid[c] != "#"]
    index = {c: i for i, c in enumerate(cells)}
    succ = np.array(
        [
            [index.get((r + dr, c + dc), i) for dr, dc in MOVES]
            for i, (r, c) in enumerate(cells)
        ]
    )
    goal = index[(0, 8)]
    return (
        succ,
        (succ == goal).astype(float),
        np.arange(len(cells)) == goal,
        index[(2, 0)],
    )


class BookPS:
    """The book's planning loop, in plain Python, on a count model."""

    def __init__(self, next_state, terminal, gamma, theta):
        self.ns, self.term, self.gamma, self.theta = next_state, terminal, gamma, theta
        S, A, K = next_state.shape
        self.Q = np.zeros((S, A))
        self.cnt = np.zeros((S, A, K))
        self.rsum = np.zeros((S, A, K))
        self.preds = {}  # s' -> {(s, a) observed to lead to s'}
        self.heap, self.queued, self.backups = [], {}, 0

    def v(self, s):
        return 0.0 if self.term[s] else self.Q[s].max()

    def backup(self, s, a):
        n = self.cnt[s, a]
        out = 0.0
        for k in np.flatnonzero(n):
            r = self.rsum[s, a, k] / n[k]
            out += n[k] / n.sum() * (r + self.gamma * self.v(self.ns[s, a, k]))
        return out

    def push(self, pair, p):
        if p > self.theta and p > self.queued.get(pair, 0.0):
            self.queued[pair] = p
            heapq.heappush(self.heap, (-p, pair))  # ties: lowest (s, a) first

    def pop(self):
        while self.heap:
            negp, pair = heapq.heappop(self.heap)
            if self.queued.get(pair) == -negp:
                del self.queued[pair]
                return pair
        return None

    def real_step(self, s, a, k, r, s2, n):
        self.cnt[s, a, k] += 1
        self.rsum[s, a, k] += r
        self.preds.setdefault(s2, set()).add((s, a))
        self.push((s, a), abs(self.backup(s, a) - self.Q[s, a]))
        for _ in range(n):
            pair = self.pop()
            if pair is None:
                break
            self.Q[pair] = self.backup(*pair)
            self.backups += 1
            for pb in self.preds.get(pair[0], ()):
                self.push(pb, abs(self.backup(*pb) - self.Q[pb]))


def library_driver(next_state, terminal, gamma, theta, n):
    """(init, step): the library's queue and planner, the real pair queued as in
    the book (no direct update)."""
    ns = jnp.asarray(next_state, jnp.int32)
    term = jnp.asarray(terminal)
    S, A, K = ns.shape
    lay = pl.Layout(K=K, model=True, prio=True)
    pred = pl.predecessors(ns, term)

    def init():
        tab = jnp.zeros((S, A, lay.C))
        return tab, pl.init_sv(tab[..., 0], term), jnp.zeros((), jnp.int32)

    @jax.jit
    def step(state, s, a, k, r):
        tab, sv, backups = state
        row = tab[s, a].at[lay.n0 + k].add(1).at[lay.r0 + k].add(r)
        row, (_, p) = pl.priority(tab[s], row, a, s, ns[s, a], sv, lay, gamma, theta)
        tab = tab.at[s, a].set(row)
        sv = sv.at[s, 0].max(p)
        tab, sv, m = pl.ps_sweep(tab, sv, lay, pred, ns, gamma, theta, n)
        return tab, sv, backups + m

    return init, step


def run_both(
    next_state, prob, reward, terminal, start, steps, seed, n=5, gamma=0.95, theta=1e-4
):
    """Random-action experience fed to both; yields (library Q, book, library
    backups) after every real step."""
    book = BookPS(next_state, terminal, gamma, theta)
    init, step = library_driver(next_state, terminal, gamma, theta, n)
    state = init()
    canon = np.asarray(canonical_slots(jnp.asarray(next_state, jnp.int32)))
    rng = np.random.default_rng(seed)
    S, A, K = next_state.shape
    s = start
    for _ in range(steps):
        a = int(rng.integers(A))
        j = int(rng.choice(K, p=prob[s, a]))
        s2, r, k = int(next_state[s, a, j]), float(reward[s, a, j]), int(canon[s, a, j])
        book.real_step(s, a, k, r, s2, n)
        state = step(state, s, a, k, r)
        yield np.asarray(state[0][..., 0]), book, int(state[2])
        s = start if terminal[s2] else s2


def test_ps_sweep_is_the_books_planning_loop_on_the_dyna_maze():
    succ, reward, terminal, start = dyna_maze()
    S, A = succ.shape
    ns, prob, rew = succ[..., None], np.ones((S, A, 1)), reward[..., None]
    for q, book, nb in run_both(ns, prob, rew, terminal, start, 1500, 0):
        np.testing.assert_array_equal(q, book.Q)  # same arithmetic, same pops
        assert nb == book.backups
    assert nb > 100  # the goal was found and its value swept back to the start
    assert book.Q.max() == 1.0 and book.Q[start].max() > 0


def model_q(book):
    """Q* of the learned count model by value iteration in NumPy (untried pairs
    are never backed up: they keep Q = 0)."""
    tried = book.cnt.sum(-1) > 0
    p = book.cnt / np.maximum(book.cnt.sum(-1, keepdims=True), 1)
    r = book.rsum / np.maximum(book.cnt, 1)
    Q = np.zeros(tried.shape)
    for _ in range(10_000):
        v = np.where(book.term, 0.0, Q.max(-1))
        new = np.where(tried, np.sum(p * (r + book.gamma * v[book.ns]), -1), 0.0)
        if np.max(np.abs(new - Q)) < 1e-14:
            return new
        Q = new
    raise RuntimeError("value iteration did not converge")


@pytest.mark.parametrize("seed", [1, 2])
def test_ps_sweep_solves_a_stochastic_learned_model_like_the_expected_update_loop(
    seed,
):
    # Several pops per step empty the queue (theta tiny), so both sides reach the
    # learned model's own Q* whatever the order of near-tied pops (predecessors
    # of one state often have equal priorities up to rounding).
    rng = np.random.default_rng(seed)
    S, A, K = 12, 3, 3
    ns = rng.integers(0, S, size=(S, A, K))
    ns[:, :, 2] = ns[:, :, 0]  # duplicate successors share one count slot
    prob = rng.uniform(0.2, 1.0, size=(S, A, K))
    prob /= prob.sum(-1, keepdims=True)
    rew = np.repeat(rng.normal(size=(S, A, 1)), K, -1)
    rew += rng.normal(size=(S, A, K)) * (ns != ns[:, :, :1])
    terminal = np.arange(S) == S - 1
    kw = dict(n=400, gamma=0.5, theta=1e-12)
    for t, (q, book, nb) in enumerate(
        run_both(ns, prob, rew, terminal, 0, 300, seed, **kw)
    ):
        np.testing.assert_allclose(q, book.Q, rtol=1e-9, atol=1e-9)
        if t % 50 == 49:
            np.testing.assert_allclose(q, model_q(book), rtol=1e-9, atol=1e-9)
        backups = nb
    assert backups > 1000 and np.count_nonzero(book.cnt.sum(-1)) > 20


def test_ps_sweep_takes_the_lowest_index_pair_among_equal_priorities():
    # 5 states, 2 actions, all pairs queued with priority 1 except (3, 1) with 2:
    # the pops come out as (3, 1), then by state, then by action
    S, A = 5, 2
    ns = jnp.zeros((S, A, 1), jnp.int32) + (S - 1)
    term = jnp.arange(S) == S - 1
    lay = pl.Layout(K=1, model=True, prio=True)
    pred = pl.predecessors(ns, term)
    tab = jnp.zeros((S, A, lay.C)).at[:-1, :, lay.n0].set(1.0)
    tab = tab.at[:-1, :, lay.r0].set(jnp.arange(8.0).reshape(4, 2) + 1)
    tab = tab.at[:-1, :, lay.p].set(1.0).at[3, 1, lay.p].set(2.0)
    sv = pl.init_sv(tab[..., 0], term).at[:-1, 0].set(1.0).at[3, 0].set(2.0)
    sweep = jax.jit(pl.ps_sweep, static_argnames=("lay", "steps"))
    order = []
    for _ in range(S * A):
        q0 = np.asarray(tab[..., 0])
        tab, sv, n = sweep(tab, sv, lay, pred, ns, 0.9, 1e-6, 1)
        changed = np.argwhere(np.asarray(tab[..., 0]) != q0)
        order += [tuple(int(x) for x in c) for c in changed]
        if int(n) == 0:
            break
    want = [(3, 1)] + [p for p in itertools.product(range(4), range(2)) if p != (3, 1)]
    assert order == want


def test_with_alpha_one_the_real_pair_still_starts_the_queue_and_planning_pays():
    """With alpha = 1 on a deterministic world the direct update already equals the
    model backup, so a priority measured after it would be 0 and the queue would
    never start (prioritized sweeping would be Q-learning). Measured against the
    value before the update, as in the book, the planner backs up pairs, and it
    reaches the shortest path in fewer real steps than Q-learning."""
    env = mj.GridWorld.dyna_maze()
    mdp = env.to_mdp(gamma=0.95)
    keys = jax.random.split(jax.random.key(3), 8)

    def run(algorithm, **kw):
        cfg = mj.AgentConfig(
            algorithm=algorithm,
            alpha=1.0,
            epsilon=0.1,
            start_mode="start",
            max_trial_steps=20_000,  # episodes end at the goal, as in the book
            **kw,
        )
        return mj.train_batch(
            keys,
            mdp,
            cfg,
            start=env.start,
            target=env.goal,
            max_iterations=20_000,
            eval_every=10,
        )

    ps = run("prioritized_sweeping", planning_steps=5, q_init=0.0)  # the book's Q
    ql = run("q_learning")
    assert np.all(np.asarray(ps.backups) > 0)  # before the fix: 0, Q-learning's run
    assert np.median(ps.iterations_to_optimal) < np.median(ql.iterations_to_optimal)


def test_by_default_prioritized_sweeping_starts_optimistic_and_beats_dyna_q():
    """On the paper's protocol (random grid, 50 % random actions, trials from
    random cells, goal reward 100) exact model backups from Q = 0 make every
    tried pair near the goal worth more than an untried one (0), so the greedy
    half of the behaviour stops exploring and prioritized sweeping needed more
    samples than Dyna-Q. Its default initial Q is the largest reward (an untried
    action is assumed to enter the goal): then it needs several times fewer."""
    env = mj.GridWorld.random((10, 10), obstacle_density=0.2, seed=0)
    mdp = env.to_mdp(gamma=0.99)
    keys = jax.random.split(jax.random.key(0), 6)

    def run(algorithm, **kw):
        cfg = mj.AgentConfig(algorithm=algorithm, **kw)
        r = mj.train_batch(
            keys, mdp, cfg, target=env.goal, max_iterations=60_000, eval_every=100
        )
        assert np.all(r.converged)
        return r

    ps = run("prioritized_sweeping")
    np.testing.assert_array_equal(ps.q[:, env.goal], 0.0)  # terminal rows
    book = run("prioritized_sweeping", q_init=0.0)
    dyna = run("dyna_q")
    med = {
        k: np.median(r.iterations_to_optimal)
        for k, r in (("ps", ps), ("book", book), ("dyna", dyna))
    }
    assert med["ps"] < 0.5 * med["dyna"], med
    assert med["ps"] < 0.5 * med["book"], med
    # The optimism is the world's largest reward: explicit q_init=100 is the same run.
    same = run("prioritized_sweeping", q_init=100.0)
    np.testing.assert_array_equal(same.q, ps.q)
