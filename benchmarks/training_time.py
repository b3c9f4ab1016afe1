"""Paper Fig. 7: training time of a robot in a 3D world at several voxel sizes.

Training time = iterations to optimal x step_time_s (the time one real move takes)
+ compute time. The world is the same at every resolution: two walls (fly over
the first, under the second) and a pillar, built as boxes in the unit cube and
rasterised (a voxel is an obstacle when its centre is in a box). Smaller voxels
mean more states. Resumable.

    python benchmarks/training_time.py --quick
    python benchmarks/training_time.py --step-time 0.5

Writes into --out (default results/): training_time.jsonl, training_time.png,
training_time_summary.csv/json.

XLA:CPU's small-while-loop limit is raised first (`mfpt_jax.agents.fast_cpu_loops`:
bitwise the same results, faster loops) unless --default-xla is given.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from reproduce_2d import write_summary  # noqa: E402

from mfpt_jax import experiments as ex  # noqa: E402
from mfpt_jax import plotting as pl  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402
from mfpt_jax.cli import format_table  # noqa: E402

ALGORITHMS = ("q_learning", "mfpt_q", "dyna_q", "mfpt_dyna")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="coarse voxels, 3 seeds")
    p.add_argument("--out", default="results")
    p.add_argument(
        "--resolutions",
        type=lambda t: [int(x) for x in t.split(",")],
        help="voxels per side (default 5,7,8,10,12; quick 5,7,8)",
    )
    p.add_argument("--seeds", type=int, help="seeds (default 8; quick 3)")
    p.add_argument(
        "--step-time",
        type=float,
        default=0.5,
        help="seconds one real move of the robot takes (default 0.5)",
    )
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's small-loop limit at its default "
        "(mfpt_jax.agents.fast_cpu_loops)",
    )
    args = p.parse_args(argv)
    fast = False if args.default_xla else fast_cpu_loops()  # before any JAX work
    res = args.resolutions or ([5, 7, 8] if args.quick else [5, 7, 8, 10, 12])
    seeds = args.seeds or (3 if args.quick else 8)
    name = "training_time" + ("_quick" if args.quick else "")
    specs = [ex.box_world(n, start=ex.WALLS_3D["start"]) for n in res]
    cells = []
    for spec in specs:
        S = ex.make_env(spec).num_states
        cells += ex.grid(
            ALGORITHMS,
            [spec],
            range(seeds),
            max_iterations=lambda e, a, S=S: ex.default_budget(S, a)[0],
            eval_every=lambda e, a, S=S: ex.default_budget(S, a)[1],
        )
    t0 = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    rows = ex.run_sweep(cells, os.path.join(args.out, name + ".jsonl"))
    wall = time.perf_counter() - t0
    for r in rows:
        r["training_time_s"] = (
            r["iterations_to_optimal"] * args.step_time + r["compute_time_s"]
        )
    summary = ex.summarize(rows, metrics=(*ex.metrics.METRICS, "training_time_s"))
    print(format_table(summary, by=("algorithm", "num_states")))
    print(f"training time [s] at step_time_s={args.step_time}:")
    for s in summary:
        print(
            f"  {s['algorithm']:>12} {s['num_states']:>6} states: "
            f"{s['training_time_s']:12,.0f} (moving "
            f"{s['iterations_to_optimal'] * args.step_time:,.0f} + compute "
            f"{s['compute_time_s']:.2f})"
        )
    fig = pl.training_time(summary, args.step_time)
    fig.suptitle(
        "3D wall world at several voxel sizes: training time = iterations "
        "x step time + compute",
        fontsize=10,
    )
    png = pl.save(fig, os.path.join(args.out, name + ".png"))
    write_summary(
        summary,
        os.path.join(args.out, name + "_summary.csv"),
        os.path.join(args.out, name + "_summary.json"),
        {
            "step_time_s": args.step_time,
            "resolutions": res,
            "seeds": seeds,
            "wall_s_this_run": wall,
            "fast_cpu_loops": fast,
        },
    )
    print(f"wrote {png} ({wall:.0f} s)")


if __name__ == "__main__":
    main()
