"""Many seeds of one learner in one compiled program, over devices; timing.

`train_batch` runs one agent per key (`lax.map` of `learn.train_impl`, split
over JAX devices with `jax.shard_map`); `time_train` times the compiled loop
alone (the experiments' sweeps call it for their compute times).
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from mfpt_jax import _checks
from mfpt_jax.agents import progress as progress_lib
from mfpt_jax.agents.config import AgentConfig
from mfpt_jax.agents.learn import TrainResult, compiled_train, prepare, train_impl
from mfpt_jax.mdp import TabularMDP


@functools.partial(
    jax.jit,
    static_argnames=("spec", "eval_every", "n_curve", "vmap_size", "mesh", "progress"),
)
def _train_batch(
    keys,
    run,
    max_iterations,
    *,
    spec,
    eval_every,
    n_curve,
    vmap_size,
    mesh=None,
    progress=False,
):
    def local(keys, run, max_iterations):
        one = functools.partial(
            train_impl,
            run=run,
            max_iterations=max_iterations,
            spec=spec,
            eval_every=eval_every,
            n_curve=n_curve,
        )
        batch_size = vmap_size if vmap_size > 1 else None
        if not progress:  # the program without callbacks
            return lax.map(one, keys, batch_size=batch_size)
        # Each seed reports its points as run i, its row in the padded batch.
        if mesh is None:
            first = 0
        else:  # keys is this device's share of the seeds
            first = lax.axis_index(mesh.axis_names[0]) * keys.shape[0]
        ids = first + jnp.arange(keys.shape[0], dtype=jnp.int32)
        return lax.map(
            lambda ki: one(ki[0], progress=True, run_id=ki[1]),
            (keys, ids),
            batch_size=batch_size,
        )

    if mesh is None:
        return local(keys, run, max_iterations)
    # Each device runs its contiguous share of the seeds one after another; the
    # world and hyperparameters are replicated. No collectives: seeds are
    # independent, so the program per device is the one-device program.
    seeds = P(mesh.axis_names[0])
    return jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(seeds, P(), P()),
        out_specs=seeds,
        check_vma=False,
    )(keys, run, max_iterations)


def _seed_mesh(devices, batch: int):
    """A 1-D mesh over the devices that share `batch` seeds, or None for one."""
    if devices is None:
        devices = jax.devices()
    elif isinstance(devices, jax.Device):
        devices = [devices]
    else:
        try:
            devices = list(devices)
        except TypeError:
            raise TypeError(
                f"devices must be None or a sequence of jax.Device, got {devices!r}"
            ) from None
        if not devices or not all(isinstance(d, jax.Device) for d in devices):
            raise TypeError(
                "devices must be None or a non-empty sequence of jax.Device, "
                f"got {devices!r}"
            )
    devices = devices[: max(batch, 1)]
    if len(devices) <= 1:
        return None
    return Mesh(np.asarray(devices), ("seeds",))


def _batch_size(keys) -> int:
    k = keys if isinstance(keys, jax.Array) else jnp.asarray(keys)
    typed = jnp.issubdtype(k.dtype, jax.dtypes.prng_key)
    if k.ndim != (1 if typed else 2) or k.shape[0] < 1:
        raise ValueError(
            "keys must be a non-empty batch of jax.random keys ([B] typed or "
            f"[B, 2] legacy), got shape {k.shape} dtype {k.dtype}"
        )
    return k.shape[0]


def _run_batch(
    keys,
    run,
    max_iterations,
    *,
    spec,
    eval_every,
    n_curve,
    vmap_size,
    mesh,
    progress=False,
):
    """`_train_batch` over `mesh` (from `_seed_mesh`): the batch is padded (with
    copies of the first key) to a multiple of the device count and the padding
    dropped again."""
    keys = jnp.asarray(keys)
    B = keys.shape[0]
    pad = 0 if mesh is None else (-B) % mesh.size
    if pad:
        keys = jnp.concatenate([keys, jnp.repeat(keys[:1], pad, axis=0)])
    out = _train_batch(
        keys,
        run,
        max_iterations,
        spec=spec,
        eval_every=eval_every,
        n_curve=n_curve,
        vmap_size=vmap_size,
        mesh=mesh,
        progress=progress,
    )
    return jax.tree_util.tree_map(lambda x: x[:B], out) if pad else out


def train_batch(
    keys,
    mdp: TabularMDP,
    cfg: AgentConfig,
    *,
    start=None,
    target=None,
    max_iterations: int = 1_000_000,
    eval_every: int | None = 1000,
    v_star=None,
    vmap_size: int = 1,
    devices=None,
    progress: bool = False,
) -> TrainResult:
    """Runs one agent per key; row i equals `train(keys[i], ...)`.

    The seeds run inside one compiled program, split over `devices` (default:
    every device of `jax.devices()`) with `jax.shard_map`: each device runs its
    contiguous share of the seeds, so more devices mean more seeds per second
    with no code change. On a CPU, JAX shows one device unless told otherwise;
    to use N cores, run `jax.config.update("jax_num_cpu_devices", N)` (or set
    `XLA_FLAGS=--xla_force_host_platform_device_count=N`) before the first JAX
    computation. Results are bitwise the same on any number of devices.

    On each device, `vmap_size` seeds advance together as one vectorised loop
    (`lax.map(..., batch_size=vmap_size)`); the default, 1, runs them one after
    the other, which is the fastest layout on XLA CPU (benchmarks/learners.py
    measures both), and keeps every seed's planning branches real branches
    (under vmap a seed-dependent `lax.cond` runs both sides for every seed).

    Args:
      keys: [B] jax.random keys (or [B, 2] legacy keys).
      vmap_size: seeds advanced together, >= 1.
      devices: sequence of `jax.Device` to split the seeds over (at most B are
        used), or None for all of `jax.devices()`.
      progress: one tqdm bar for all seeds (B x max_iterations iterations),
        as for `train`.
      Others: as for `train`.

    Returns:
      A `TrainResult` whose fields have a leading [B] axis (sharded over the
      devices when there are several).
    """
    vmap_size = _checks.positive_int(vmap_size, "vmap_size")
    progress = progress_lib.flag(progress)
    B = _batch_size(keys)
    mesh = _seed_mesh(devices, B)  # checked before any tracing
    spec, run, eval_every, n_curve = prepare(
        mdp, cfg, start, target, max_iterations, eval_every, v_star
    )
    with progress_lib.shown(B, max_iterations, progress):
        out = _run_batch(
            keys,
            run,
            max_iterations,
            spec=spec,
            eval_every=eval_every,
            n_curve=n_curve,
            vmap_size=vmap_size,
            mesh=mesh,
            progress=progress,
        )
        return jax.block_until_ready(out) if progress else out


def time_train(
    key,
    mdp: TabularMDP,
    cfg: AgentConfig,
    *,
    iterations: int,
    start=None,
    target=None,
    repeats: int = 3,
    vmap_size: int = 1,
    devices=None,
) -> float:
    """Median wall-clock seconds of `train(..., eval_every=None,
    max_iterations=iterations)`: the compiled loop only.

    The run is prepared once (validation, world arrays), compiled by a one-
    iteration warm-up (`max_iterations` is a traced bound, so the timed calls
    reuse that program), then timed `repeats` times. `key` may be a batch of
    keys: then `train_batch` is timed (with `vmap_size` and `devices`).
    """
    repeats = _checks.positive_int(repeats, "repeats")
    iterations = _checks.positive_int(iterations, "iterations")
    vmap_size = _checks.positive_int(vmap_size, "vmap_size")
    key_arr = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    typed = jnp.issubdtype(key_arr.dtype, jax.dtypes.prng_key)
    batched = key_arr.ndim == (1 if typed else 2)
    v0 = jnp.zeros(mdp.num_states, mdp.dtype)  # unused without evaluation
    spec, prepared, _, n_curve = prepare(mdp, cfg, start, target, 1, None, v0)
    if batched:
        mesh = _seed_mesh(devices, _batch_size(key_arr))

        def run(n):
            return _run_batch(
                key_arr,
                prepared,
                n,
                spec=spec,
                eval_every=None,
                n_curve=n_curve,
                vmap_size=vmap_size,
                mesh=mesh,
            )
    else:

        def run(n):
            return compiled_train(
                key_arr, prepared, n, spec=spec, eval_every=None, n_curve=n_curve
            )

    jax.block_until_ready(run(1))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(iterations))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


__all__ = ["time_train", "train_batch"]
