"""The learners' trust checks, as numbers: the Dyna maze with random greedy ties,
and iterations to optimal against the reward scale.

1. Sutton & Barto's Dyna maze (Example 8.1, Fig. 8.2: 47 states, 4 actions,
   reward 1 on entering the goal, gamma 0.95), episodes from the start, epsilon
   0.1, alpha 0.1, Q = 0, for n = 0 (Q-learning), 5 and 50 planning steps
   (Dyna-Q), `--seeds` seeds: the first episode's length (a random search: no
   value is known before the goal is reached), the median length of episodes
   2-10, and the episodes until the greedy path from the start is a shortest
   path (evaluated every `--every` steps, at most `--budget` steps).
2. Q-learning on a random 10 x 10 grid with every reward multiplied by c = 2^-10,
   1e-3, 1, 1e3, 2^10, 1e13 (float64): iterations to optimal. The tolerance is
   relative to the value scale and Q-learning from Q = 0 is linear in the
   rewards, so they are the same for every c as long as the arithmetic is:
   exactly for powers of two; for other c rounding can change which greedy
   actions tie exactly, and a different random tie-break changes the run.

    python benchmarks/trust.py                 # 16 seeds (~3 min)

Writes results/benchmarks/trust.json and prints both tables.
"""

from __future__ import annotations

import os

os.environ.setdefault("JAX_ENABLE_X64", "1")  # part 2 needs float64 at c = 1e13
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "trust.json"


def dyna_maze(seeds, every, cap, budget):
    import jax

    import mfpt_jax as mj

    env = mj.GridWorld.dyna_maze()
    mdp = env.to_mdp(gamma=0.95)
    keys = jax.random.split(jax.random.key(0), seeds)
    rows = []
    for n in (0, 5, 50):
        cfg = mj.AgentConfig(
            algorithm="q_learning" if n == 0 else "dyna_q",
            planning_steps=n,
            epsilon=0.1,
            alpha=0.1,
            start_mode="start",
            max_trial_steps=cap,
        )
        kw = dict(start=env.start, target=env.goal, eval_every=every)
        # Episode boundaries from a run that never stops (V* set above the optimum).
        free = mj.train_batch(
            keys, mdp, cfg, max_iterations=cap, v_star=mj.optimal_values(mdp) + 1, **kw
        )
        ct, ci = np.asarray(free.curve_trials), np.asarray(free.curve_iterations)

        def start_of(i, e, ct=ct, ci=ci):
            ok = ct[i] >= e
            return int(ci[i][np.argmax(ok)]) if ok.any() else cap

        # Episode 1 starts at 0: episode 2's start is episode 1's length.
        starts = np.array([[start_of(i, e) for e in (2, 11)] for i in range(seeds)])
        first = starts[:, 0]
        later = (starts[:, 1] - starts[:, 0]) / 9
        res = mj.train_batch(keys, mdp, cfg, max_iterations=budget, **kw)
        episodes = np.asarray(res.trials)
        rows.append(
            {
                "n": n,
                "first_episode_steps": first.tolist(),
                "median_first_episode": float(np.median(first)),
                "median_steps_episodes_2_10": float(np.median(later)),
                "converged": int(np.asarray(res.converged).sum()),
                "episodes_to_optimal": episodes.tolist(),
                "median_episodes_to_optimal": float(np.median(episodes)),
                "median_iterations_to_optimal": float(
                    np.median(np.asarray(res.iterations_to_optimal))
                ),
            }
        )
        r = rows[-1]
        print(
            f"  n = {n:>2}: first episode {r['median_first_episode']:7,.0f} steps "
            f"(range {first.min():,}-{first.max():,}), episodes 2-10 "
            f"{r['median_steps_episodes_2_10']:6,.1f} steps each, optimal after "
            f"{r['median_episodes_to_optimal']:5,.0f} episodes "
            f"({r['converged']}/{seeds} converged)",
            flush=True,
        )
    return rows


def reward_scale():
    import jax

    import mfpt_jax as mj

    rows = []
    for c in (2.0**-10, 1e-3, 1.0, 1e3, 2.0**10, 1e13):
        env = mj.GridWorld.random(
            (10, 10),
            obstacle_density=0.2,
            seed=0,
            goal_reward=100.0 * c,
            step_reward=-1.0 * c,
        )
        mdp = env.to_mdp(gamma=0.99)
        res = mj.train(
            jax.random.key(3),
            mdp,
            mj.AgentConfig(),
            target=env.goal,
            max_iterations=2_000_000,
            eval_every=1_000,
        )
        rows.append(
            {
                "scale": c,
                "dtype": str(mdp.dtype),
                "converged": bool(res.converged),
                "iterations_to_optimal": int(res.iterations_to_optimal),
            }
        )
        print(
            f"  c = {c:g}: converged {bool(res.converged)}, iterations to optimal "
            f"{int(res.iterations_to_optimal):,} ({mdp.dtype})",
            flush=True,
        )
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=16)
    p.add_argument("--every", type=int, default=5)
    p.add_argument("--cap", type=int, default=20_000, help="steps of one episode")
    p.add_argument("--budget", type=int, default=400_000, help="steps of a run")
    p.add_argument("--out", default=str(OUT))
    a = p.parse_args(argv)
    import jax

    from mfpt_jax.agents import fast_cpu_loops

    fast = fast_cpu_loops()
    t0 = time.perf_counter()
    print("Dyna maze, episodes from the start (Sutton & Barto, Fig. 8.2):")
    maze = dyna_maze(a.seeds, a.every, a.cap, a.budget)
    print("Q-learning, random 10 x 10 grid, rewards times c:")
    scale = reward_scale()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "dyna_maze": maze,
                "reward_scale": scale,
                "jax": jax.__version__,
                "fast_cpu_loops": fast,
                "cores": os.cpu_count(),
                "load_average": os.getloadavg(),
                "wall_s": time.perf_counter() - t0,
            },
            indent=1,
        )
    )
    print(f"wall {time.perf_counter() - t0:.0f} s; wrote {out}")


if __name__ == "__main__":
    main()
