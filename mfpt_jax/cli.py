"""The `mfpt-jax` command: demo, train, sweep, plot.

mfpt-jax demo                       # five algorithms, 8 seeds, table + figures
mfpt-jax train --size 20x20 --algorithm mfpt_q --seeds 4
mfpt-jax sweep --sizes 10x10,20x20 --seeds 8 --results results/sweep.jsonl
mfpt-jax plot results/sweep.jsonl --out results/plots
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ALGORITHMS = ("q_learning", "dyna_q", "prioritized_sweeping", "mfpt_q", "mfpt_dyna")

DESCRIPTION = """\
Goal-directed tabular RL guided by mean first passage times (MFPT), after
Debnath, Sukhatme and Liu, IROS 2018. An agent learns to reach the goal of a grid
world; MFPT-Q and MFPT-DYNA plan on their learned model in order of reachability
(MFPT), Q-learning, Dyna-Q and prioritized sweeping are the baselines.

Reported figures (per seed, medians with 95 % intervals across seeds):
  iterations  real transitions sampled until the greedy policy is optimal
  trials      episodes started until then
  compute     seconds of computation for those iterations (compile excluded)

Start with `mfpt-jax demo`; every subcommand has its own --help."""


def _size(text: str) -> tuple[int, ...]:
    try:
        dims = tuple(int(d) for d in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"size must look like 20x20 or 8x8x8, got {text!r}"
        ) from None
    if len(dims) not in (2, 3) or min(dims) < 2:
        raise argparse.ArgumentTypeError(
            f"size must have 2 or 3 dimensions of at least 2, got {text!r}"
        )
    return dims


def _sizes(text: str):
    return [_size(t) for t in text.split(",") if t.strip()]


def _algorithms(text: str):
    algs = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in algs if a not in ALGORITHMS]
    if bad or not algs:
        raise argparse.ArgumentTypeError(
            f"algorithms must be a comma list of {', '.join(ALGORITHMS)}; got {text!r}"
        )
    return algs


def _positive(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return v


# -- world and budget ----------------------------------------------------------


def _world_args(p, default_size=None, single=True):
    g = p.add_argument_group("world")
    if single:
        _single_world_args(g, default_size)
    g.add_argument(
        "--blocks",
        action="store_true",
        help="the built-in block world of the paper's Fig. 1 (2D) or two "
        "walls (3D) at that resolution, instead of random obstacles",
    )
    g.add_argument(
        "--density",
        type=float,
        default=0.2,
        help="obstacle probability of random grids (default 0.2)",
    )
    g.add_argument("--map-seed", type=int, default=0, help="seed of the random map")
    g.add_argument(
        "--slip",
        type=float,
        default=0.0,
        help="probability that a random action replaces the chosen one (default 0)",
    )
    g.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99)")


def _single_world_args(g, default_size):
    g.add_argument(
        "--map",
        metavar="FILE",
        help="ASCII map file: '#' obstacle, '.' "
        "free, 'S' start, 'G' goal (3D: layers separated by blank lines)",
    )
    g.add_argument(
        "--size",
        type=_size,
        default=default_size,
        metavar="RxC",
        help="random obstacle grid, e.g. 20x20 or 8x8x8 (layers x rows x "
        "cols)"
        + (f" (default {'x'.join(map(str, default_size))})" if default_size else ""),
    )


def _spec(args, size=None):
    from mfpt_jax import experiments as ex

    size = size or args.size
    common = {"slip": args.slip, "gamma": args.gamma}
    if getattr(args, "blocks", False):
        start = ex.WALLS_3D["start"] if len(size) == 3 else None
        return ex.box_world(size, start=start, **common)
    return ex.random_grid(size, args.density, args.map_seed, **common)


def default_budget(num_states: int, algorithm: str) -> tuple[int, int]:
    """(max_iterations, eval_every): see `experiments.paper.default_budget`."""
    from mfpt_jax.experiments.paper import default_budget as budget

    return budget(num_states, algorithm)


def _budget(args, num_states, algorithm):
    max_it, every = default_budget(num_states, algorithm)
    return (args.max_iterations or max_it, args.eval_every or every)


def _budget_args(p):
    g = p.add_argument_group("budget")
    g.add_argument(
        "--max-iterations",
        type=_positive,
        default=None,
        help="real transitions per run (default: grows with the number "
        "of states, see mfpt_jax.cli.default_budget)",
    )
    g.add_argument(
        "--eval-every",
        type=_positive,
        default=None,
        help="iterations between checks of the greedy policy "
        "(default max-iterations / 500)",
    )
    g.add_argument(
        "--timing-repeats",
        type=int,
        default=1,
        help="reruns per seed to time the compute (median; 0 skips)",
    )


# -- table ---------------------------------------------------------------------


def format_table(summary, by=("algorithm",)) -> str:
    """Plain-text table of medians [95 % interval] per group."""
    cols = [
        ("iterations", "iterations_to_optimal", "{:,.0f}"),
        ("trials", "trials", "{:,.0f}"),
        ("compute [s]", "compute_time_s", "{:.3g}"),
    ]
    head = [*by, "seeds", "converged", *(c[0] for c in cols)]
    body = []
    for s in summary:
        row = [str(s[b]) for b in by] + [str(s["n"]), f"{s['converged']:.0%}"]
        for _, m, fmt in cols:
            v = s.get(m)
            if v is None or v != v:
                row.append("-")
            else:
                row.append(
                    fmt.format(v)
                    + " ["
                    + fmt.format(s[m + "_lo"])
                    + ", "
                    + fmt.format(s[m + "_hi"])
                    + "]"
                )
        body.append(row)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    line = lambda r: "  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, body)])


# -- subcommands ---------------------------------------------------------------


def _write_summary(summary, path):
    import csv

    keys = list(dict.fromkeys(k for s in summary for k in s))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(summary)


def _plots(rows, out, title=""):
    """Writes the standard figures of a results file; returns their paths."""
    from mfpt_jax import experiments as ex
    from mfpt_jax import plotting as pl

    paths = []
    summary = ex.summarize(rows)
    sizes = sorted({s["num_states"] for s in summary})
    if len(sizes) > 1:
        paths.append(
            pl.save(
                pl.scaling_panels(summary, suptitle=title),
                os.path.join(out, "scaling.png"),
            )
        )
    largest = [s for s in summary if s["num_states"] == sizes[-1]]
    order = {a: i for i, a in enumerate(ALGORITHMS)}
    largest.sort(key=lambda s: order.get(s["algorithm"], 99))
    for metric, name in (
        ("iterations_to_optimal", "iterations.png"),
        ("trials", "trials.png"),
        ("compute_time_s", "compute.png"),
    ):
        if all(s.get(metric) == s.get(metric) for s in largest):  # no NaN
            paths.append(
                pl.save(
                    pl.bars(largest, metric, title=f"{title} ({sizes[-1]} states)"),
                    os.path.join(out, name),
                )
            )
    big = [r for r in rows if r["num_states"] == sizes[-1]]
    paths.append(pl.save(pl.curves(big), os.path.join(out, "curves.png")))
    return paths


def cmd_demo(args) -> int:
    from mfpt_jax import experiments as ex

    t0 = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    spec = ex.box_world(args.size, slip=args.slip)
    env = ex.make_env(spec)
    print(
        f"demo: {args.size}x{args.size} block world ({env.num_states} states, "
        f"{env.num_actions} actions), {len(args.algorithms)} algorithms x "
        f"{args.seeds} seeds -> {args.out}",
        flush=True,
    )
    cells = ex.grid(
        args.algorithms,
        [spec],
        range(args.seeds),
        max_iterations=lambda e, a: default_budget(env.num_states, a)[0],
        eval_every=lambda e, a: default_budget(env.num_states, a)[1],
    )
    results = os.path.join(args.out, "results.jsonl")
    rows = ex.run_sweep(cells, results, progress=not args.quiet)
    summary = ex.summarize(rows, by=("algorithm",))
    order = {a: i for i, a in enumerate(ALGORITHMS)}
    summary.sort(key=lambda s: order.get(s["algorithm"], 99))
    print()
    print(format_table(summary))
    _write_summary(summary, os.path.join(args.out, "summary.csv"))
    paths = _plots(rows, args.out, title=f"{args.size}x{args.size} block world")
    paths += _demo_maps(env, spec, rows, args.out)
    print("\nwrote", results, "and", ", ".join(paths))
    print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0


def _demo_maps(env, spec, rows, out):
    """Landscape and policy of one MFPT-Q agent after training."""
    import jax
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax import plotting as pl

    mdp = env.to_mdp(gamma=spec["gamma"])
    r = next((r for r in rows if r["algorithm"] == "mfpt_q"), rows[0])
    cfg = agents.AgentConfig(algorithm=r["algorithm"], **r["agent"])
    res = agents.train(
        jax.random.PRNGKey(r["seed"]),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=max(r["iterations_to_optimal"], 1),
        eval_every=None,
    )
    policy = np.asarray(jax.numpy.argmax(res.q, axis=-1))
    mu = np.asarray(mj.mfpt(mdp, policy, env.goal))
    path = ex.rollout(mdp, policy, env.start, seed=0, max_steps=10 * env.num_states)
    return [
        pl.save(
            pl.landscape(
                env,
                mu,
                title=f"MFPT of the learned greedy policy "
                f"({pl.NAMES.get(r['algorithm'])}, seed {r['seed']})",
            ),
            os.path.join(out, "landscape.png"),
        ),
        pl.save(
            pl.policy_arrows(
                env, policy, path, title="greedy policy and a sampled trajectory"
            ),
            os.path.join(out, "policy.png"),
        ),
    ]


def cmd_train(args) -> int:
    import jax
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax import agents
    from mfpt_jax import experiments as ex

    if args.map:
        with open(args.map) as f:
            env = mj.GridWorld.from_ascii(f.read(), slip=args.slip)
        spec_label = args.map
    else:
        spec = _spec(args)
        env = ex.make_env(spec)
        spec_label = ex.describe(spec)
    mdp = env.to_mdp(gamma=args.gamma)
    max_it, every = _budget(args, env.num_states, args.algorithm)
    cfg = agents.AgentConfig(algorithm=args.algorithm)
    keys = jax.numpy.stack(
        [jax.random.PRNGKey(s) for s in range(args.seed, args.seed + args.seeds)]
    )
    print(
        f"train: {args.algorithm} on {spec_label} ({env.num_states} states), "
        f"{args.seeds} seeds, up to {max_it:,} iterations",
        flush=True,
    )
    t0 = time.perf_counter()
    res = jax.block_until_ready(
        agents.train_batch(
            keys,
            mdp,
            cfg,
            start=env.start,
            target=env.goal,
            max_iterations=max_it,
            eval_every=every,
        )
    )
    wall = time.perf_counter() - t0
    out = []
    for i in range(args.seeds):
        row = {
            "seed": args.seed + i,
            "converged": bool(res.converged[i]),
            "iterations_to_optimal": int(res.iterations_to_optimal[i]),
            "trials": int(res.trials[i]),
            "backups": int(res.backups[i]),
        }
        out.append(row)
        print("  " + "  ".join(f"{k}={v}" for k, v in row.items()))
    its = np.array([r["iterations_to_optimal"] for r in out])
    print(
        f"median iterations to optimal {np.median(its):,.0f}; "
        f"{sum(r['converged'] for r in out)}/{args.seeds} converged; "
        f"wall {wall:.1f} s (compile and evaluation included)"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "env": spec_label,
                    "algorithm": args.algorithm,
                    "max_iterations": max_it,
                    "eval_every": every,
                    "devices": jax.device_count(),
                    "runs": out,
                },
                f,
                indent=1,
            )
        print("wrote", args.json)
    return 0


def cmd_sweep(args) -> int:
    from mfpt_jax import experiments as ex

    specs = [_spec(args, size) for size in args.sizes]
    cells = []
    for spec in specs:
        S = ex.make_env(spec).num_states
        cells += ex.grid(
            args.algorithms,
            [spec],
            range(args.seeds),
            max_iterations=lambda e, a, S=S: _budget(args, S, a)[0],
            eval_every=lambda e, a, S=S: _budget(args, S, a)[1],
            timing_repeats=args.timing_repeats,
        )
    print(
        f"sweep: {len(cells)} cells ({len(args.algorithms)} algorithms x "
        f"{len(specs)} worlds), {args.seeds} seeds each -> {args.results}",
        flush=True,
    )
    rows = ex.run_sweep(cells, args.results, progress=not args.quiet)
    summary = ex.summarize(rows)
    print()
    print(format_table(summary, by=("algorithm", "num_states")))
    return 0


def cmd_plot(args) -> int:
    from mfpt_jax import experiments as ex

    rows = ex.ResultsFile(args.results).load()
    if not rows:
        print(f"plot: no rows in {args.results}", file=sys.stderr)
        return 1
    os.makedirs(args.out, exist_ok=True)
    summary = ex.summarize(rows)
    _write_summary(summary, os.path.join(args.out, "summary.csv"))
    print(format_table(summary, by=("algorithm", "num_states")))
    paths = _plots(rows, args.out, title=args.title)
    print("wrote", ", ".join(paths), "and", os.path.join(args.out, "summary.csv"))
    return 0


# -- parser --------------------------------------------------------------------


def _devices_arg(p, default=None) -> None:
    what = (
        f"default {default}, the cores of this machine"
        if default
        else "default: JAX's devices as they are, one on a CPU"
    )
    p.add_argument(
        "--cpu-devices",
        type=_positive,
        default=default,
        metavar="N",
        help=f"split the seeds over N host CPU devices (N cores; {what}); "
        "results are the same for any N",
    )


def _use_cpu_devices(n) -> None:
    """Asks for n host CPU devices; JAX takes it only before its first
    computation (a command run from a live session keeps the devices it has)."""
    if n is None:
        return
    import warnings

    import jax

    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:
        if len(jax.devices("cpu")) != int(n):
            warnings.warn(
                f"--cpu-devices {n}: JAX has already started with "
                f"{len(jax.devices('cpu'))} CPU device(s); keeping those",
                RuntimeWarning,
                stacklevel=2,
            )


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(
        prog="mfpt-jax", description=DESCRIPTION, formatter_class=fmt
    )
    from mfpt_jax import __version__

    p.add_argument("--version", action="version", version=f"mfpt-jax {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    d = sub.add_parser(
        "demo",
        formatter_class=fmt,
        help="run the five algorithms on a small "
        "2D world and write a table, figures and the results file",
        description="Runs Q-learning, Dyna-Q, prioritized sweeping, MFPT-Q and "
        "MFPT-DYNA on the paper's kind of 2D block world (9 actions, step reward "
        "-1, goal reward 100, gamma 0.99) with 8 seeds, prints median iterations, "
        "trials and compute time per algorithm, and writes results.jsonl, "
        "summary.csv and PNG figures into --out. Rerunning resumes: finished "
        "runs are read back from results.jsonl.",
    )
    d.add_argument(
        "--out",
        default=os.path.join("results", "demo"),
        help="output folder (default ./results/demo)",
    )
    d.add_argument(
        "--size",
        type=_positive,
        default=12,
        help="cells per side of the block world (default 12)",
    )
    d.add_argument("--seeds", type=_positive, default=8, help="seeds (default 8)")
    d.add_argument(
        "--algorithms",
        type=_algorithms,
        default=list(ALGORITHMS),
        help="comma list (default all five)",
    )
    d.add_argument("--slip", type=float, default=0.0, help="slip probability")
    d.add_argument("--quiet", action="store_true", help="no progress line")
    _devices_arg(d, default=os.cpu_count() or 1)
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser(
        "train",
        formatter_class=fmt,
        help="train one algorithm on one world",
        description="Trains one algorithm on one world for several seeds (batched) "
        "and prints, per seed, whether and when the greedy policy became optimal.\n\n"
        "example: mfpt-jax train --size 20x20 --algorithm mfpt_q --seeds 4",
    )
    _world_args(t, default_size=(10, 10))
    t.add_argument("--algorithm", choices=ALGORITHMS, default="mfpt_q")
    t.add_argument("--seeds", type=_positive, default=1, help="number of seeds")
    t.add_argument("--seed", type=int, default=0, help="first seed")
    _budget_args(t)
    t.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    _devices_arg(t)
    t.set_defaults(func=cmd_train)

    s = sub.add_parser(
        "sweep",
        formatter_class=fmt,
        help="algorithms x world sizes x seeds into a resumable results file",
        description="Runs every (algorithm, world size) cell for all seeds and "
        "appends one JSON line per seed to --results as each cell finishes. "
        "Interrupt it at any time (Ctrl-C, kill -9) and run the same command "
        "again to resume: finished cells are skipped.\n\n"
        "example: mfpt-jax sweep --sizes 10x10,20x20,30x30 --seeds 8 "
        "--results results/sweep.jsonl\n"
        "then:    mfpt-jax plot results/sweep.jsonl --out results/plots",
    )
    _world_args(s, single=False)
    s.add_argument(
        "--sizes",
        type=_sizes,
        required=True,
        metavar="LIST",
        help="comma list of sizes, e.g. 10x10,20x20 or 5x5x5,10x10x10",
    )
    s.add_argument(
        "--algorithms",
        type=_algorithms,
        default=list(ALGORITHMS),
        help="comma list (default all five)",
    )
    s.add_argument("--seeds", type=_positive, default=8, help="seeds (default 8)")
    s.add_argument(
        "--results",
        default=os.path.join("results", "sweep.jsonl"),
        help="JSON-lines file (default results/sweep.jsonl)",
    )
    _budget_args(s)
    s.add_argument("--quiet", action="store_true", help="no progress line")
    _devices_arg(s)
    s.set_defaults(func=cmd_sweep)

    pl = sub.add_parser(
        "plot",
        formatter_class=fmt,
        help="figures and a summary table from a results file",
        description="Reads a results file written by `sweep` or `demo`, prints "
        "medians with 95 % intervals, and writes summary.csv and PNG figures: "
        "scaling.png (against the number of states, when there are several "
        "sizes), iterations/trials/compute bars at the largest size, curves.png.",
    )
    pl.add_argument("results", help="JSON-lines results file")
    pl.add_argument(
        "--out",
        default=os.path.join("results", "plots"),
        help="output folder (default results/plots)",
    )
    pl.add_argument("--title", default="", help="figure title")
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if getattr(args, "size", None) is None and args.command == "train" and not args.map:
        parser.error("train needs --map or --size")
    try:
        _use_cpu_devices(getattr(args, "cpu_devices", None))
        return args.func(args)
    except KeyboardInterrupt:
        print(
            "\ninterrupted: finished cells are saved; rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    except ValueError as e:
        print(f"mfpt-jax {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
