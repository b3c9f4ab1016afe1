"""The flag groups of `mfpt-jax` (world, budget, processes) and the process setup
they ask for; `mfpt_jax.cli` assembles the parser from them."""

from __future__ import annotations

from mfpt_jax import _cliargs as _args

# -- world and budget ----------------------------------------------------------


def named_world_args(g, map_flag=False):
    """--movingai, --dyna-maze, --gym (and --map), at most one of them."""
    x = g.add_mutually_exclusive_group()
    if map_flag:
        x.add_argument(
            "--map",
            metavar="FILE",
            help="ASCII map file: '#' obstacle, '.' free, 'S' start, 'G' goal "
            "(3D: layers separated by blank lines)",
        )
    x.add_argument(
        "--movingai",
        type=_args.movingai,
        metavar="MAP[:SCEN[:I]]",
        help="Moving AI benchmark problem I (default 0) of SCEN (default "
        "MAP.scen): 8 moves, no corner cutting, octile costs, gamma 1 unless "
        "--gamma; the bundled arena.map works by name",
    )
    x.add_argument(
        "--dyna-maze",
        type=_args.positive,
        metavar="SCALE",
        help="Sutton & Barto's Dyna maze, each cell a SCALE x SCALE block "
        "(1: Example 8.1); gamma 0.95 unless --gamma",
    )
    x.add_argument(
        "--gym",
        metavar="ID",
        help="a Gymnasium toy-text env, e.g. FrozenLake-v1 (needs the gym extra: "
        "pip install 'mfpt-jax[gym]')",
    )


def gamma_arg(g):
    g.add_argument(
        "--gamma",
        type=float,
        default=None,
        help="discount (default: the world's: 0.95 for --dyna-maze, 1 for "
        "--movingai, else 0.99)",
    )


def world_args(p, default_size=None, single=True):
    g = p.add_argument_group("world")
    named_world_args(g, map_flag=single)
    if single:
        g.add_argument(
            "--size",
            type=_args.size,
            default=default_size,
            metavar="RxC",
            help="random obstacle grid, e.g. 20x20 or 8x8x8 (layers x rows x cols)"
            + (
                f" (default {'x'.join(map(str, default_size))})" if default_size else ""
            ),
        )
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
    gamma_arg(g)
    g.add_argument(
        "--dtype",
        choices=("float32", "float64"),
        default=None,
        help="float dtype of the model (default float32; float64 turns on JAX's "
        "x64 mode for this run)",
    )


def budget_args(p, timing_default=1):
    g = p.add_argument_group("budget")
    g.add_argument(
        "--max-iterations",
        type=_args.positive,
        default=None,
        help="real transitions per run (default: grows with the number "
        "of states, see mfpt_jax.cli.default_budget)",
    )
    g.add_argument(
        "--eval-every",
        type=_args.positive,
        default=None,
        help="iterations between checks of the greedy policy (default: the "
        "default budget / 1000, at least 50, see mfpt_jax.cli.default_budget)",
    )
    g.add_argument(
        "--timing-repeats",
        type=_args.nonnegative,
        default=timing_default,
        metavar="N",
        help="reruns per seed to time the compute, compile excluded (median; 0 "
        f"skips; default {timing_default})",
    )


def process_args(p, default=None) -> None:
    what = (
        f"default {default}, the cores of this machine"
        if default
        else "default: JAX's devices as they are, one on a CPU"
    )
    p.add_argument(
        "--cpu-devices",
        type=_args.positive,
        default=default,
        metavar="N",
        help=f"split the seeds over N host CPU devices (N cores; {what}); "
        "results are the same for any N",
    )
    p.add_argument(
        "--default-xla",
        action="store_true",
        help="leave XLA:CPU's small-while-loop limit at its default; without "
        "it the limit is raised (mfpt_jax.agents.fast_cpu_loops: the same "
        "results, 1.5-3x faster learner loops)",
    )


def use_fast_cpu_loops(args) -> None:
    """`agents.fast_cpu_loops()` for the commands that train, unless
    --default-xla; a no-op (no warning) once JAX's backend has started, as when
    `main` is called from a live session."""
    if not hasattr(args, "default_xla"):
        return
    args.fast_cpu_loops = False
    if not args.default_xla:
        import warnings

        from mfpt_jax import agents

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            args.fast_cpu_loops = agents.fast_cpu_loops()


def use_cpu_devices(n) -> None:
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
