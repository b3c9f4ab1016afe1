"""The `mfpt-jax` command: demo, train, sweep, plot, summary.

mfpt-jax demo                       # five algorithms, 8 seeds, table + figures
mfpt-jax train --size 20x20 --algorithm mfpt_q --seeds 4 --plan-every 400
mfpt-jax sweep --sizes 10x10,20x20 --seeds 8 --results results/sweep.jsonl
mfpt-jax sweep --config sweep.toml  # worlds x algorithms x configs x seeds
mfpt-jax sweep --sizes 30x30 --ray auto  # cells as tasks on a Ray cluster
mfpt-jax plot results/sweep.jsonl --out results/plots
mfpt-jax summary results/sweep.jsonl --format markdown

Usage errors (bad flags, output paths that cannot be written, input files that
are missing) are found before any compute and reported in one line, exit status 2.
demo, train and sweep first raise XLA:CPU's small-while-loop limit
(`mfpt_jax.agents.fast_cpu_loops`: the same results, faster loops); --default-xla
leaves it.
"""

from __future__ import annotations

import argparse
import os
import sys

from mfpt_jax import _cli_flags as _flags
from mfpt_jax import _cli_ray
from mfpt_jax import _cliargs as _args
from mfpt_jax._cli_commands import (
    cmd_demo,
    cmd_plot,
    cmd_summary,
    cmd_sweep,
    cmd_train,
    default_budget,
)
from mfpt_jax._cli_report import format_table
from mfpt_jax._cliargs import ALGORITHMS, UsageError
from mfpt_jax.experiments import tables

