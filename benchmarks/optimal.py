"""Optimal values: value iteration + exact evaluation of its greedy policy (the
previous `optimal_values`) against `solvers.optimal.optimal_values` (a proper
policy among the value-optimal actions, MFPT tie-break, exact evaluation).

Random 2D grids (20 % obstacles, map seed 0, gamma 0.99, float64). The first call
(compilation) is timed apart; then the median and spread of `--repeats` calls.
The largest difference between the two value vectors is reported too.

    python benchmarks/optimal.py                 # 100x100 and 316x316
    python benchmarks/optimal.py --sides 30,100 --repeats 3

Writes results/benchmarks/optimal.json and prints a table.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _timed(f, repeats):
    t = time.perf_counter()
    out = f().block_until_ready()
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f().block_until_ready()
        times.append(time.perf_counter() - t)
    return out, first, times


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sides", default="100,316")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax.solvers import optimal

    def previous(mdp):  # the former agents.optimal_values, verbatim
        sol = mj.value_iteration(mdp, tol=1e-10, max_sweeps=100_000)
        return mj.policy_evaluation(mdp, sol.policy)

    rows = []
    print(f"{'side':>5} {'states':>7} {'method':>9} {'first s':>8} {'median s':>9}")
    for side in (int(x) for x in a.sides.split(",")):
        env = mj.GridWorld.random((side, side), obstacle_density=0.2, seed=0)
        mdp = env.to_mdp(gamma=a.gamma)
        res = {}
        for name, f in (("previous", previous), ("optimal", optimal.optimal_values)):
            v, first, times = _timed(lambda f=f, m=mdp: f(m), a.repeats)
            res[name] = np.asarray(v)
            row = {
                "side": side,
                "states": int(mdp.num_states),
                "method": name,
                "first_s": first,
                "times_s": times,
                "median_s": float(np.median(times)),
            }
            rows.append(row)
            print(
                f"{side:>5} {row['states']:>7} {name:>9} {first:>8.2f} "
                f"{row['median_s']:>9.3f}",
                flush=True,
            )
        diff = float(np.max(np.abs(res["previous"] - res["optimal"])))
        rows[-1]["max_abs_diff_to_previous"] = diff
        print(f"      max |V_optimal - V_previous| = {diff:.3g}")
    out = Path(a.out or ROOT / "results" / "benchmarks" / "optimal.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "gamma": a.gamma,
        "repeats": a.repeats,
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "cores": os.cpu_count(),
        "load_average_end": os.getloadavg(),
    }
    out.write_text(json.dumps({"rows": rows, **meta}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
