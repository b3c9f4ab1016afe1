"""The `--ray` flags of `mfpt-jax sweep` (see `mfpt_jax.experiments.ray_sweep`).

Parsing them imports nothing of Ray; `from_cli_args` checks that Ray is installed
(a usage error naming the `[ray]` extra if not) before any compute.
"""

from __future__ import annotations

import argparse

from mfpt_jax import _cliargs as _args
from mfpt_jax.experiments._ray_support import EXTRA, check_address
from mfpt_jax.experiments.ray_sweep import RayExecutor, SweepError

__all__ = ["SweepError", "add_cli_args", "from_cli_args"]


def _address_arg(text):
    try:
        return check_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _gpus_arg(text):
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return v


def add_cli_args(parser) -> None:
    """The `--ray` flags of `mfpt-jax sweep` (no ray import)."""
    g = parser.add_argument_group(f"Ray cluster ({EXTRA})")
    g.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        type=_address_arg,
        metavar="ADDRESS",
        help="run the cells as Ray tasks, each with --cpu-devices CPUs (default "
        "1); no ADDRESS: a Ray instance on this machine (loopback only); 'auto': "
        "the cluster of `ray start`; host:port: that head node",
    )
    g.add_argument(
        "--ray-cpus",
        type=_args.positive,
        metavar="N",
        help="CPUs of the local Ray instance (default all cores; --ray only)",
    )
    g.add_argument(
        "--ray-seeds-per-task",
        type=_args.positive,
        metavar="K",
        help="split each cell's seeds into tasks of K (default: one task a cell)",
    )
    g.add_argument(
        "--ray-gpus",
        type=_gpus_arg,
        default=0.0,
        metavar="G",
        help="GPUs each task asks for (default 0)",
    )
    g.add_argument(
        "--ray-retries",
        type=_args.nonnegative,
        default=3,
        metavar="N",
        help="reruns of a task whose worker died (default 3)",
    )


def from_cli_args(args):
    """The `RayExecutor` of parsed `--ray` flags, or None without `--ray`.
    Raises UsageError for flags that do not fit or a missing ray."""
    address = getattr(args, "ray", None)
    if address is None:
        extra = [
            f
            for f, v in (
                ("--ray-cpus", args.ray_cpus),
                ("--ray-seeds-per-task", args.ray_seeds_per_task),
            )
            if v is not None
        ]
        if extra:
            raise _args.UsageError(f"{', '.join(extra)} need(s) --ray")
        return None
    if address and args.ray_cpus is not None:
        raise _args.UsageError(
            "--ray-cpus is for a local instance: give --ray no ADDRESS"
        )
    try:
        return RayExecutor(
            address=address or None,
            num_cpus=args.ray_cpus,
            cpus_per_task=getattr(args, "cpu_devices", None) or 1,
            gpus_per_task=args.ray_gpus,
            seeds_per_task=args.ray_seeds_per_task,
            max_retries=args.ray_retries,
        )
    except ImportError as e:
        raise _args.UsageError(f"--ray needs Ray: {EXTRA}") from e
