"""The subcommands of `mfpt-jax` (see `mfpt_jax.cli`, which parses the flags)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time

from mfpt_jax import _cli_report as _report
from mfpt_jax import _cliargs as _args
from mfpt_jax._cliargs import ALGORITHMS, UsageError, make_world, named_spec, spec_of
from mfpt_jax.experiments import tables


def default_budget(num_states: int, algorithm: str) -> tuple[int, int]:
    """(max_iterations, eval_every): see `experiments.paper.default_budget`."""
    from mfpt_jax.experiments.paper import default_budget as budget

    return budget(num_states, algorithm)


def _budget(args, num_states, algorithm):
    max_it, every = default_budget(num_states, algorithm)
    return (args.max_iterations or max_it, args.eval_every or every)


def _budget_functions(args, num_states):
    """(max_iterations, eval_every) of a world of `num_states`, as functions of
    (env spec, algorithm) for `experiments.grid`."""
    return (
        lambda env, algorithm: _budget(args, num_states, algorithm)[0],
        lambda env, algorithm: _budget(args, num_states, algorithm)[1],
    )


def _use_dtype(args) -> None:
    """--dtype float64 turns on x64 before JAX computes anything."""
    if getattr(args, "dtype", None) == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)


def cmd_demo(args) -> int:
    from mfpt_jax import experiments as ex
    from mfpt_jax.envs.grid import GridWorld

    t0 = time.perf_counter()
    _args.output_dir(args.out, "--out")
    os.makedirs(args.out, exist_ok=True)
    spec = named_spec(args)
    if spec is None:
        gamma = 0.99 if args.gamma is None else args.gamma
        spec = ex.box_world(args.size, slip=args.slip, gamma=gamma)
        label = f"{args.size}x{args.size} block world"
    else:
        label = ex.describe(spec)
    env = make_world(spec)
    print(
        f"demo: {label} ({env.num_states} states, "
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
    print(_report.format_table(summary))
    _report.write_text(os.path.join(args.out, "summary.csv"), tables.csv_text(summary))
    paths = _report.plots(rows, args.out, title=label)
    if isinstance(env, GridWorld):  # a grid: maps of the learned policy
        paths += _report.demo_maps(env, spec, rows, args.out)
    print("\nwrote", results, "and", ", ".join(paths))
    print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0


def cmd_train(args) -> int:
    import jax
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax import agents
    from mfpt_jax import experiments as ex

    to_stdout = args.json == "-"
    if args.json and not to_stdout:
        _args.output_file(args.json, "--json")
    if args.map:
        _args.input_file(args.map, "--map")
    cfg = _args.agent_config(args.algorithm, _args.agent_overrides(args))
    say = (lambda *a: print(*a, file=sys.stderr, flush=True)) if to_stdout else print
    _use_dtype(args)
    if args.map:
        with open(args.map) as f:
            env = mj.GridWorld.from_ascii(f.read(), slip=args.slip)
        spec_label = args.map
        gamma = 0.99 if args.gamma is None else args.gamma
        mdp = env.to_mdp(gamma=gamma, dtype=args.dtype)
    else:
        spec = spec_of(args)
        env, mdp = make_world(spec, mdp=True, dtype=args.dtype)
        spec_label = ex.describe(spec)
    max_it, every = _budget(args, env.num_states, args.algorithm)
    seeds = range(args.seed, args.seed + args.seeds)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    say(
        f"train: {args.algorithm} on {spec_label} ({env.num_states} states), "
        f"{args.seeds} seeds, up to {max_it:,} iterations"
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
            progress=args.progress,
        )
    )
    wall = time.perf_counter() - t0
    out = []
    for i, s in enumerate(seeds):
        its_i = int(res.iterations_to_optimal[i])
        row: dict[str, int | float] = {
            "seed": s,
            "converged": bool(res.converged[i]),
            "iterations_to_optimal": its_i,
            "trials": int(res.trials[i]),
            "backups": int(res.backups[i]),
        }
        if args.timing_repeats:
            row["compute_time_s"] = agents.time_train(
                keys[i],
                mdp,
                cfg,
                iterations=max(its_i, 1),
                start=env.start,
                target=env.goal,
                repeats=args.timing_repeats,
            )
        out.append(row)
        say("  " + "  ".join(f"{k}={v}" for k, v in row.items()))
    its = np.array([r["iterations_to_optimal"] for r in out])
    say(
        f"median iterations to optimal {np.median(its):,.0f}; "
        f"{sum(r['converged'] for r in out)}/{args.seeds} converged; "
        f"wall {wall:.1f} s (compile and evaluation included)"
    )
    if args.json:
        record = {
            "env": spec_label,
            "algorithm": args.algorithm,
            "agent_config": {
                f.name: v if isinstance(v, int | float | str | bool) else repr(v)
                for f in dataclasses.fields(cfg)
                for v in [getattr(cfg, f.name)]
            },
            "max_iterations": max_it,
            "eval_every": every,
            "timing_repeats": args.timing_repeats,
            "dtype": str(mdp.dtype),
            "devices": jax.device_count(),
            "fast_cpu_loops": getattr(args, "fast_cpu_loops", False),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "mfpt_jax_version": mj.__version__,
            "jax_version": jax.__version__,
            "runs": out,
        }
        if to_stdout:
            json.dump(record, sys.stdout, indent=1)
            print()
        else:
            with open(args.json, "w") as f:
                json.dump(record, f, indent=1)
            say("wrote", args.json)
    return 0


def _sweep_cells(args):
    """(cells, results path, copy of the sweep file or None)."""
    from mfpt_jax import experiments as ex

    agent = _args.agent_overrides(args)
    if args.config:
        from mfpt_jax.experiments import sweepfile

        _args.input_file(args.config, "--config")
        given = [f for f in ("movingai", "dyna_maze", "gym") if getattr(args, f)]
        if given or args.sizes:
            flag = "--" + (given[0].replace("_", "-") if given else "sizes")
            raise UsageError(f"{flag}: --config names its own worlds; drop {flag}")
        sf = sweepfile.load(
            args.config, budget=lambda S, a: _budget(args, S, a), agent=agent
        )
        results = next(
            r
            for r in (args.results, sf.results, os.path.join("results", "sweep.jsonl"))
            if r is not None
        )
        return sf.cells, results, sf
    named = named_spec(args)
    if named is None and not args.sizes:
        raise UsageError(
            "sweep needs --sizes, --config, --movingai, --dyna-maze or --gym"
        )
    if named is not None and args.sizes:
        raise UsageError("give --sizes or a named world (--movingai, ...), not both")
    for a in args.algorithms:
        _args.agent_config(a, agent)
    cells = []
    for spec in (
        [named] if named is not None else [spec_of(args, s) for s in args.sizes]
    ):
        max_iterations, eval_every = _budget_functions(
            args, make_world(spec).num_states
        )
        cells += ex.grid(
            args.algorithms,
            [spec],
            range(args.seeds),
            max_iterations=max_iterations,
            eval_every=eval_every,
            agent=agent,
            timing_repeats=args.timing_repeats,
            dtype=args.dtype,
        )
    if args.results is None:
        return cells, os.path.join("results", "sweep.jsonl"), None
    return cells, args.results, None


def cmd_sweep(args) -> int:
    import hashlib

    from mfpt_jax import _cli_ray
    from mfpt_jax import experiments as ex

    _use_dtype(args)
    executor = _cli_ray.from_cli_args(args)  # usage errors before any compute
    cells, results, sf = _sweep_cells(args)
    if args.dtype is not None:
        cells = [dataclasses.replace(c, dtype=args.dtype) for c in cells]
    if any(c.dtype == "float64" for c in cells):  # a sweep file may ask for it
        import jax

        jax.config.update("jax_enable_x64", True)
    _args.output_file(results, "--results", make_parents=True)
    if sf is not None:  # the sweep file goes next to the results
        os.makedirs(os.path.dirname(os.path.abspath(results)), exist_ok=True)
        digest = hashlib.sha256(sf.text).hexdigest()[:8]
        copy = f"{results}.sweep-{digest}.toml"
        shutil.copyfile(args.config, copy)
    n_worlds = len({json.dumps(c.env, sort_keys=True) for c in cells})
    print(
        f"sweep: {len(cells)} cells ({n_worlds} worlds), "
        f"{len(cells[0].seeds)} seeds each -> {results}"
        + (f" (sweep file copied to {copy})" if sf is not None else ""),
        flush=True,
    )
    status = 0
    try:
        rows = ex.run_sweep(cells, results, progress=not args.quiet, executor=executor)
    except _cli_ray.SweepError as e:  # reported on stderr; the others are stored
        rows, status = e.rows, 1
    print()
    print(_report.format_table(ex.summarize(rows), by=("algorithm", "num_states")))
    return status


def _load_rows(path):
    from mfpt_jax import experiments as ex

    _args.input_file(path, "results")
    return ex.ResultsFile(path).load()


def cmd_plot(args) -> int:
    from mfpt_jax import experiments as ex

    _args.output_dir(args.out, "--out")
    rows = _load_rows(args.results)
    if not rows:
        print(f"plot: no rows in {args.results}", file=sys.stderr)
        return 1
    os.makedirs(args.out, exist_ok=True)
    summary = ex.summarize(rows)
    _report.write_text(os.path.join(args.out, "summary.csv"), tables.csv_text(summary))
    print(_report.format_table(summary, by=("algorithm", "num_states")))
    paths = _report.plots(rows, args.out, title=args.title)
    print("wrote", ", ".join(paths), "and", os.path.join(args.out, "summary.csv"))
    return 0


def cmd_summary(args) -> int:
    from mfpt_jax import experiments as ex

    rows = _load_rows(args.results)
    if not rows:
        print(f"summary: no rows in {args.results}", file=sys.stderr)
        return 1
    by = tuple(b.strip() for b in args.by.split(",") if b.strip())
    if not by:
        raise UsageError(f"--by must name at least one field, got {args.by!r}")
    summary = ex.summarize(rows, by=by)
    print(tables.render(summary, args.format, by))
    return 0
