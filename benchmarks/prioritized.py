"""Prioritized sweeping against Dyna-Q on Sutton & Barto's Dyna maze.

The maze of Example 8.1 (6 x 9 cells, 4 moves, reward +1 on entering the goal,
gamma 0.95) and its scaled-up versions (Example 8.4: every cell a k x k block,
start and goal the top-left cells of their blocks, shortest path 14 k). Episodes
from the start, epsilon 0.1, n = 5 planning updates per real step. Measured:
real steps and Q-value updates (real + planning) until the greedy path from the
start is a shortest path (deterministic argmax, checked after every real step in
the references and every `--eval-every` steps in the library).

Contenders, side by side:
  * ref_ps: plain-Python prioritized sweeping, the book's box "Prioritized sweeping
    for a deterministic environment" (a heapq priority queue of pairs keeping the
    higher priority of a pair already queued, threshold theta, no direct RL
    update, predecessors from the learned model), alpha 1;
  * ref_dyna: plain-Python tabular Dyna-Q (the book's box), alpha 0.1;
  * lib_ps / lib_dyna: `mj.train` with algorithm="prioritized_sweeping" / "dyna_q"
    (alpha as given; the library also does the Q-learning update on each real
    step, which counts as an update). lib_ps starts optimistic (its default
    q_init: the maze's largest reward, 1); lib_ps_q0 from Q = 0, as the book.
Both references break behaviour ties at random (the book's convention); the
library's behaviour ties are its own.

    python benchmarks/prioritized.py                  # scales 1,2,3, 10 seeds
    python benchmarks/prioritized.py --scales 1 --seeds 5

Also times the library's learners (iterations per second, no evaluation) on each
maze (`--speed-iterations`). The run is heavy-tailed: after the first episode
(a random search: no value is known before the goal is reached) some seeds find
the shortest path within a few episodes and others follow a longer path for tens
of thousands of steps before exploration finds the shortcut, so compare medians
over many seeds, and updates (planning) rather than samples.

Writes results/benchmarks/prioritized.json and prints a table.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import heapq  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import NamedTuple  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# Example 8.1: S start, G goal, # wall (rows top to bottom)
MAZE = ["..#....#G", "..#....#.", "S.#....#.", ".....#...", ".........", "........."]
MOVES = [(-1, 0), (0, 1), (1, 0), (0, -1)]  # N, E, S, W


class Maze(NamedTuple):
    succ: np.ndarray  # int [S, A] successor of each move
    reward: np.ndarray  # float [S, A]
    terminal: np.ndarray  # bool [S]
    start: int
    goal: int
    shortest: int  # moves on a shortest path from the start
    gamma: float


def dyna_maze(scale=1, gamma=0.95) -> Maze:
    """The Dyna maze with every cell a scale x scale block, as arrays."""
    k = scale
    grid = np.array([list(r) for r in MAZE]).repeat(k, 0).repeat(k, 1)
    free = grid != "#"
    cells = [c for c in np.ndindex(free.shape) if free[c]]
    index = {c: i for i, c in enumerate(cells)}
    start, goal = index[(2 * k, 0)], index[(0, 8 * k)]
    S = len(cells)
    succ = np.zeros((S, 4), np.int64)
    for i, (r, c) in enumerate(cells):
        for a, (dr, dc) in enumerate(MOVES):
            succ[i, a] = index.get((r + dr, c + dc), i)
    reward = (succ == goal).astype(float)
    terminal = np.arange(S) == goal
    # breadth-first distance from the start
    dist = {start: 0}
    frontier = [start]
    while goal not in dist:
        nxt = []
        for s in frontier:
            for t in succ[s]:
                if t not in dist:
                    dist[t] = dist[s] + 1
                    nxt.append(t)
        frontier = nxt
    return Maze(succ, reward, terminal, start, goal, dist[goal], gamma)


def greedy_is_shortest(Q, m: Maze) -> bool:
    """Whether the deterministic-argmax path from the start reaches the goal in
    the fewest moves."""
    s = m.start
    for _ in range(m.shortest):
        s = m.succ[s, int(np.argmax(Q[s]))]
        if s == m.goal:
            return True
    return False


def _result(steps, updates, episodes, first, ok):
    """One run's record; `first` is the length of the first episode (the random
    search before any value is known; None if the run ended inside it)."""
    first = steps if first is None else first
    return dict(steps=steps, updates=updates, episodes=episodes, first=first, ok=ok)


def _act(Q, s, eps, rng):
    if rng.random() < eps:
        return int(rng.integers(Q.shape[1]))
    best = np.flatnonzero(Q[s] == Q[s].max())
    return int(best[rng.integers(best.size)])


def ref_dyna_q(m: Maze, seed, *, alpha=0.1, eps=0.1, n=5, max_steps=10**6):
    """Tabular Dyna-Q (Sutton & Barto, Section 8.2 box): direct Q-learning update,
    model update, n replays of random observed (state, tried action)."""
    rng = np.random.default_rng(seed)
    Q = np.zeros(m.succ.shape)
    tried = {}  # state -> list of tried actions (deterministic model: m itself)
    steps = updates = episodes = 0
    first = None
    while steps < max_steps:
        if episodes == 1:
            first = steps
        s = m.start
        episodes += 1
        while not m.terminal[s] and steps < max_steps:
            a = _act(Q, s, eps, rng)
            s2, r = m.succ[s, a], m.reward[s, a]
            boot = 0.0 if m.terminal[s2] else Q[s2].max()
            Q[s, a] += alpha * (r + m.gamma * boot - Q[s, a])
            acts = tried.setdefault(s, [])
            if a not in acts:
                acts.append(a)
            states = list(tried)
            for _ in range(n):
                sp = states[rng.integers(len(states))]
                ap = tried[sp][rng.integers(len(tried[sp]))]
                t, rr = m.succ[sp, ap], m.reward[sp, ap]
                bt = 0.0 if m.terminal[t] else Q[t].max()
                Q[sp, ap] += alpha * (rr + m.gamma * bt - Q[sp, ap])
            steps += 1
            updates += 1 + n
            s = s2
            if greedy_is_shortest(Q, m):
                return _result(steps, updates, episodes, first, True)
    return _result(steps, updates, episodes, first, False)


def ref_prioritized_sweeping(
    m: Maze, seed, *, alpha=1.0, eps=0.1, n=5, theta=1e-4, max_steps=10**6
):
    """Prioritized sweeping for a deterministic environment (Sutton & Barto,
    Section 8.4 box; Moore & Atkeson 1993): no direct update; the real pair is
    queued by its |TD error|, then up to n pops, each updating the pair and
    queueing the predecessors of its state (from the learned model) whose
    |TD error| exceeds theta. A pair already queued keeps the higher priority."""
    rng = np.random.default_rng(seed)
    Q = np.zeros(m.succ.shape)
    model = {}  # (s, a) -> (r, s')
    preds = {}  # s' -> set of (s, a) observed to lead to s'
    heap, queued, tick = [], {}, 0

    def v(s):
        return 0.0 if m.terminal[s] else Q[s].max()

    def push(pair, p):
        nonlocal tick
        if p > theta and p > queued.get(pair, 0.0):
            queued[pair] = p
            tick += 1
            heapq.heappush(heap, (-p, tick, pair))

    def pop():
        while heap:
            negp, _, pair = heapq.heappop(heap)
            if queued.get(pair) == -negp:
                del queued[pair]
                return pair
        return None

    steps = updates = episodes = 0
    first = None
    while steps < max_steps:
        if episodes == 1:
            first = steps
        s = m.start
        episodes += 1
        while not m.terminal[s] and steps < max_steps:
            a = _act(Q, s, eps, rng)
            s2, r = int(m.succ[s, a]), float(m.reward[s, a])
            model[(s, a)] = (r, s2)
            preds.setdefault(s2, set()).add((s, a))
            push((s, a), abs(r + m.gamma * v(s2) - Q[s, a]))
            for _ in range(n):
                pair = pop()
                if pair is None:
                    break
                ps, pa = pair
                rr, t = model[pair]
                Q[ps, pa] += alpha * (rr + m.gamma * v(t) - Q[ps, pa])
                updates += 1
                for pb in preds.get(ps, ()):
                    push(pb, abs(model[pb][0] + m.gamma * v(ps) - Q[pb]))
            steps += 1
            s = s2
            if greedy_is_shortest(Q, m):
                return _result(steps, updates, episodes, first, True)
    return _result(steps, updates, episodes, first, False)


def _library_setup(m: Maze, algorithm, *, alpha, eps, n, theta, q_init=None):
    import mfpt_jax as mj

    S = m.succ.shape[0]
    mdp = mj.TabularMDP.from_successors(
        m.succ[:, :, None],
        np.ones((S, 4, 1)),
        m.reward[:, :, None],
        terminal=m.terminal,
        gamma=m.gamma,
    )
    cfg = mj.AgentConfig(
        algorithm=algorithm,
        alpha=alpha,
        epsilon=eps,
        planning_steps=n,
        ps_threshold=theta,
        q_init=q_init,
        sampling="episodic",
        start_mode="start",
        max_trial_steps=10**6,
    )
    return mdp, cfg


def library_speed(m: Maze, algorithm, iterations, **kw):
    """Iterations per second of the compiled learner (no evaluation; median of
    3 runs after a compiling one)."""
    import jax

    import mfpt_jax as mj

    mdp, cfg = _library_setup(m, algorithm, **kw)
    key = jax.random.PRNGKey(0)
    secs = mj.time_train(key, mdp, cfg, iterations=iterations, start=m.start)
    return iterations / secs


def library_run(
    m: Maze, seed, algorithm, *, alpha, eps, n, theta, eval_every, cap, q_init=None
):
    import jax

    import mfpt_jax as mj

    mdp, cfg = _library_setup(
        m, algorithm, alpha=alpha, eps=eps, n=n, theta=theta, q_init=q_init
    )
    r = mj.train(
        jax.random.PRNGKey(seed),
        mdp,
        cfg,
        start=m.start,
        max_iterations=cap,
        eval_every=eval_every,
    )
    steps = int(r.iterations_to_optimal)
    its, trials = np.asarray(r.curve_iterations), np.asarray(r.curve_trials)
    second = its[(trials >= 2) & (its >= 0)]
    first = int(second[0]) - 1 if second.size and eval_every == 1 else None
    return _result(
        steps, steps + int(r.backups), int(r.trials), first, bool(r.converged)
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scales", default="1,2,3")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--n", type=int, default=5)
    p.add_argument("--theta", type=float, default=1e-4)
    p.add_argument("--eval-every", type=int, default=1)
    p.add_argument("--cap", type=int, default=200_000)
    p.add_argument(
        "--contenders", default="ref_ps,ref_dyna,lib_ps,lib_ps_a1,lib_ps_q0,lib_dyna"
    )
    p.add_argument("--out", default=None)
    p.add_argument("--alpha-ps", type=float, default=1.0, help="library PS alpha")
    p.add_argument(
        "--speed-iterations",
        type=int,
        default=20_000,
        help="iterations timed per library learner and scale (0: skip)",
    )
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    kw = dict(eps=0.1, n=a.n)
    lib = dict(theta=a.theta, eval_every=a.eval_every, cap=a.cap, **kw)
    runs = {
        "ref_ps": lambda m, s: ref_prioritized_sweeping(
            m, s, alpha=1.0, theta=a.theta, max_steps=a.cap, **kw
        ),
        "ref_dyna": lambda m, s: ref_dyna_q(m, s, alpha=0.1, max_steps=a.cap, **kw),
        "lib_ps": lambda m, s: library_run(
            m, s, "prioritized_sweeping", alpha=0.1, **lib
        ),
        "lib_ps_a1": lambda m, s: library_run(
            m, s, "prioritized_sweeping", alpha=a.alpha_ps, **lib
        ),
        "lib_ps_q0": lambda m, s: library_run(
            m, s, "prioritized_sweeping", alpha=0.1, q_init=0.0, **lib
        ),
        "lib_dyna": lambda m, s: library_run(m, s, "dyna_q", alpha=0.1, **lib),
    }
    rows = []
    t0 = time.perf_counter()
    out = Path(a.out or ROOT / "results" / "benchmarks" / "prioritized.json")
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():  # after every row: an interrupted run keeps what it measured
        meta = {
            "seeds": a.seeds,
            "n": a.n,
            "theta": a.theta,
            "epsilon": 0.1,
            "eval_every": a.eval_every,
            "jax": jax.__version__,
            "cores": os.cpu_count(),
            "wall_s": time.perf_counter() - t0,
            "load_average_end": os.getloadavg(),
        }
        out.write_text(json.dumps({"rows": rows, **meta}, indent=1))

    print(
        f"{'scale':>5} {'states':>6} {'contender':>10} {'ok':>5} "
        f"{'steps':>9} {'updates':>10} {'1st ep':>7} {'after':>7} {'seconds':>8}"
    )
    for k in (int(x) for x in a.scales.split(",")):
        m = dyna_maze(k)
        for name in a.contenders.split(","):
            t = time.perf_counter()
            res = [runs[name](m, seed) for seed in range(a.seeds)]
            secs = time.perf_counter() - t
            row = {
                "scale": k,
                "states": int(m.succ.shape[0]),
                "shortest": m.shortest,
                "contender": name,
                "runs": res,
                "converged": sum(r["ok"] for r in res),
                "median_steps": float(np.median([r["steps"] for r in res])),
                "median_updates": float(np.median([r["updates"] for r in res])),
                "median_first_episode": float(np.median([r["first"] for r in res])),
                "median_steps_after_first": float(
                    np.median([r["steps"] - r["first"] for r in res])
                ),
                "seconds": secs,
            }
            rows.append(row)
            save()
            print(
                f"{k:>5} {row['states']:>6} {name:>10} "
                f"{row['converged']:>2}/{a.seeds:<2} {row['median_steps']:>9,.0f} "
                f"{row['median_updates']:>10,.0f} "
                f"{row['median_first_episode']:>7,.0f} "
                f"{row['median_steps_after_first']:>7,.0f} {secs:>8.1f}",
                flush=True,
            )
        if a.speed_iterations:
            for alg in ("prioritized_sweeping", "dyna_q"):
                rate = library_speed(
                    m, alg, a.speed_iterations, alpha=0.1, theta=a.theta, **kw
                )
                rows.append(
                    {"scale": k, "contender": f"speed_{alg}", "iterations_per_s": rate}
                )
                print(f"{k:>5} {'':>6} {alg:>20} {rate:>12,.0f} iterations/s")
    save()
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
