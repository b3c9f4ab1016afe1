"""Wall time of one sweep run locally and on a local Ray instance of 1 and 2 CPUs.

The sweep: `--cells` cells of the real learner on one small world (one shape, the
cells differ in the learning rate, a traced value), `--seeds` seeds each, in the
same process run by run:

  * local: `run_sweep` in this process, one cell after another;
  * ray-1, ray-2: `run_sweep(executor=RayExecutor())` on a fresh local Ray
    instance with 1 and 2 CPUs, one task a cell, one CPU a task.

Each is run twice on its instance, into fresh results files: cold (each process
that runs cells compiles the program once; two Ray workers compile it twice, in
parallel) and warm (the same sweep again; the workers, reused by Ray, compile
nothing). The warm speed-up from 1 to 2 CPUs is what a long sweep gets (compiles
are one per worker and shape, amortised over its cells); the cold one includes
them. Also measured: Ray's overhead per task (wall x CPUs minus the time spent
inside the tasks, per task), how busy Ray kept its CPUs (time inside tasks /
wall x CPUs), how much slower a task ran beside another than alone (on a loaded
machine the second CPU is partly not there), the round trip of an empty task,
which worker ran which task (its first task against its later ones: the compile
reuse), and the driver's append cost per row (the only serial step of a sweep on
N machines): `ResultsFile.append` of this sweep's real rows, one row and one
cell (S rows) a call, to a fresh file, and as timed inside the Ray sweeps.

First, the ceiling without Ray: the same cells split over 1 and 2 plain
processes started at once (warm walls; `--plain-only` runs just that), i.e. what
two CPUs of this machine give two independent jobs.

    python benchmarks/ray_sweep.py            # 8 cells of dyna_q on 16x16, 16 seeds
    python benchmarks/ray_sweep.py --quick    # smaller budget

Writes results/benchmarks/ray_sweep.json (with jax and ray versions, core count
and the load average before and after: on a shared machine the speed-up is
depressed by the other processes' load).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "ray_sweep.json"


def _cells(a):
    from mfpt_jax import experiments as ex

    world = ex.random_grid((a.side, a.side), map_seed=0)
    alphas = [round(0.1 + 0.4 * i / max(a.cells - 1, 1), 4) for i in range(a.cells)]
    return [
        c
        for alpha in alphas
        for c in ex.grid(
            [a.algorithm],
            [world],
            range(a.seeds),
            max_iterations=a.iterations,
            eval_every=a.eval_every,
            timing_repeats=0,
            agent={"alpha": alpha},
        )
    ]


def _sweep(cells, folder, name, executor=None):
    from mfpt_jax import experiments as ex

    path = Path(folder) / f"{name}.jsonl"
    t0 = time.perf_counter()
    rows = ex.run_sweep(cells, path, progress=False, executor=executor)
    wall = time.perf_counter() - t0
    assert len(rows) == sum(len(c.seeds) for c in cells), name
    return wall, rows


def _figures(rows):
    """What must not depend on where a cell ran."""
    return sorted(
        (r["key"], r["seed"], r["iterations_to_optimal"], r["trials"], r["backups"])
        for r in rows
    )


def _ray_run(cells, folder, n_cpus, ref):
    import ray

    from mfpt_jax.experiments.ray_sweep import RayExecutor, start_local

    t0 = time.perf_counter()
    start_local(num_cpus=n_cpus, object_store_memory=100 * 2**20)
    startup = time.perf_counter() - t0
    out = {"cpus": n_cpus, "startup_s": startup}
    try:
        for phase in ("cold", "warm"):
            run = RayExecutor()
            wall, rows = _sweep(cells, folder, f"ray{n_cpus}-{phase}", run)
            inside = sum(t["wall_s"] for t in run.tasks)
            out[phase] = {
                "wall_s": wall,
                "task_wall_s": [t["wall_s"] for t in run.tasks],
                "task_pids": [t["pid"] for t in run.tasks],
                "task_cores": [t.get("cores") for t in run.tasks],
                "task_devices": sorted({t["devices"] for t in run.tasks}),
                "overhead_per_task_s": (wall * n_cpus - inside) / len(run.tasks),
                # share of the wall x CPUs spent inside tasks: how busy Ray kept
                # its slots (what carries over to an idle machine)
                "slots_busy": inside / (wall * n_cpus),
                "append_per_row_s": run.append_s / max(run.appended_rows, 1),
                # all the driver's work between waits, per task: the serial part
                "driver_per_task_s": run.driver_s / len(run.tasks),
                "same_figures_as_local": _figures(rows) == ref,
            }
            print(
                f"ray-{n_cpus} {phase}: {wall:.1f} s, "
                f"{out[phase]['overhead_per_task_s']:.3f} s overhead/task, driver "
                f"{out[phase]['driver_per_task_s'] * 1e3:.1f} ms/task",
                flush=True,
            )

        @ray.remote(num_cpus=1)
        def nothing():
            return None

        ray.get([nothing.remote() for _ in range(8)])  # workers up
        n = 100
        t0 = time.perf_counter()
        ray.get([nothing.remote() for _ in range(n)])
        out["empty_task_s"] = (time.perf_counter() - t0) / n
    finally:
        ray.shutdown()
    return out


def _plain_processes(a, folder, n):
    """The ceiling without Ray: the cells split over n plain processes started at
    once (cells i, i + n, ...), each running its share cold and then warm; the
    warm wall is the slowest process's. What the CPUs give two independent jobs
    on this machine, with no Ray processes beside them."""
    import subprocess

    argv = [sys.executable, __file__, "--_share", str(n), "--_folder", str(folder)]
    argv += ["--cells", str(a.cells), "--seeds", str(a.seeds), "--side", str(a.side)]
    argv += ["--algorithm", a.algorithm, "--iterations", str(a.iterations)]
    argv += ["--eval-every", str(a.eval_every)]
    procs = [
        subprocess.Popen([*argv, "--_index", str(i)], stdout=subprocess.PIPE, text=True)
        for i in range(n)
    ]
    walls = [json.loads(pr.communicate()[0].strip().splitlines()[-1]) for pr in procs]
    return {"processes": n, "warm_wall_s": max(w["warm"] for w in walls), "each": walls}


def _share_main(a):
    cells = _cells(a)[a._index :: a._share]
    walls = {}
    for phase in ("cold", "warm"):
        name = f"plain{a._share}-{a._index}-{phase}"
        walls[phase] = _sweep(cells, a._folder, name)[0]
    print(json.dumps(walls), flush=True)


def _append_cost(rows, folder, reps):
    from mfpt_jax.experiments import ResultsFile

    seeds = max(sum(1 for r in rows if r["key"] == rows[0]["key"]), 1)
    out = {}
    for name, group in (("one_row", 1), ("one_cell", seeds)):
        store = ResultsFile(Path(folder) / f"append-{name}.jsonl")
        times = []
        for i in range(reps):
            batch = [
                {**rows[j % len(rows)], "seed": i * group + j} for j in range(group)
            ]
            t0 = time.perf_counter()
            store.append(batch)
            times.append(time.perf_counter() - t0)
        out[name] = {
            "rows_per_append": group,
            "median_append_s": statistics.median(times),
            "per_row_s": statistics.median(times) / group,
        }
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", type=int, default=8)
    p.add_argument("--seeds", type=int, default=16)
    p.add_argument("--side", type=int, default=16, help="grid side (default 16)")
    p.add_argument("--algorithm", default="dyna_q")
    p.add_argument("--iterations", type=int, default=40_000)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument(
        "--quick", action="store_true", help="12x12, 8 seeds, 5000 iterations"
    )
    p.add_argument("--out", default=str(OUT))
    p.add_argument(
        "--plain-only",
        action="store_true",
        help="only the ceiling without Ray (the cells over 1 and 2 plain processes)",
    )
    for hidden in ("--_share", "--_index"):  # one process of that ceiling
        p.add_argument(hidden, type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--_folder", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a._share is not None:
        return _share_main(a)
    if a.quick:
        a.side, a.seeds, a.iterations = 12, 8, 5_000
    if a.cells < 8:
        p.error("--cells must be at least 8")
    import jax
    import ray

    load_before = os.getloadavg()
    print(f"load average before: {load_before}", flush=True)
    cells = _cells(a)
    res = {
        "benchmark": "ray_sweep",
        "argv": sys.argv[1:],
        "config": vars(a),
        "jax_version": jax.__version__,
        "ray_version": ray.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "host": platform.node(),
        "load_before": load_before,
    }
    with tempfile.TemporaryDirectory() as folder:
        plain = {n: _plain_processes(a, folder, n) for n in (1, 2)}
        res["plain"] = plain
        res["plain_speedup_1_to_2"] = plain[1]["warm_wall_s"] / plain[2]["warm_wall_s"]
        print(
            f"plain processes, warm: 1: {plain[1]['warm_wall_s']:.1f} s, 2: "
            f"{plain[2]['warm_wall_s']:.1f} s ({res['plain_speedup_1_to_2']:.2f}x)",
            flush=True,
        )
        if a.plain_only:
            Path(a.out).write_text(json.dumps(res, indent=1, default=str) + "\n")
            return None
        local = {}
        for phase in ("cold", "warm"):
            wall, rows = _sweep(cells, folder, f"local-{phase}")
            local[phase] = {"wall_s": wall}
            print(f"local {phase}: {wall:.1f} s", flush=True)
        res["local"] = local
        ref = _figures(rows)
        res["ray"] = {n: _ray_run(cells, folder, n, ref) for n in (1, 2)}
        res["append"] = _append_cost(rows, folder, reps=50)
    res["load_after"] = os.getloadavg()
    r1, r2 = res["ray"][1], res["ray"][2]
    res["speedup_1_to_2_cpus"] = {
        ph: r1[ph]["wall_s"] / r2[ph]["wall_s"] for ph in ("cold", "warm")
    }
    res["ray1_over_local"] = {
        ph: r1[ph]["wall_s"] / local[ph]["wall_s"] for ph in ("cold", "warm")
    }
    # > 1 when the tasks ran slower side by side than alone: the CPUs were not
    # there (other processes' load), not a cost of Ray
    res["task_slowdown_2_vs_1_cpus"] = statistics.mean(
        r2["warm"]["task_wall_s"]
    ) / statistics.mean(r1["warm"]["task_wall_s"])
    per_row = res["append"]["one_cell"]["per_row_s"]
    res["driver_rows_per_s"] = 1 / per_row
    keys = (
        "speedup_1_to_2_cpus",
        "plain_speedup_1_to_2",
        "ray1_over_local",
        "task_slowdown_2_vs_1_cpus",
    )
    print(json.dumps({k: res[k] for k in keys}))
    print("slots busy (warm):", [res["ray"][n]["warm"]["slots_busy"] for n in (1, 2)])
    print(
        f"append: {per_row * 1e3:.2f} ms a row in cells of {a.seeds} "
        f"({res['append']['one_row']['per_row_s'] * 1e3:.2f} ms alone); "
        f"load average after: {res['load_after']}"
    )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=str) + "\n")
    print("wrote", out)


if __name__ == "__main__":
    main()
