"""Paper Fig. 4 and 6: the 3D voxel world with a trajectory, and the greedy
trajectory of Q-learning after increasing amounts of training.

The world is `experiments.WALLS_3D` (fly over the first wall, under the second)
at --resolution voxels per side. One Q-learning agent (seed 0) is trained for
increasing numbers of iterations; after each, its greedy policy is followed on
the true model from the start (at most 4 x the grid's perimeter of moves). The
last stage is trained until its greedy policy is optimal.

    python benchmarks/trajectories_3d.py --quick
    python benchmarks/trajectories_3d.py

Writes into --out (default results/): world_3d.png (Fig. 4), trajectories_3d.png
(Fig. 6), trajectories_3d.json (the paths and the trials behind each stage).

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

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mfpt_jax import agents  # noqa: E402
from mfpt_jax import experiments as ex  # noqa: E402
from mfpt_jax import plotting as pl  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402


def greedy_path(env, mdp, q):
    policy = np.asarray(jax.numpy.argmax(q, axis=-1))
    cap = 4 * sum(env.shape)
    return ex.rollout(mdp, policy, env.start, seed=None, max_steps=cap)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a 7^3 world")
    p.add_argument("--out", default="results")
    p.add_argument("--resolution", type=int, help="voxels per side (default 10)")
    p.add_argument("--algorithm", default="q_learning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's small-loop limit at its default "
        "(mfpt_jax.agents.fast_cpu_loops)",
    )
    args = p.parse_args(argv)
    fast = False if args.default_xla else fast_cpu_loops()  # before any JAX work
    n = args.resolution or (7 if args.quick else 10)
    t0 = time.perf_counter()
    env = ex.make_env(ex.box_world(n, start=ex.WALLS_3D["start"]))
    mdp = env.to_mdp(gamma=0.99)
    cfg = agents.AgentConfig(algorithm=args.algorithm)
    key = jax.random.PRNGKey(args.seed)
    max_it, every = ex.default_budget(env.num_states, args.algorithm)
    full = agents.train(
        key,
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=max_it,
        eval_every=every,
    )
    n_opt = int(full.iterations_to_optimal)
    print(
        f"{args.algorithm} on {n}^3 walls ({env.num_states} states): optimal after "
        f"{n_opt:,} iterations, {int(full.trials):,} trials "
        f"(converged={bool(full.converged)})"
    )
    stages = [max(int(f * n_opt), 1) for f in (0.02, 0.08, 0.3)] + [n_opt]
    paths, titles, record = [], [], []
    for it in stages:
        res = agents.train(
            key,
            mdp,
            cfg,
            start=env.start,
            target=env.goal,
            max_iterations=it,
            eval_every=None,
        )
        path = greedy_path(env, mdp, res.q)
        reached = bool(path[-1] == env.goal)
        paths.append(path)
        titles.append(
            f"after {int(res.trials):,} trials"
            + ("" if reached else " (goal not reached)")
        )
        record.append(
            {
                "iterations": it,
                "trials": int(res.trials),
                "reached_goal": reached,
                "path": path.tolist(),
            }
        )
        print(
            f"  {it:>10,} iterations, {int(res.trials):>8,} trials: path of "
            f"{len(path) - 1} moves, goal reached: {reached}"
        )
    titles[-1] = f"optimal policy ({int(full.trials):,} trials)"
    os.makedirs(args.out, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    f4 = pl.save(
        pl.world_3d(env, paths[-1], title=f"{n}^3 voxel world, start pink, goal red"),
        os.path.join(args.out, f"world_3d{suffix}.png"),
    )
    f6 = pl.save(
        pl.trajectories_3d(env, paths, titles),
        os.path.join(args.out, f"trajectories_3d{suffix}.png"),
    )
    with open(os.path.join(args.out, f"trajectories_3d{suffix}.json"), "w") as f:
        json.dump(
            {
                "resolution": n,
                "num_states": env.num_states,
                "algorithm": args.algorithm,
                "seed": args.seed,
                "iterations_to_optimal": n_opt,
                "stages": record,
                "fast_cpu_loops": fast,
            },
            f,
            indent=1,
        )
    print(f"wrote {f4}, {f6} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
