"""Learners: samples and compute to the optimal policy, and raw update speed.

Part 1 (issue 3's headline): every algorithm with the default AgentConfig (the
authors' protocol: 50 % random actions, trials of at most 50 steps from random
cells, MFPT every 100 trials with 2 sweeps, Dyna 10 planning steps, alpha 0.1,
gamma 0.99) on random 2D grids (20 % obstacles, map seed 0) of side 10, 20, 30,
8 seeds each: iterations, trials and planning backups to the first evaluation at
which the greedy policy is optimal at every state that can reach the goal, and
the compute seconds of exactly that many iterations without evaluation. Median
and spread over seeds, next to the authors' recorded trials on 30x30.

Part 2: raw Q-learning updates per second of the compiled loop, one seed and a
64-seed batch (sequential and vectorised), next to numba scalar loops doing the
same update (episodic, epsilon-greedy, random restarts) on one core: one with
the library's random greedy ties (the same algorithm) and one with lowest-index
ties (np.argmax, the rule before random ties); Dyna-Q and MFPT-Q against numba
loops of the same algorithms.

XLA:CPU's small-while-loop limit is raised (`mfpt_jax.agents.fast_cpu_loops`,
bitwise the same results, 1.5-3x faster loops) unless --default-xla is given.
BLAS runs single-threaded (set below, before NumPy/JAX load): on this 2-core
machine, shared with other jobs, multi-threaded OpenBLAS made a 725-state dense
solve 10x slower. Timings are medians, compile excluded; the machine is shared
and busy, so compare numbers only within one run.

    python benchmarks/learners.py            # full protocol (~30-60 min)
    python benchmarks/learners.py --quick    # 10x10 and 20x20, 3 seeds (~3 min)
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import mfpt_jax as mj  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402

ALGORITHMS = ("q_learning", "dyna_q", "prioritized_sweeping", "mfpt_q", "mfpt_dyna")
AUTHORS_TRIALS_30X30 = {
    "q_learning": 279_874,
    "mfpt_q": 300,
    "dyna_q": 10_529,
    "mfpt_dyna": 800,
}


def budget(S: int, alg: str) -> tuple[int, int]:
    """(max_iterations, eval_every): generous caps, evaluation fine enough to
    resolve the fast learners (a run stops at its first optimal evaluation)."""
    logs = max(1.0, math.log10(S))
    if alg == "q_learning":
        cap = int(12_000 * S * logs)
        return cap, max(100, cap // 1500)
    cap = int(3_000 * S * logs)
    every = max(50, S // 4) if alg.startswith("mfpt") else max(50, S // 2)
    return cap, every


def stats(x):
    x = np.asarray(x, float)
    return {
        "median": float(np.median(x)),
        "q25": float(np.quantile(x, 0.25)),
        "q75": float(np.quantile(x, 0.75)),
        "min": float(x.min()),
        "max": float(x.max()),
    }


def part1(sides, seeds, algorithms, out):
    rows = []
    for side in sides:
        env = mj.GridWorld.random((side, side), obstacle_density=0.2, seed=0)
        mdp = env.to_mdp(gamma=0.99)
        S = mdp.num_states
        v_star = mj.optimal_values(mdp)
        keys = jax.random.split(jax.random.key(2018), seeds)
        for alg in algorithms:
            cfg = mj.AgentConfig(algorithm=alg)
            cap, every = budget(S, alg)
            t0 = time.perf_counter()
            res = mj.train_batch(
                keys,
                mdp,
                cfg,
                start=env.start,
                target=env.goal,
                max_iterations=cap,
                eval_every=every,
                v_star=v_star,
            )
            jax.block_until_ready(res)
            wall = time.perf_counter() - t0
            its = np.asarray(res.iterations_to_optimal)
            secs = [
                mj.time_train(
                    keys[i],
                    mdp,
                    cfg,
                    start=env.start,
                    target=env.goal,
                    iterations=max(int(its[i]), 1),
                    repeats=1,
                )
                for i in range(seeds)
            ]
            row = {
                "side": side,
                "states": S,
                "algorithm": alg,
                "seeds": seeds,
                "max_iterations": cap,
                "eval_every": every,
                "converged": int(np.sum(res.converged)),
                "iterations": stats(its),
                "trials": stats(res.trials),
                "backups": stats(res.backups),
                "plans": stats(res.plans),
                "paper_criterion_iterations": [int(x) for x in res.paper_iterations],
                "compute_seconds": stats(secs),
                "per_seed": {
                    "iterations": its.tolist(),
                    "trials": np.asarray(res.trials).tolist(),
                    "compute_seconds": secs,
                },
                "wall_seconds_with_evaluation": wall,
                "authors_trials": AUTHORS_TRIALS_30X30.get(alg) if side == 30 else None,
            }
            rows.append(row)
            print(
                f"  {side}x{side} {alg:21s} conv {row['converged']}/{seeds} "
                f"it {row['iterations']['median']:>11,.0f} "
                f"trials {row['trials']['median']:>9,.0f} "
                f"compute {row['compute_seconds']['median']:7.2f}s "
                f"(wall {wall:6.1f}s)",
                flush=True,
            )
            out["part1"] = rows
            save(out)
    return rows


def numba_loops(mdp, seed, planning_steps=10):
    """Compiled numba references of the library's loops on a deterministic world
    (the same update, restart rule and epsilon; Q in float64): a dict name ->
    run(n, r) -> (seconds, final Q) of n iterations with seed `seed + r`.

    - "q_lowest": epsilon-greedy Q-learning, greedy ties to the lowest index
      (np.argmax; the library's rule before random ties).
    - "q_random": the library's Q-learning: one uniform u per step; u < eps
      explores with action floor(u / eps * A), else (u - eps) / (1 - eps) picks
      uniformly among the tied greedy actions (`policy.epsilon_greedy`).
    - "dyna_q": that Q-learning plus `planning_steps` replays per step of a
      random observed state and a random action tried there, through the
      (deterministic) learned model (`agents.dyna`).
    - "mfpt_q": that Q-learning plus, after every `plan_every` trials, MFPT-VI on
      the learned model (`agents.mfpt_planner`, plan_order="mfpt"): the greedy
      policy over tried actions (random ties), its MFPT into the goal (on a
      deterministic model: the hop count along the greedy successors, by a
      breadth-first search back from the goal; inf where the path never gets
      there), the states sorted by it (stable, inf last), then 2 Gauss-Seidel
      sweeps of every tried pair in that order.
    """
    import numba

    ns = np.asarray(mdp.next_state[..., 0])
    rw = np.asarray(mdp.reward[..., 0], np.float64)
    term = np.asarray(mdp.terminal)
    starts = np.flatnonzero(~term)
    S, A = ns.shape
    gamma, alpha, eps, T = float(mdp.gamma), 0.1, 0.5, 50

    @numba.njit(cache=False, inline="always")
    def act(qs, u, random_ties):
        if u < eps:
            return min(int(u / eps * A), A - 1)
        if not random_ties:
            return np.argmax(qs)
        m, c = qs[0], 1
        for i in range(1, A):
            if qs[i] > m:
                m, c = qs[i], 1
            elif qs[i] == m:
                c += 1
        if c == 1:
            return np.argmax(qs)
        j = min(int((u - eps) / (1 - eps) * c), c - 1)
        for i in range(A):
            if qs[i] == m:
                if j == 0:
                    return i
                j -= 1
        return 0

    goal = np.flatnonzero(term)
    plan_every, sweeps = 100, 2

    @numba.njit(cache=False)
    def plan(q, tried):
        # Greedy policy over the tried actions (random ties), then hop counts.
        succ = np.full(S, -1, np.int64)
        for s in range(S):
            if term[s]:
                continue
            m, c = -np.inf, 0
            for a in range(A):
                if tried[s, a]:
                    if q[s, a] > m:
                        m, c = q[s, a], 1
                    elif q[s, a] == m:
                        c += 1
            if c == 0:
                continue
            j = np.random.randint(c)
            for a in range(A):
                if tried[s, a] and q[s, a] == m:
                    if j == 0:
                        succ[s] = ns[s, a]
                        break
                    j -= 1
        # Reverse edges of the greedy graph (CSR), then BFS from the goal.
        deg = np.zeros(S + 1, np.int64)
        for s in range(S):
            if succ[s] >= 0:
                deg[succ[s] + 1] += 1
        start = np.cumsum(deg)
        fill = start[:-1].copy()
        rev = np.empty(max(start[-1], 1), np.int64)
        for s in range(S):
            if succ[s] >= 0:
                rev[fill[succ[s]]] = s
                fill[succ[s]] += 1
        mu = np.full(S, np.inf)
        queue = np.empty(S, np.int64)
        head, tail = 0, 0
        for g in goal:
            mu[g] = 0.0
            queue[tail] = g
            tail += 1
        while head < tail:
            t = queue[head]
            head += 1
            for e in range(start[t], start[t + 1]):
                s = rev[e]
                if mu[s] == np.inf and not term[s]:
                    mu[s] = mu[t] + 1.0
                    queue[tail] = s
                    tail += 1
        order = np.argsort(mu, kind="mergesort")
        v = np.empty(S)
        for s in range(S):
            v[s] = 0.0 if term[s] else q[s].max()
        for _ in range(sweeps):
            for s in order:
                if term[s]:
                    continue
                for a in range(A):
                    if tried[s, a]:
                        q[s, a] = rw[s, a] + gamma * v[ns[s, a]]
                v[s] = q[s].max()

    @numba.njit(cache=False)
    def loop(q, n, seed, random_ties, replays, plans):
        np.random.seed(seed)
        s = starts[np.random.randint(starts.size)]
        t = 0
        trials = 0
        track = replays > 0 or plans  # the learned model (Q-learning keeps none)
        seen = np.zeros(S, np.int64)
        n_seen = 0
        tried = np.zeros((S, A), np.bool_)
        n_tried = np.zeros(S, np.int64)
        for _ in range(n):
            a = act(q[s], np.random.random(), random_ties)
            s2 = ns[s, a]
            boot = 0.0 if term[s2] else q[s2].max()
            q[s, a] += alpha * (rw[s, a] + gamma * boot - q[s, a])
            if track and not tried[s, a]:
                tried[s, a] = True
                if n_tried[s] == 0:
                    seen[n_seen] = s
                    n_seen += 1
                n_tried[s] += 1
            for _m in range(replays):
                sm = seen[np.random.randint(n_seen)]
                j = np.random.randint(n_tried[sm])
                am = 0
                for i in range(A):
                    if tried[sm, i]:
                        if j == 0:
                            am = i
                            break
                        j -= 1
                sm2 = ns[sm, am]
                bm = 0.0 if term[sm2] else q[sm2].max()
                q[sm, am] += alpha * (rw[sm, am] + gamma * bm - q[sm, am])
            t += 1
            if term[s2] or t >= T:
                trials += 1
                if plans and trials % plan_every == 0:
                    plan(q, tried)
                s = starts[np.random.randint(starts.size)]
                t = 0
            else:
                s = s2
        return q

    def runner(random_ties, replays, plans=False):
        loop(np.zeros(ns.shape), 10_000, 0, random_ties, replays, plans)  # compile

        def run(n, r):
            """(seconds, Q) of one n-iteration run with seed `seed + r`."""
            q = np.zeros(ns.shape)
            t0 = time.perf_counter()
            loop(q, n, seed + r, random_ties, replays, plans)
            return time.perf_counter() - t0, q

        return run

    return {
        "q_lowest": runner(False, 0),
        "q_random": runner(True, 0),
        "dyna_q": runner(True, planning_steps),
        "mfpt_q": runner(True, 0, True),
    }


def part2(side, n, batch, out):
    env = mj.GridWorld.random((side, side), obstacle_density=0.2, seed=0)
    mdp = env.to_mdp(gamma=0.99)
    cfg = mj.AgentConfig()
    kw = dict(start=env.start, target=env.goal, repeats=3)
    key = jax.random.key(0)
    keys = jax.random.split(key, batch)
    nb = max(n // batch, 1)
    res = {}
    try:
        numba_runs = numba_loops(mdp, 0)
    except ImportError:
        numba_runs = None
    # One seed, JAX and the numba loops interleaved (the machine is shared:
    # back-to-back blocks drifted by 2x), 5 rounds; each ratio is the median of
    # the paired ratios of its round.
    kw1 = dict(kw, repeats=1)
    jt, nt = [], {"q_lowest": [], "q_random": []}
    for r in range(5):
        jt.append(mj.time_train(key, mdp, cfg, iterations=n, **kw1))
        for name in nt if numba_runs is not None else ():
            nt[name].append(numba_runs[name](n, r)[0])
    res["jax_single"] = n / float(np.median(jt))
    res["numba_single"] = None
    if numba_runs is not None:
        # numba_single: the same algorithm as the library (random greedy ties).
        res["numba_single"] = n / float(np.median(nt["q_random"]))
        res["numba_single_lowest_index_ties"] = n / float(np.median(nt["q_lowest"]))
        for name, label in (("q_random", ""), ("q_lowest", "_lowest_index_ties")):
            ratio = np.asarray(nt[name]) / np.asarray(jt)
            res[f"jax_over_numba{label}_paired_median"] = float(np.median(ratio))
            res[f"jax_over_numba{label}_paired_all"] = ratio.tolist()
        # Dyna-Q (10 replays a step) and MFPT-Q (a plan every 100 trials)
        # against their numba loops, 3 interleaved pairs each.
        refs = {  # numba loop -> (the library's config, iterations)
            "q_random": (cfg, n),
            "dyna_q": (mj.AgentConfig(algorithm="dyna_q"), max(n // 20, 20_000)),
            "mfpt_q": (mj.AgentConfig(algorithm="mfpt_q"), n // 2),
        }
        for name in ("dyna_q", "mfpt_q"):
            c, k = refs[name]
            tj, tn = [], []
            for r in range(3):
                tj.append(mj.time_train(key, mdp, c, iterations=k, **kw1))
                tn.append(numba_runs[name](k, r)[0])
            res[f"{name}_jax_iterations_per_s"] = k / float(np.median(tj))
            res[f"{name}_numba_iterations_per_s"] = k / float(np.median(tn))
            res[f"{name}_jax_over_numba_paired_median"] = float(
                np.median(np.asarray(tn) / np.asarray(tj))
            )
        # The references learn what the library learns: mean Q over the
        # non-terminal pairs after the same number of iterations, averaged over
        # 4 seeds (different random streams: close, not equal).
        free = ~np.asarray(mdp.terminal)
        for name, (c, k) in refs.items():
            qj = [
                np.asarray(
                    mj.train(
                        jax.random.key(r),
                        mdp,
                        c,
                        max_iterations=k,
                        eval_every=k,
                        start=env.start,
                        target=env.goal,
                    ).q
                )[free].mean()
                for r in range(4)
            ]
            qn = [numba_runs[name](k, r)[1][free].mean() for r in range(4)]
            res[f"{name}_mean_q_jax_numba"] = [float(np.mean(qj)), float(np.mean(qn))]
    # 64 seeds (sequential inside one program) vs one seed doing as many updates,
    # interleaved, 3 pairs.
    bt, st_ = [], []
    for _ in range(3):
        bt.append(mj.time_train(keys, mdp, cfg, iterations=nb, vmap_size=1, **kw1))
        st_.append(mj.time_train(key, mdp, cfg, iterations=nb * batch, **kw1))
    res[f"jax_batch{batch}_sequential"] = batch * nb / float(np.median(bt))
    res["jax_single_same_period_as_batch"] = nb * batch / float(np.median(st_))
    res["batch_over_single_paired_median"] = float(
        np.median(np.asarray(st_) / np.asarray(bt))
    )
    for vs in (8, batch):
        t_vec = mj.time_train(keys, mdp, cfg, iterations=nb, vmap_size=vs, **kw)
        res[f"jax_batch{batch}_vmap{vs}"] = batch * nb / t_vec
    other = {}
    for alg in ALGORITHMS[1:]:
        m = max(n // 200, 2_000)
        t = mj.time_train(key, mdp, mj.AgentConfig(algorithm=alg), iterations=m, **kw)
        other[alg] = m / t
    res["iterations_per_second_other_algorithms"] = other
    res.update(side=side, states=mdp.num_states, iterations=n, batch=batch)
    out["part2"] = res
    save(out)
    print(f"\nQ-learning updates/s on {side}x{side} ({mdp.num_states} states):")
    for k, v in res.items():
        if isinstance(v, float) and k.startswith(("jax", "numba")) and "over" not in k:
            print(f"  {k:28s} {v / 1e6:7.2f} M/s")
    if res.get("numba_single"):
        r = res["jax_over_numba_paired_median"]
        r0 = res["jax_over_numba_lowest_index_ties_paired_median"]
        print(f"  jax / numba, random ties (paired median)        {r:.2f}")
        print(f"  jax / numba, lowest-index ties (paired median)  {r0:.2f}")
        for name in ("dyna_q", "mfpt_q"):
            d = res[f"{name}_jax_over_numba_paired_median"]
            print(
                f"  {name}: jax {res[f'{name}_jax_iterations_per_s']:,.0f} it/s, "
                f"numba {res[f'{name}_numba_iterations_per_s']:,.0f} it/s, "
                f"ratio {d:.2f}"
            )
        for name in ("q_random", "dyna_q", "mfpt_q"):
            qj, qn = res[f"{name}_mean_q_jax_numba"]
            print(f"  mean Q after the run, {name}: jax {qj:.3f}, numba {qn:.3f}")
    r = res["batch_over_single_paired_median"]
    print(f"  batch64 / single (paired median) {r:.2f}")
    print(
        "  other algorithms (iterations/s):", {k: f"{v:,.0f}" for k, v in other.items()}
    )
    return res


def layouts(side, n, batches, out):
    """Batched layouts of the bare Q-learning update (episodic, deterministic
    successors, randomness drawn before the loop), each as one lax.scan: one
    seed; vmap of it; a flat table with the batch as the minor axis updated by
    one scatter per step; a flat table with the batch as the major axis."""
    from jax import lax

    env = mj.GridWorld.random((side, side), obstacle_density=0.2, seed=0)
    mdp = env.to_mdp(gamma=0.99)
    S, A, _ = mdp.next_state.shape
    ns, rw, term = mdp.next_state[..., 0], mdp.reward[..., 0], mdp.terminal
    starts = jnp.argsort(term, stable=True).astype(jnp.int32)
    nfree = int((~term).sum())
    alpha, gamma, eps, T = 0.1, 0.99, 0.5, 50

    def single(key):
        u = jax.random.uniform(key, (n, 2))

        def body(c, u):
            q, s, t = c
            a = jnp.where(
                u[0] < eps, (u[0] / eps * A).astype(jnp.int32), jnp.argmax(q[s])
            )
            s2 = ns[s, a]
            boot = jnp.where(term[s2], 0.0, q[s2].max())
            q = q.at[s, a].add(alpha * (rw[s, a] + gamma * boot - q[s, a]))
            end = term[s2] | (t + 1 >= T)
            s = jnp.where(end, starts[(u[1] * nfree).astype(jnp.int32)], s2)
            return (q, s, jnp.where(end, 0, t + 1)), None

        c0 = (jnp.zeros((S, A)), jnp.int32(0), jnp.int32(0))
        return lax.scan(body, c0, u)[0][0]

    def flat(B, minor):
        def run(keys):
            u = jnp.moveaxis(
                jax.vmap(lambda k: jax.random.uniform(k, (n, 2)))(keys), 1, 0
            )
            b = jnp.arange(B)
            ar = jnp.arange(A)

            def idx(s, a):  # flat index of (seed, s, a); s, a: [B] or [B, A]
                bb = b if s.ndim == 1 else b[:, None]
                return (s * A + a) * B + bb if minor else bb * S * A + s * A + a

            def body(c, u):
                q, s, t = c
                qs = q[idx(s[:, None], ar[None, :])]  # [B, A]
                a = jnp.where(
                    u[:, 0] < eps,
                    (u[:, 0] / eps * A).astype(jnp.int32),
                    jnp.argmax(qs, -1),
                )
                s2 = ns[s, a]
                q2 = q[idx(s2[:, None], ar[None, :])]
                boot = jnp.where(term[s2], 0.0, q2.max(-1))
                qsa = jnp.take_along_axis(qs, a[:, None], 1)[:, 0]
                q = q.at[idx(s, a)].add(
                    alpha * (rw[s, a] + gamma * boot - qsa), unique_indices=True
                )
                end = term[s2] | (t + 1 >= T)
                s = jnp.where(end, starts[(u[:, 1] * nfree).astype(jnp.int32)], s2)
                return (q, s, jnp.where(end, 0, t + 1)), None

            z = jnp.zeros(B, jnp.int32)
            return lax.scan(body, (jnp.zeros(S * A * B), z, z), u)[0][0]

        return jax.jit(run)

    def rate(f, arg, count):
        jax.block_until_ready(f(arg))
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(arg))
            ts.append(time.perf_counter() - t0)
        return count / float(np.median(ts))

    res = {"single": rate(jax.jit(single), jax.random.key(0), n)}
    for B in batches:
        keys = jax.random.split(jax.random.key(0), B)
        res[f"vmap{B}"] = rate(jax.jit(jax.vmap(single)), keys, B * n)
        res[f"flat_batch_minor{B}"] = rate(flat(B, True), keys, B * n)
        res[f"flat_batch_major{B}"] = rate(flat(B, False), keys, B * n)
    out["layouts"] = {"side": side, "iterations_per_seed": n, "updates_per_second": res}
    save(out)
    print("\nbare Q-learning update, batched layouts (updates/s, all seeds):")
    for k, v in res.items():
        print(f"  {k:24s} {v / 1e6:7.2f} M/s")
    return res


OUT = Path("results/benchmarks/learners.json")


def save(out):
    path = Path(out.get("out", OUT))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))


def table(rows):
    print(
        "\n| grid | algorithm | converged | iterations (median [IQR]) | trials "
        "(median [IQR]) | authors' trials | planning backups | compute s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        it, tr, cs = r["iterations"], r["trials"], r["compute_seconds"]
        auth = r["authors_trials"]
        print(
            f"| {r['side']}x{r['side']} ({r['states']}) | {r['algorithm']} | "
            f"{r['converged']}/{r['seeds']} | {it['median']:,.0f} "
            f"[{it['q25']:,.0f}-{it['q75']:,.0f}] | {tr['median']:,.0f} "
            f"[{tr['q25']:,.0f}-{tr['q75']:,.0f}] | "
            f"{'' if auth is None else f'{auth:,}'} | {r['backups']['median']:,.0f} | "
            f"{cs['median']:.3f} [{cs['q25']:.3f}-{cs['q75']:.3f}] |"
        )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes, few seeds")
    p.add_argument("--sides", type=int, nargs="*", default=None)
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--algorithms", nargs="*", default=list(ALGORITHMS))
    p.add_argument("--out", default=str(OUT), help="JSON file to write")
    p.add_argument("--skip-part1", action="store_true")
    p.add_argument("--skip-part2", action="store_true")
    p.add_argument(
        "--layouts", action="store_true", help="also time batched table layouts"
    )
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's small-loop limit at its default (see agents/cpu.py)",
    )
    a = p.parse_args(argv)
    fast = False if a.default_xla else fast_cpu_loops()
    sides = a.sides or ([10, 20] if a.quick else [10, 20, 30])
    seeds = a.seeds or (3 if a.quick else 8)
    out = {
        "out": a.out,
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "cpus": os.cpu_count(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average_at_start": os.getloadavg(),
        "note": "shared 2-core machine, busy with other jobs; medians",
        "fast_cpu_loops": fast,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "dtype": str(jnp.zeros(()).dtype),
    }
    if not a.skip_part2:
        part2(30, 2_000_000 if a.quick else 8_000_000, 64, out)
    if a.layouts:
        layouts(30, 200_000, (8, 64), out)
    if not a.skip_part1:
        rows = part1(sides, seeds, a.algorithms, out)
        table(rows)
    out["load_average_at_end"] = os.getloadavg()
    save(out)
    print(f"\nwrote {a.out}")


if __name__ == "__main__":
    main()
