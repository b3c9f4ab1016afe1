"""Raw learner speed of this checkout, for before/after comparisons of the code.

Each algorithm (default AgentConfig otherwise) runs a fixed number of real
iterations on a random 2D grid (30 x 30, 20 % obstacles, map seed 0; 725 states)
with no evaluation (`eval_every=None`, `v_star` given so nothing stops early);
the second and later calls are timed (compile excluded) and the median of
`--repeats` is reported as iterations per second. Run it from two checkouts, one
after the other, on a quiet machine, and compare the JSON files:

    python benchmarks/speed_ab.py --out results/benchmarks/speed_new.json
    (cd ../old-checkout && PYTHONPATH=$PWD python ../this/benchmarks/speed_ab.py \\
        --out /tmp/speed_old.json)

XLA:CPU's small-while-loop option is on (`fast_cpu_loops`) unless --default-xla.
With --marginal, each algorithm is also timed at 10x its iterations and the rate
of the extra iterations, (10 n - n) / (t(10 n) - t(n)), is reported beside the
whole-call rate: the loop's own speed, free of the per-call costs.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ITERATIONS = {
    "q_learning": 2_000_000,
    "dyna_q": 200_000,
    "prioritized_sweeping": 100_000,
    "mfpt_q": 1_000_000,
    "mfpt_dyna": 200_000,
}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algorithms", default=",".join(ITERATIONS))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--default-xla", action="store_true")
    p.add_argument("--marginal", action="store_true", help="also time 10x the run")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if not a.default_xla:
        from mfpt_jax.agents import fast_cpu_loops

        fast_cpu_loops()
    import jax
    import numpy as np

    import mfpt_jax as mj
    from mfpt_jax import experiments as ex

    env, mdp = ex.make_mdp(ex.random_grid((a.side, a.side), 0.2, 0))
    v_star = mj.optimal_values(mdp) + 1.0  # never reached: no early stop
    rows = {}
    for alg in a.algorithms.split(","):
        n = ITERATIONS[alg]
        cfg = mj.AgentConfig(algorithm=alg)

        def run(seed, cfg=cfg, n=n):
            r = mj.train(
                jax.random.PRNGKey(seed),
                mdp,
                cfg,
                start=env.start,
                target=env.goal,
                max_iterations=n,
                eval_every=None,
                v_star=v_star,
            )
            return jax.block_until_ready(r.q)

        def timed(n):
            run(0, n=n)
            ts = []
            for i in range(a.repeats):
                t0 = time.perf_counter()
                run(i + 1, n=n)
                ts.append(time.perf_counter() - t0)
            return ts

        ts = timed(n)
        row = {"iterations": n, "seconds": ts, "per_s": n / float(np.median(ts))}
        line = f"{alg:>22}: {row['per_s']:>12,.0f} iterations/s"
        if a.marginal:
            row["seconds_10x"] = ts10 = timed(10 * n)
            extra = float(np.median(ts10)) - float(np.median(ts))
            row["marginal_per_s"] = 9 * n / extra
            line += f"   marginal {row['marginal_per_s']:>12,.0f} iterations/s"
        rows[alg] = row
        print(line, flush=True)
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
    except OSError:  # pragma: no cover - no git
        commit = None
    out = {
        "rows": rows,
        "commit": commit,
        "num_states": int(mdp.num_states),
        "jax": jax.__version__,
        "fast_cpu_loops": not a.default_xla,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
