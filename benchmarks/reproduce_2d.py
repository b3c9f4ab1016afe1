"""Paper Fig. 3: compute time and iterations to optimal against the number of states.

Q-learning vs MFPT-Q and Dyna-Q vs MFPT-DYNA (prioritized sweeping alongside) on
2D random-obstacle grids (20 % obstacles, 9 actions, step reward -1, goal reward
100, gamma 0.99), each algorithm with its seeds batched. Medians with the 95 %
order-statistic interval of the median, log axes. Resumable: rerun the same
command after an interruption and finished cells are read back from the results
file.

    python benchmarks/reproduce_2d.py --quick          # a few minutes
    python benchmarks/reproduce_2d.py                   # 10x10 .. 100x100, 8 seeds

Writes into --out (default results/): reproduce_2d.jsonl (one row per seed),
reproduce_2d_sized.jsonl (MFPT-Q and MFPT-DYNA again with plan_every by the size
rule `experiments.sized_plan_every`: max(100, S // 2) trials), and
reproduce_2d_summary.csv/json, reproduce_2d.png.

Every learner runs with XLA:CPU's small-while-loop limit raised
(`mfpt_jax.agents.fast_cpu_loops`: bitwise the same results, 1.5-3x faster loops,
for baselines and MFPT variants alike) unless --default-xla is given, and BLAS
runs single-threaded (set before NumPy/JAX load).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")

import jax  # noqa: E402

from mfpt_jax import experiments as ex  # noqa: E402
from mfpt_jax import plotting as pl  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402

SETUPS = {
    2: {
        "name": "reproduce_2d",
        "full": [10, 20, 30, 50, 70, 100],
        "quick": [6, 12],
        "label": "2D grids",
    },
    3: {
        "name": "reproduce_3d",
        "full": [5, 8, 10, 13, 16, 20],
        "quick": [4, 6],
        "label": "3D voxel grids",
    },
}


def write_summary(summary, path_csv, path_json, extra):
    keys = list(dict.fromkeys(k for s in summary for k in s))
    with open(path_csv, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(summary)
    with open(path_json, "w") as f:
        json.dump({"summary": summary, **extra}, f, indent=1)


def main(dim=2, argv=None):
    setup = SETUPS[dim]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes, 4 seeds")
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument(
        "--sides",
        type=lambda t: [int(x) for x in t.split(",")],
        help=f"grid sides (default {setup['full']}; quick {setup['quick']})",
    )
    p.add_argument("--seeds", type=int, help="seeds (default 8; quick 4)")
    p.add_argument("--density", type=float, default=0.2)
    p.add_argument("--algorithms", default=",".join(ex.paper.ALGORITHMS))
    p.add_argument("--timing-repeats", type=int, default=1)
    p.add_argument(
        "--ps-max-side",
        type=int,
        default=None,
        help="run prioritized sweeping only up to this side (it is the "
        "slowest learner per iteration)",
    )
    p.add_argument(
        "--max-side",
        default="",
        metavar="ALG=SIDE,...",
        help="leave an algorithm out above a side, e.g. mfpt_dyna=50 (the size-"
        "rule cells go by their own names, e.g. mfpt_dyna_sized=13)",
    )
    p.add_argument(
        "--no-sized",
        action="store_true",
        help="skip the MFPT variants with plan_every = experiments."
        "sized_plan_every(S) (written to <name>_sized.jsonl)",
    )
    p.add_argument(
        "--sized-only",
        action="store_true",
        help="run only the size-rule cells (the main cells are read, not run)",
    )
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's loop options at their defaults",
    )
    args = p.parse_args(argv)
    fast = False if args.default_xla else fast_cpu_loops()
    sides = args.sides or setup["quick" if args.quick else "full"]
    seeds = args.seeds or (4 if args.quick else 8)
    name = setup["name"] + ("_quick" if args.quick else "")
    os.makedirs(args.out, exist_ok=True)
    results = os.path.join(args.out, name + ".jsonl")
    max_side = {
        a: int(n) for a, n in (kv.split("=") for kv in args.max_side.split(",") if kv)
    }
    if args.ps_max_side is not None:
        max_side["prioritized_sweeping"] = args.ps_max_side
    t0 = time.perf_counter()
    if args.sized_only:  # read what the main sweep has finished, run nothing
        rows = ex.ResultsFile(results).load() if os.path.exists(results) else []
    else:
        rows = ex.scaling_sweep(
            sides,
            dim=dim,
            seeds=range(seeds),
            algorithms=args.algorithms.split(","),
            density=args.density,
            results=results,
            timing_repeats=args.timing_repeats,
            max_side=max_side,
        )
    if not args.no_sized:  # the MFPT variants again, plan_every by the size rule
        rows = rows + ex.scaling_sweep(
            sides,
            dim=dim,
            seeds=range(seeds),
            algorithms=args.algorithms.split(","),
            density=args.density,
            results=os.path.join(args.out, name + "_sized.jsonl"),
            timing_repeats=args.timing_repeats,
            max_side={
                a: max_side[ex.SIZED[a]] for a in ex.SIZED if ex.SIZED[a] in max_side
            },
            sized=True,
        )
    wall = time.perf_counter() - t0
    summary = ex.summarize(ex.rename_sized(rows))
    cross = ex.crossovers(summary, pairs=ex.paper.PAIRS + ex.SIZED_PAIRS)
    from mfpt_jax.cli import format_table

    print(format_table(summary, by=("algorithm", "num_states")))
    for var, c in cross.items():
        ratios = ", ".join(f"{n}: {r:.2f}" for n, r in c["ratios"])
        print(
            f"compute {var}/{c['baseline']} by states: {ratios}; slower from "
            f"{c['slower_from']} states on"
        )
    fig = pl.scaling_panels(
        summary,
        suptitle=f"{setup['label']}, "
        f"{int(args.density * 100)} % obstacles, {seeds} seeds",
    )
    png = pl.save(fig, os.path.join(args.out, name + ".png"))
    extra = {
        "command": " ".join([os.path.basename(sys.argv[0]), *(argv or sys.argv[1:])]),
        "wall_s_this_run": wall,
        "sides": sides,
        "seeds": seeds,
        "crossovers": cross,
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "cpu_count": os.cpu_count(),
        "fast_cpu_loops": fast,
        "machine": platform.platform(),
    }
    write_summary(
        summary,
        os.path.join(args.out, name + "_summary.csv"),
        os.path.join(args.out, name + "_summary.json"),
        extra,
    )
    print(
        f"wrote {results}, {png} and {name}_summary.csv/json in {args.out} "
        f"({wall:.0f} s)"
    )


if __name__ == "__main__":
    main(2)