__all__ = ["build_parser", "default_budget", "format_table", "main", "UsageError"]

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


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = _args.Parser(prog="mfpt-jax", description=DESCRIPTION, formatter_class=fmt)
    from mfpt_jax import __version__

    p.add_argument("--version", action="version", version=f"mfpt-jax {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_args.Parser)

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
        type=_args.positive,
        default=12,
        help="cells per side of the block world (default 12)",
    )
    d.add_argument("--seeds", type=_args.positive, default=8, help="seeds (default 8)")
    d.add_argument(
        "--algorithms",
        type=_args.algorithms,
        default=list(ALGORITHMS),
        help="comma list (default all five)",
    )
    d.add_argument("--slip", type=float, default=0.0, help="slip probability")
    w = d.add_argument_group("world (default: the block world of --size)")
    _flags.named_world_args(w)
    _flags.gamma_arg(w)
    d.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    _flags.process_args(d, default=os.cpu_count() or 1)
    d.set_defaults(func=cmd_demo)

    t = sub.add_parser(
        "train",
        formatter_class=fmt,
        help="train one algorithm on one world",
        description="Trains one algorithm on one world for several seeds (batched) "
        "and prints, per seed, whether and when the greedy policy became optimal "
        "(and, with --timing-repeats N, its compute time).\n\n"
        "example: mfpt-jax train --size 20x20 --algorithm mfpt_q --seeds 4\n"
        "         mfpt-jax train --size 10x10 --plan-every 400 --json -",
    )
    _flags.world_args(t, default_size=(10, 10))
    t.add_argument("--algorithm", choices=ALGORITHMS, default="mfpt_q")
    t.add_argument("--seeds", type=_args.positive, default=1, help="number of seeds")
    t.add_argument("--seed", type=_args.nonnegative, default=0, help="first seed")
    _flags.budget_args(t, timing_default=0)
    t.add_argument(
        "--json",
        metavar="FILE",
        help="also write the results as JSON ('-': to stdout, the report then "
        "goes to stderr)",
    )
    t.add_argument(
        "--progress",
        action="store_true",
        help="a progress bar (stderr) of the iterations of all seeds, advanced "
        "at each evaluation point; the results are the same",
    )
    _flags.process_args(t)
    _args.add_agent_flags(t)
    t.set_defaults(func=cmd_train)

    s = sub.add_parser(
        "sweep",
        formatter_class=fmt,
        help="algorithms x world sizes x seeds into a resumable results file",
        description="Runs every (algorithm, world size) cell for all seeds and "
        "appends one JSON line per seed to --results as each cell finishes. "
        "Interrupt it at any time (Ctrl-C, kill -9) and run the same command "
        "again to resume: finished cells are skipped. Several sweeps may run on "
        "one results file at once: they split the cells between them.\n\n"
        "example: mfpt-jax sweep --sizes 10x10,20x20,30x30 --seeds 8 "
        "--results results/sweep.jsonl\n"
        "         mfpt-jax sweep --config sweep.toml   (worlds x algorithms x "
        "configs x seeds; see mfpt_jax.experiments.sweepfile)\n"
        "then:    mfpt-jax plot results/sweep.jsonl --out results/plots",
    )
    _flags.world_args(s, single=False)
    s.add_argument(
        "--sizes",
        type=_args.sizes,
        default=None,
        metavar="LIST",
        help="comma list of sizes, e.g. 10x10,20x20 or 5x5x5,10x10x10",
    )
    s.add_argument(
        "--config",
        metavar="FILE",
        help="TOML sweep file (worlds, algorithms, configs, seeds) instead of "
        "--sizes/--algorithms/--seeds; copied next to the results",
    )
    s.add_argument(
        "--algorithms",
        type=_args.algorithms,
        default=list(ALGORITHMS),
        help="comma list (default all five)",
    )
    s.add_argument("--seeds", type=_args.positive, default=8, help="seeds (default 8)")
    s.add_argument(
        "--results",
        default=None,
        help="JSON-lines file (default: the sweep file's 'results', else "
        "results/sweep.jsonl)",
    )
    _flags.budget_args(s)
    s.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    _flags.process_args(s)
    _cli_ray.add_cli_args(s)
    _args.add_agent_flags(s)
    s.set_defaults(func=cmd_sweep)

    pl = sub.add_parser(
        "plot",
        formatter_class=fmt,
        help="figures and a summary table from a results file",
        description="Reads a results file written by `sweep` or `demo` (read "
        "only: it may lie on a read-only disk), prints medians with 95 % "
        "intervals, and writes summary.csv and PNG figures: scaling.png (against "
        "the number of states, when there are several sizes), "
        "iterations/trials/compute bars at the largest size, curves.png.",
    )
    pl.add_argument("results", help="JSON-lines results file")
    pl.add_argument(
        "--out",
        default=os.path.join("results", "plots"),
        help="output folder (default results/plots)",
    )
    pl.add_argument("--title", default="", help="figure title")
    pl.set_defaults(func=cmd_plot)

    sm = sub.add_parser(
        "summary",
        formatter_class=fmt,
        help="the summary table of a results file as text, Markdown, LaTeX or CSV",
        description="Prints medians with 95 % intervals per group of a results "
        "file (read only) to stdout.\n\n"
        "example: mfpt-jax summary results/sweep.jsonl --format markdown",
    )
    sm.add_argument("results", help="JSON-lines results file")
    sm.add_argument(
        "--format", choices=tables.FORMATS, default="text", help="(default text)"
    )
    sm.add_argument(
        "--by",
        default="algorithm,num_states",
        help="comma list of row fields to group by (default algorithm,num_states)",
    )
    sm.set_defaults(func=cmd_summary)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _flags.use_fast_cpu_loops(args)  # before any JAX computation
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if getattr(args, "size", None) is None and args.command == "train" and not args.map:
        parser.error("train needs --map or --size")
    try:
        _flags.use_cpu_devices(getattr(args, "cpu_devices", None))
        return args.func(args)
    except KeyboardInterrupt:
        print(
            "\ninterrupted: finished cells are saved; rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    except ValueError as e:  # usage errors and bad input files
        print(f"mfpt-jax {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"mfpt-jax {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 1


def _one_line(e) -> str:
    return " ".join(str(e).split())


if __name__ == "__main__":
    sys.exit(main())
