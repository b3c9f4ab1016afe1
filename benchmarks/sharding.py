"""Seeds per second on 1 and on N JAX devices (issue 6, goals 3 and 5).

`train_batch` splits its seeds over every JAX device (`jax.shard_map`); on a CPU,
`jax.config.update("jax_num_cpu_devices", N)` makes N host devices, one per core.
Each device count runs in its own process (the count is fixed when JAX starts),
on the same world, seeds and iterations: one seed alone, then a batch of B seeds.
Reported: updates per second of the compiled loop (compile excluded, median of
repeats), the batch's updates/s per seed-update against one seed's, and the
batch's speed-up over the same batch on one device. Results are bitwise the same
on any device count (tests/test_sharding.py).

    python benchmarks/sharding.py                 # 30x30 grid, 8 seeds, 1 and 2 devices
    python benchmarks/sharding.py --quick

Writes results/benchmarks/sharding.json. XLA:CPU's loop limit is raised
(`fast_cpu_loops`) in every child unless --default-xla is given.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "sharding.json"


def child(a) -> dict:
    if not a.default_xla:
        from mfpt_jax.agents import fast_cpu_loops

        fast_cpu_loops()
    import jax

    jax.config.update("jax_num_cpu_devices", a.devices)
    import jax.numpy as jnp

    import mfpt_jax as mj
    from mfpt_jax import agents

    assert jax.device_count() == a.devices, jax.devices()
    env = mj.GridWorld.random((a.side, a.side), 0.2, seed=0)
    mdp = env.to_mdp(gamma=0.99)
    out = {"devices": a.devices, "states": mdp.num_states, "by_algorithm": {}}
    for alg in a.algorithms.split(","):
        cfg = agents.AgentConfig(algorithm=alg)
        n = a.iterations if alg == "q_learning" else a.iterations // 20
        keys = jnp.stack([jax.random.PRNGKey(s) for s in range(a.batch)])
        kw = dict(iterations=n, target=env.goal, repeats=a.repeats)
        t1 = agents.time_train(keys[0], mdp, cfg, **kw)
        tb = agents.time_train(keys, mdp, cfg, **kw)
        out["by_algorithm"][alg] = {
            "iterations": n,
            "single_s": t1,
            "batch_s": tb,
            "single_updates_per_s": n / t1,
            "batch_updates_per_s": a.batch * n / tb,
        }
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer iterations")
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--batch", type=int, default=8, help="seeds per batch")
    p.add_argument("--max-devices", type=int, default=os.cpu_count() or 1)
    p.add_argument("--algorithms", default="q_learning,mfpt_q")
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--default-xla", action="store_true")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--devices", type=int, help=argparse.SUPPRESS)  # child
    a = p.parse_args(argv)
    if a.iterations is None:
        a.iterations = 2_000_000 if a.quick else 8_000_000
    if a.devices:
        print(json.dumps(child(a)))
        return
    counts = sorted({1, max(1, a.max_devices)})
    load0 = os.getloadavg()
    runs = []
    for d in counts:
        cmd = [sys.executable, __file__, "--devices", str(d)]
        cmd += ["--side", str(a.side), "--batch", str(a.batch)]
        cmd += ["--algorithms", a.algorithms, "--iterations", str(a.iterations)]
        cmd += ["--repeats", str(a.repeats)] + (
            ["--default-xla"] if a.default_xla else []
        )
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            sys.exit(proc.stderr[-3000:])
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        r["wall_s"] = time.perf_counter() - t
        runs.append(r)
    base = runs[0]["by_algorithm"]
    print(
        f"{'algorithm':12} {'devices':>7} {'1 seed M/s':>10} {'batch M/s':>10} "
        f"{'batch/1 seed':>12} {'vs 1 device':>11}"
    )
    for r in runs:
        for alg, m in r["by_algorithm"].items():
            m["batch_over_single"] = (
                m["batch_updates_per_s"] / m["single_updates_per_s"]
            )
            m["speedup_vs_one_device"] = (
                m["batch_updates_per_s"] / base[alg]["batch_updates_per_s"]
            )
            print(
                f"{alg:12} {r['devices']:>7} {m['single_updates_per_s'] / 1e6:10.3f} "
                f"{m['batch_updates_per_s'] / 1e6:10.3f} "
                f"{m['batch_over_single']:12.2f} "
                f"{m['speedup_vs_one_device']:11.2f}"
            )
    import jax

    meta = {
        "command": " ".join(
            ["python", "benchmarks/sharding.py", *(argv or sys.argv[1:])]
        ),
        "side": a.side,
        "batch": a.batch,
        "jax": jax.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "fast_cpu_loops": not a.default_xla,
    }
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"runs": runs, **meta}, f, indent=1)
    print(
        f"load average {load0[0]:.1f} -> {meta['load_average_end'][0]:.1f}; "
        f"wrote {a.out}"
    )


if __name__ == "__main__":
    main()
