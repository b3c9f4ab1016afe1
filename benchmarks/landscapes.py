"""Paper Fig. 1: the world, the converged policy with a trajectory, and the
reachability landscape at four or more stages of MFPT-Q learning.

The landscape is the MFPT to the goal of the agent's greedy policy in its learned
model, clipped at 600 as in the paper (unreachable states, MFPT = inf, show at the
clip). The world is the built-in block world (`experiments.BLOCKS_2D`).

    python benchmarks/landscapes.py --quick
    python benchmarks/landscapes.py

Writes into --out (default results/): landscapes.png (Fig. 1c-f), policy.png
(Fig. 1a/b: world, converged policy as arrows, a sampled trajectory),
landscapes.json (stages, reachable fraction, MFPT from the start).

XLA:CPU's small-while-loop limit is raised first (`mfpt_jax.agents.fast_cpu_loops`:
bitwise the same results, faster loops) unless --default-xla is given.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from mfpt_jax import experiments as ex  # noqa: E402
from mfpt_jax import plotting as pl  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a 12x12 world")
    p.add_argument("--out", default="results")
    p.add_argument("--size", type=int, help="cells per side (default 24)")
    p.add_argument("--stages", type=int, default=5, help="landscapes (>= 2)")
    p.add_argument("--algorithm", default="mfpt_q")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's small-loop limit at its default "
        "(mfpt_jax.agents.fast_cpu_loops)",
    )
    args = p.parse_args(argv)
    fast = False if args.default_xla else fast_cpu_loops()  # before any JAX work
    n = args.size or (12 if args.quick else 24)
    t0 = time.perf_counter()
    env = ex.make_env(ex.box_world(n))
    mdp = env.to_mdp(gamma=0.99)
    stages = ex.landscape_stages(
        env, mdp, n_stages=args.stages, seed=args.seed, algorithm=args.algorithm
    )
    record = []
    for s in stages:
        reach = float(np.isfinite(s["mu"]).mean())
        record.append(
            {
                "iterations": s["iterations"],
                "trials": s["trials"],
                "reachable_fraction": reach,
                "mfpt_start": float(s["mu"][env.start]),
            }
        )
        print(
            f"{s['iterations']:>9,} iterations ({s['trials']:,} trials): "
            f"{reach:.0%} of states reach the goal, MFPT from start "
            f"{s['mu'][env.start]:.1f}"
        )
    titles = [f"{s['iterations']:,} it., {s['trials']:,} trials" for s in stages]
    suffix = "_quick" if args.quick else ""
    os.makedirs(args.out, exist_ok=True)
    f1 = pl.save(
        pl.landscapes(env, [s["mu"] for s in stages], titles),
        os.path.join(args.out, f"landscapes{suffix}.png"),
    )
    final = stages[-1]
    path = ex.rollout(
        mdp, final["policy"], env.start, seed=args.seed, max_steps=10 * env.num_states
    )
    fig = pl.world_and_policy(env, final["policy"], path)
    f2 = pl.save(fig, os.path.join(args.out, f"policy{suffix}.png"))
    with open(os.path.join(args.out, f"landscapes{suffix}.json"), "w") as f:
        json.dump(
            {
                "size": n,
                "num_states": env.num_states,
                "seed": args.seed,
                "algorithm": args.algorithm,
                "stages": record,
                "trajectory": path.tolist(),
                "fast_cpu_loops": fast,
            },
            f,
            indent=1,
        )
    print(f"wrote {f1}, {f2} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
