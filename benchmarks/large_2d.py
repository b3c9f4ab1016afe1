"""MFPT-Q against Q-learning on 2D grids past what a full sweep can afford.

At 10^4-10^5 states Q-learning needs 10^9-10^10 iterations to its optimal policy
(it grows like S^1.4-1.9: 9.4 M at 725 states, 33 M at 1974), more than a run can
count in int32 and hours of compute per seed. So this script asks the question of
issue 6, goal 4 directly: run MFPT-Q (plan_every by the size rule,
`experiments.sized_plan_every`) to its optimal policy and time it; then give
Q-learning `--budget-factor` times that compute (converted to iterations at its
measured update rate, compile excluded) and evaluate its greedy policy there.
If Q-learning is not optimal with that budget, its compute to optimal is larger
than MFPT-Q's by at least that factor. Same world (random 2D grid, 20 %
obstacles, map seed 0), default protocol otherwise, per seed.

    python benchmarks/large_2d.py                    # sides 100, 200, 316; 3 seeds
    python benchmarks/large_2d.py --sides 100 --seeds 2

Writes results/benchmarks/large_2d.jsonl (one row per side and seed, appended as
each finishes; a rerun skips finished rows) and prints a table.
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
OUT = ROOT / "results" / "benchmarks" / "large_2d.jsonl"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sides", default="100,200,316")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--budget-factor", type=float, default=3.0)
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--default-xla", action="store_true")
    a = p.parse_args(argv)
    from mfpt_jax.agents import fast_cpu_loops

    fast = False if a.default_xla else fast_cpu_loops()
    import jax
    import numpy as np

    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax.experiments.sweep import time_train

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done.add((r["side"], r["seed"], r["budget_factor"]))
    for side in (int(x) for x in a.sides.split(",")):
        env, mdp = ex.make_mdp(ex.random_grid((side, side), 0.2, 0))
        S = mdp.num_states
        v_star = agents.optimal_values(mdp)
        cap, every = ex.default_budget(S, "mfpt_q")
        mcfg = agents.AgentConfig(algorithm="mfpt_q", plan_every=ex.sized_plan_every(S))
        qcfg = agents.AgentConfig(algorithm="q_learning")
        kw = dict(start=env.start, target=env.goal)
        for seed in range(a.seeds):
            if (side, seed, a.budget_factor) in done:
                continue
            key = jax.random.PRNGKey(seed)
            t0 = time.perf_counter()
            m = agents.train(
                key,
                mdp,
                mcfg,
                max_iterations=cap,
                eval_every=every,
                v_star=v_star,
                **kw,
            )
            m_it = int(m.iterations_to_optimal)
            m_s = time_train(key, mdp, mcfg, iterations=max(m_it, 1), **kw)
            # Q-learning's update rate on this world, then its compute budget.
            probe = 2_000_000
            q_rate = probe / time_train(key, mdp, qcfg, iterations=probe, **kw)
            q_budget = int(min(a.budget_factor * m_s * q_rate, 2_000_000_000))
            q = agents.train(
                key,
                mdp,
                qcfg,
                max_iterations=q_budget,
                eval_every=max(q_budget // 20, 1000),
                v_star=v_star,
                **kw,
            )
            gap = np.asarray(q.curve_gap)
            gap = gap[np.isfinite(gap)]
            row = {
                "side": side,
                "num_states": int(S),
                "seed": seed,
                "budget_factor": a.budget_factor,
                "mfpt_q_plan_every": mcfg.plan_every,
                "mfpt_q_converged": bool(m.converged),
                "mfpt_q_iterations": m_it,
                "mfpt_q_compute_s": m_s,
                "q_updates_per_s": q_rate,
                "q_budget_iterations": q_budget,
                "q_converged_within_budget": bool(q.converged),
                "q_iterations_to_optimal": int(q.iterations_to_optimal)
                if bool(q.converged)
                else None,
                "q_gap_at_budget": float(gap[-1]) if gap.size else None,
                "tol": qcfg.tol,
                "fast_cpu_loops": fast,
                "jax": jax.__version__,
                "wall_s": time.perf_counter() - t0,
            }
            with open(out, "a") as f:
                f.write(json.dumps(row) + "\n")
            print(
                f"{side}x{side} ({S} states) seed {seed}: MFPT-Q optimal after "
                f"{m_it:,} iterations, {m_s:.2f} s compute; Q-learning with "
                f"{a.budget_factor:g}x that compute ({q_budget:,} iterations): "
                + (
                    f"optimal at {int(q.iterations_to_optimal):,}"
                    if bool(q.converged)
                    else f"not optimal (gap {row['q_gap_at_budget']:.3g} > tol)"
                )
                + f"  [{row['wall_s']:.0f} s]",
                flush=True,
            )


if __name__ == "__main__":
    main()
