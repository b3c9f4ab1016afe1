"""MFPT-VI against Jacobi value iteration in seconds, on the same model in the
same process.

`mj.mfpt_vi` (defaults: Gauss-Seidel sweeps in increasing hop-level order, each
level band one vectorised step) and `mj.value_iteration` (vectorised Jacobi) on
open grids (2D 100^2, 316^2, 1000^2 with slip 0 and 0.1; 3D 46^3 with slip 0.1),
gamma 0.99, tol 1e-6, float64, both from their default starts. Goal: mfpt_vi no
slower than value_iteration at every size, with fewer sweeps, and under 60 s at
10^6 states.

Every case runs in a fresh process (so its peak memory, ru_maxrss, is its own).
In it each solver is compiled by a warm-up call with a huge tol (the same
compiled loop: tol is traced; it stops after one sweep), then the two are timed
in turn `repeats` times (`block_until_ready`; median wall seconds reported, and
the process CPU seconds, which another job's load disturbs less). `max_dv` is
max |V_mfpt_vi - V_value_iteration|: both stop when one sweep changes V by
<= tol, so they agree to ~tol gamma / (1 - gamma), not to rounding.

    python benchmarks/vi_speed.py            # every case (~10 min on a quiet machine)
    python benchmarks/vi_speed.py --quick    # the 10^4..10^5 cases (~1 min)

JSON to --out (default results/benchmarks/vi_speed.json; --quick:
vi_speed_quick.json) with the jax version, XLA flags, cores and load average.
`benchmarks/perf.py` runs the same cases (`case`) for its goal-2 rows.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "vi_speed.json"
GAMMA, TOL = 0.99, 1e-6
# (dim, side, slip, repeats)
QUICK = [(2, 100, 0.0, 7), (2, 100, 0.1, 7), (2, 316, 0.0, 3), (2, 316, 0.1, 3)]
QUICK += [(3, 46, 0.1, 3)]
FULL = QUICK + [(2, 1000, 0.0, 1), (2, 1000, 0.1, 1)]
SOLVERS = ("value_iteration", "mfpt_vi")


def name_of(dim, side, slip):
    return f"{dim}d_{side}_slip{slip:g}"


def case(dim, side, slip, repeats):
    """Both solvers on one open grid, in this process: a dict per solver and
    the largest |V difference|."""
    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(ROOT))
    import numpy as np

    import mfpt_jax as mj

    free = np.ones((side,) * dim, bool)
    env = mj.GridWorld.from_array(free, (0,) * dim, (side - 1,) * dim, slip=slip)
    mdp = jax.block_until_ready(env.to_mdp(gamma=GAMMA))
    calls = {
        "value_iteration": lambda tol: mj.value_iteration(mdp, tol=tol),
        "mfpt_vi": lambda tol: mj.mfpt_vi(mdp, env.goal, tol=tol),
    }
    warm, wall, cpu, sols = {}, {n: [] for n in SOLVERS}, {n: [] for n in SOLVERS}, {}
    for name in SOLVERS:
        t = time.perf_counter()
        jax.block_until_ready(calls[name](1e30))  # compile + one sweep
        warm[name] = time.perf_counter() - t
    for _ in range(repeats):  # alternating, so that both see the same load
        for name in SOLVERS:
            t, c = time.perf_counter(), time.process_time()
            sols[name] = jax.block_until_ready(calls[name](TOL))
            wall[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - c)
    out, values = {}, {}
    for name in SOLVERS:
        sol = sols[name]
        values[name] = np.asarray(sol.values)
        out[name] = {
            "median_s": statistics.median(wall[name]),
            "seconds": sorted(wall[name]),
            "median_cpu_s": statistics.median(cpu[name]),
            "warmup_s": warm[name],
            "sweeps": int(sol.sweeps),
            "converged": bool(sol.converged),
        }
    dv = float(np.max(np.abs(values["mfpt_vi"] - values["value_iteration"])))
    return {
        "dim": dim,
        "side": side,
        "slip": slip,
        "states": env.num_states,
        "repeats": repeats,
        "solvers": out,
        "max_dv": dv,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def run_child(dim, side, slip, repeats, timeout, env=None):
    """`case` in a fresh interpreter; {"error": ...} if it fails."""
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "case.json")
        cmd = [sys.executable, __file__, "--child", out]
        cmd += [str(dim), str(side), str(slip), str(repeats)]
        try:
            proc = subprocess.run(
                cmd, capture_output=True, text=True, timeout=timeout, env=env
            )
        except subprocess.TimeoutExpired:
            return {"error": f"timeout after {timeout} s"}
        if proc.returncode:
            return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:300]}
        return json.loads(Path(out).read_text())


def fmt_case(r):
    if "error" in r:
        return f"{r.get('name', '?'):>16}  [{r['error']}]"
    vi, mv = r["solvers"]["value_iteration"], r["solvers"]["mfpt_vi"]
    ratio = mv["median_s"] / vi["median_s"]
    flag = "" if vi["converged"] and mv["converged"] else "  (not converged)"
    return (
        f"{r['name']:>16} {r['states']:>8} {vi['median_s']:>9.3f} {vi['sweeps']:>6} "
        f"{mv['median_s']:>9.3f} {mv['sweeps']:>6} {ratio:>7.2f} {r['max_dv']:>8.1e} "
        f"{r['peak_rss_mb']:>7.0f}{flag}"
    )


HEADER = (
    f"{'case':>16} {'S':>8} {'VI s':>9} {'sweeps':>6} {'MFPT-VI s':>9} "
    f"{'sweeps':>6} {'MV/VI':>7} {'max|dV|':>8} {'peak MB':>7}"
)


def meta(load0, t0, env):
    import jax

    return {
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None)
        or __import__("jaxlib").__version__,
        "device": str(jax.devices()[0]),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "xla_flags": (env or os.environ).get("XLA_FLAGS", ""),
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "seconds": time.perf_counter() - t0,
        "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
        "note": "shared 2-core machine: compare the two solvers within a case",
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="10^4..10^5 cases only")
    p.add_argument("--out", default=None)
    p.add_argument("--timeout", type=int, default=1800, help="seconds per case")
    p.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        out, dim, side, slip, repeats = a.child
        r = case(int(dim), int(side), float(slip), int(repeats))
        Path(out).write_text(json.dumps(r))
        return None
    t0, load0 = time.perf_counter(), os.getloadavg()
    rows = []
    print(HEADER, flush=True)
    for dim, side, slip, repeats in QUICK if a.quick else FULL:
        r = run_child(dim, side, slip, repeats, a.timeout)
        r["name"] = name_of(dim, side, slip)
        rows.append(r)
        print(fmt_case(r), flush=True)
    sys.path.insert(0, str(ROOT))
    m = meta(load0, t0, None)
    m["quick"] = a.quick
    default = OUT.with_name("vi_speed_quick.json") if a.quick else OUT
    out = Path(a.out or default)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": m, "cases": rows}, indent=1))
    print(
        f"\njax {m['jax']}, {m['cpus']} cores, load average {load0[0]:.1f} -> "
        f"{m['load_average_end'][0]:.1f}, {m['seconds']:.0f} s; written to {out}"
    )
    return rows


if __name__ == "__main__":
    main()
