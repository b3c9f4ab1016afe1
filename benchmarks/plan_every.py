"""How often to plan: MFPT-Q and MFPT-DYNA against `plan_every`, one world.

The default protocol (episodic trials from random cells, 50 % random actions,
alpha 0.1, gamma 0.99) on a random 2D grid (20 % obstacles, map seed 0), 8
seeds, `plan_every` in trials; median iterations to the optimal policy and
compute seconds (exactly that many iterations re-timed without evaluation).
This is the measurement behind `experiments.sized_plan_every`.

    python benchmarks/plan_every.py        # 30x30, plan_every 20,100,400,1600
    python benchmarks/plan_every.py --side 20 --values 50,100,200

Writes results/benchmarks/plan_every_<side>.json and prints a table.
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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--side", type=int, default=30)
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--values", default="20,100,400,1600", help="plan_every values")
    p.add_argument("--algorithms", default="mfpt_q,mfpt_dyna")
    p.add_argument("--sampling", default="episodic", choices=["episodic", "uniform"])
    p.add_argument("--default-xla", action="store_true")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    from mfpt_jax.agents import fast_cpu_loops

    fast = False if a.default_xla else fast_cpu_loops()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax.experiments.sweep import time_train

    env, mdp = ex.make_mdp(ex.random_grid((a.side, a.side), 0.2, 0))
    S = mdp.num_states
    v_star = agents.optimal_values(mdp)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(a.seeds)])
    kw = dict(start=env.start, target=env.goal)
    t0 = time.perf_counter()
    rows = []
    print(f"{a.side}x{a.side} ({S} states), {a.seeds} seeds, {a.sampling} sampling")
    print(f"{'algorithm':10} {'plan_every':>10} {'iterations':>11} {'compute s':>10}")
    for alg in a.algorithms.split(","):
        cap, every = ex.default_budget(S, alg)
        for pe in (int(x) for x in a.values.split(",")):
            cfg = agents.AgentConfig(algorithm=alg, plan_every=pe, sampling=a.sampling)
            r = agents.train_batch(
                keys,
                mdp,
                cfg,
                max_iterations=cap,
                eval_every=every,
                v_star=v_star,
                **kw,
            )
            its = np.asarray(r.iterations_to_optimal)
            secs = [
                time_train(keys[i], mdp, cfg, iterations=max(int(its[i]), 1), **kw)
                for i in range(a.seeds)
            ]
            row = {
                "algorithm": alg,
                "plan_every": pe,
                "iterations": its.tolist(),
                "converged": np.asarray(r.converged).tolist(),
                "compute_s": secs,
                "median_iterations": float(np.median(its)),
                "median_compute_s": float(np.median(secs)),
            }
            rows.append(row)
            print(
                f"{alg:10} {pe:>10} {row['median_iterations']:>11,.0f} "
                f"{row['median_compute_s']:>10.3f}",
                flush=True,
            )
    out = Path(a.out or ROOT / "results" / "benchmarks" / f"plan_every_{a.side}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "side": a.side,
        "states": int(S),
        "seeds": a.seeds,
        "sampling": a.sampling,
        "fast_cpu_loops": fast,
        "jax": jax.__version__,
        "wall_s": time.perf_counter() - t0,
        "load_average_end": os.getloadavg(),
    }
    out.write_text(json.dumps({"rows": rows, **meta}, indent=1))
    print(f"wrote {out} ({meta['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
