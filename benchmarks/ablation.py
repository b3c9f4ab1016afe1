"""Does the MFPT *ordering* matter? The ablation the paper lacks.

MFPT-Q and MFPT-DYNA plan by Gauss-Seidel sweeps of the learned model in
increasing-MFPT order. This script reruns them with the same plans in other
orders (`AgentConfig.plan_order`): "index" (state index), "random" (a fresh
permutation each plan) and "reverse" (decreasing MFPT), under both plan_every
rules (the authors' 100 trials and the size rule max(100, S // 2)), with Q-learning
and Dyna-Q as the no-planning baselines, on random 2D grids (20 % obstacles) and
3D voxel grids, 8 seeds each. Median iterations to optimal (real samples) and
compute seconds, with the 95 % order-statistic interval of the median.

If the ordering is what accelerates learning, "mfpt" needs clearly fewer samples
than "index", "random" and "reverse"; if most of the gain comes from planning
full sweeps on the learned model at all, all orders land far below the
baselines and close to one another.

    python benchmarks/ablation.py --quick     # 2D 8x8, 12x12, 3 seeds (minutes)
    python benchmarks/ablation.py             # 2D 10..50, 3D 5..10, 8 seeds

Resumable: rerun the same command and finished cells are read back from
<out>/ablation.jsonl. Writes ablation_summary.json and ablation.png.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

from mfpt_jax import experiments as ex  # noqa: E402
from mfpt_jax.agents import fast_cpu_loops  # noqa: E402

ORDERS = ("mfpt", "index", "random", "reverse")
ALL_ORDERS = ORDERS + ("levels",)  # "levels": the hop-level order (--orders)
VARIANTS = ("mfpt_q", "mfpt_dyna")
BASELINES = {"mfpt_q": "q_learning", "mfpt_dyna": "dyna_q"}
FULL = {2: [10, 20, 30, 50], 3: [5, 8, 10]}
QUICK = {2: [8, 12], 3: []}


def label(row) -> str:
    """algorithm/order/rule of a row (baselines keep their name)."""
    alg = row["algorithm"]
    if alg not in VARIANTS:
        return alg
    agent = row.get("agent") or {}
    rule = "S/2" if "plan_every" in agent else "100"
    return f"{alg}/{agent.get('plan_order', 'mfpt')}/{rule}"


def cells_for(dim, sides, seeds, max_side, baselines, timing_repeats, orders=ORDERS):
    cells = []
    for n in sides:
        spec = ex.random_grid((n,) * dim, 0.2, 0)
        S = ex.make_env(spec).num_states

        def budget(_e, a, S=S):
            return ex.paper.default_budget(S, a)

        for alg in VARIANTS:
            if n > max_side.get(alg, n):
                continue
            # The size rule equals the authors' 100 trials below 200 states.
            rules = ("100", "S/2") if ex.sized_plan_every(S) != 100 else ("100",)
            for rule in rules:
                for order in orders:
                    agent = {"plan_order": order}
                    if rule == "S/2":
                        agent["plan_every"] = ex.sized_plan_every(S)
                    cells += ex.grid(
                        [alg],
                        [spec],
                        seeds,
                        max_iterations=lambda e, a, b=budget: b(e, a)[0],
                        eval_every=lambda e, a, b=budget: b(e, a)[1],
                        agent=agent,
                        timing_repeats=timing_repeats,
                    )
            base = BASELINES[alg]
            if baselines and n <= max_side.get(base, n):
                cells += ex.grid(
                    [base],
                    [spec],
                    seeds,
                    max_iterations=lambda e, a, b=budget: b(e, a)[0],
                    eval_every=lambda e, a, b=budget: b(e, a)[1],
                    timing_repeats=timing_repeats,
                )
    return cells


def table(summary) -> str:
    sizes = sorted({(s["dim"], s["num_states"]) for s in summary})
    head = " | ".join(f"{d}D {n}" for d, n in sizes)
    lines = [f"| cell | {head} |", "|---|" + "---:|" * len(sizes)]
    for name in sorted({s["label"] for s in summary}):
        by = {(s["dim"], s["num_states"]): s for s in summary if s["label"] == name}
        vals = []
        for k in sizes:
            s = by.get(k)
            if s is None:
                vals.append("—")
                continue
            it = s["iterations_to_optimal"]
            conv = s["converged"]
            mark = "" if conv == 1 else f" ({conv:.0%} conv.)"
            lo, hi = s["iterations_to_optimal_lo"], s["iterations_to_optimal_hi"]
            vals.append(f"{it / 1e3:,.1f} k [{lo / 1e3:,.1f}-{hi / 1e3:,.1f}]{mark}")
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def figure(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = sorted({s["dim"] for s in summary}) or [2]
    fig, axes = plt.subplots(len(dims), 2, figsize=(10, 3.5 * len(dims)), squeeze=False)
    for i, dim in enumerate(dims):
        for j, alg in enumerate(VARIANTS):
            ax = axes[i, j]
            rows = [s for s in summary if s["dim"] == dim]
            names = [f"{alg}/{o}/{r}" for r in ("100", "S/2") for o in ALL_ORDERS]
            for name in names + [BASELINES[alg]]:
                pts = sorted(
                    (s["num_states"], s["iterations_to_optimal"])
                    for s in rows
                    if s["label"] == name
                )
                if not pts:
                    continue
                style = "-" if name.endswith("/100") else "--"
                if name == BASELINES[alg]:
                    style = ":"
                xs, ys = zip(*pts, strict=True)
                ax.plot(xs, ys, style, marker="o", ms=3, label=name.split("/", 1)[-1])
            ax.set(
                xscale="log",
                yscale="log",
                xlabel="states",
                ylabel="iterations to optimal",
                title=f"{alg}, {dim}D",
            )
            if ax.lines:
                ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default="results")
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--sides-2d", type=lambda t: [int(x) for x in t.split(",") if x])
    p.add_argument("--sides-3d", type=lambda t: [int(x) for x in t.split(",") if x])
    p.add_argument(
        "--max-side",
        default="mfpt_dyna=30,dyna_q=30",
        metavar="ALG=SIDE,...",
        help="2D: leave an algorithm out above a side",
    )
    p.add_argument(
        "--max-side-3d", default="mfpt_dyna=8,dyna_q=8", help="the same in 3D"
    )
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument(
        "--orders",
        default=",".join(ORDERS),
        help=f"plan orders, a subset of {','.join(ALL_ORDERS)}",
    )
    p.add_argument("--timing-repeats", type=int, default=1)
    p.add_argument(
        "--report",
        action="store_true",
        help="only summarise the cells already in the results file (run nothing)",
    )
    args = p.parse_args(argv)
    fast = fast_cpu_loops()
    seeds = range(args.seeds or (3 if args.quick else 8))
    orders = tuple(o for o in args.orders.split(",") if o)
    for o in orders:
        if o not in ALL_ORDERS:
            p.error(f"--orders: {o!r} is not one of {','.join(ALL_ORDERS)}")
    plan = QUICK if args.quick else FULL
    sides = {
        2: plan[2] if args.sides_2d is None else args.sides_2d,
        3: plan[3] if args.sides_3d is None else args.sides_3d,
    }

    def parse(t):
        return {a: int(n) for a, n in (kv.split("=") for kv in t.split(",") if kv)}

    max_side = {2: parse(args.max_side), 3: parse(args.max_side_3d)}
    os.makedirs(args.out, exist_ok=True)
    name = "ablation" + ("_quick" if args.quick else "")
    results = os.path.join(args.out, name + ".jsonl")
    t0 = time.perf_counter()
    rows = []
    for dim in (2, 3):
        if not sides[dim]:
            continue
        cells = cells_for(
            dim,
            sides[dim],
            seeds,
            max_side[dim],
            not args.no_baselines,
            args.timing_repeats,
            orders,
        )
        if args.report:
            wanted = {c.key for c in cells}
            have = ex.ResultsFile(results).load() if os.path.exists(results) else []
            got = [r for r in have if r.get("key") in wanted]
        else:
            got = ex.run_sweep(cells, results)
        rows += [dict(r, label=label(r), dim=dim) for r in got]
    wall = time.perf_counter() - t0
    summary = ex.summarize(rows, by=("dim", "num_states", "label"))
    print(table(summary))
    figure(summary, os.path.join(args.out, name + ".png"))
    with open(os.path.join(args.out, name + "_summary.json"), "w") as f:
        json.dump(
            {
                "summary": summary,
                "command": " ".join(["ablation.py", *(argv or sys.argv[1:])]),
                "wall_s_this_run": wall,
                "seeds": len(seeds),
                "jax": jax.__version__,
                "cpu_count": os.cpu_count(),
                "load_average": os.getloadavg(),
                "fast_cpu_loops": fast,
                "machine": platform.platform(),
            },
            f,
            indent=1,
        )
    print(f"wall {wall:.0f} s; results in {results}")


if __name__ == "__main__":
    main()
