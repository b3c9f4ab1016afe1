"""MFPT-Q against Q-learning on 2D grids past what a full sweep can afford.

At 10^4-10^5 states Q-learning needs 10^8-10^10 iterations to its optimal policy
(it grows like S^1.4-1.9: 9.4 M at 725 states, 33 M at 1974, ~600 M at 32,006).
Per world and seed: MFPT-Q (plan_every by the size rule,
`experiments.sized_plan_every`, in each `--plan-orders` order) runs to its
optimal policy and is timed (compute: the compiled loop rerun for exactly that
many iterations, compile and evaluation excluded). Then Q-learning either runs
to its own optimal policy (`--q-to-optimal`, at most `--q-max` iterations, timed
the same way) or gets `--budget-factor` times MFPT-Q's compute (converted to
iterations at its measured update rate) and its greedy policy is evaluated
there: if it is not optimal, its compute to optimal is larger than MFPT-Q's by
at least that factor. Same world (random grid, 20 % obstacles, map seed 0),
default protocol otherwise. Also reported: compute per real transition of each.

    python benchmarks/large_2d.py                    # sides 100, 200, 316; 3 seeds
    python benchmarks/large_2d.py --sides 200 --seeds 1 --plan-orders levels \
        --q-to-optimal                               # 32k states, ~15 min
    python benchmarks/large_2d.py --sides 316 --seeds 1 --plan-orders levels \
        --q-to-optimal --q-max 2000000000            # 10^5 states (hours)
    python benchmarks/large_2d.py --dim 3 --sides 40 --seeds 1 \
        --plan-orders levels --q-to-optimal          # 3D, ~40k voxels
    python benchmarks/large_2d.py --sides 200 --plan-orders levels,mfpt \
        --per-transition 3000000      # only compute per transition, ~3 min

Writes results/benchmarks/large_2d.jsonl (one row per world, seed and order,
appended as each finishes; a rerun skips finished rows; `--per-transition`:
large_2d_per_transition.jsonl) and prints a table.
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
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--plan-orders", default="mfpt", help="e.g. levels,mfpt")
    p.add_argument("--q-to-optimal", action="store_true")
    p.add_argument("--q-max", type=int, default=1_500_000_000)
    p.add_argument("--q-eval-every", type=int, default=20_000_000)
    p.add_argument(
        "--per-transition",
        type=int,
        default=0,
        metavar="N",
        help="only time N iterations of Q-learning, MFPT-Q (each order) and "
        "Q-learning again, plans included (no run to optimal)",
    )
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--default-xla", action="store_true")
    a = p.parse_args(argv)
    from mfpt_jax.agents import fast_cpu_loops

    fast = False if a.default_xla else fast_cpu_loops()
    import jax

    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax.experiments.sweep import time_train

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done.add(_row_key(r))
    orders = [x for x in a.plan_orders.split(",") if x]
    if a.per_transition:
        return _per_transition(a, orders, out, fast)
    q_mode = "optimal" if a.q_to_optimal else f"budget x{a.budget_factor:g}"
    for side in (int(x) for x in a.sides.split(",")):
        shape = (side,) * a.dim
        env, mdp = ex.make_mdp(ex.random_grid(shape, 0.2, 0))
        S = mdp.num_states
        v_star = agents.optimal_values(mdp)
        cap, every = ex.default_budget(S, "mfpt_q")
        qcfg = agents.AgentConfig(algorithm="q_learning")
        kw = dict(start=env.start, target=env.goal)
        for seed in range(a.seeds):
            key = jax.random.PRNGKey(seed)
            q_row = None  # Q-learning's result, shared by the orders of a seed
            for order in orders:
                base = dict(side=side, dim=a.dim, seed=seed, plan_order=order)
                if _row_key({**base, "q_mode": q_mode}) in done:
                    continue
                mcfg = agents.AgentConfig(
                    algorithm="mfpt_q",
                    plan_every=ex.sized_plan_every(S),
                    plan_order=order,
                )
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
                if q_row is None:
                    q_row = _q_learning(a, key, mdp, qcfg, v_star, m_s, kw)
                row = {
                    **base,
                    "shape": list(shape),
                    "num_states": int(S),
                    "mfpt_q_plan_every": mcfg.plan_every,
                    "mfpt_q_converged": bool(m.converged),
                    "mfpt_q_iterations": m_it,
                    "mfpt_q_plans": int(m.plans),
                    "mfpt_q_trials": int(m.trials),
                    "mfpt_q_compute_s": m_s,
                    "mfpt_q_us_per_iteration": 1e6 * m_s / max(m_it, 1),
                    **q_row,
                    "q_mode": q_mode,
                    "tol": qcfg.tol,
                    "fast_cpu_loops": fast,
                    "jax": jax.__version__,
                    "cores": os.cpu_count(),
                    "load_average": list(os.getloadavg()),
                    "wall_s": time.perf_counter() - t0,
                }
                q_s = row.get("q_compute_s")
                if q_s:
                    row["mfpt_q_over_q_compute"] = m_s / q_s
                row["per_iteration_ratio"] = row["mfpt_q_us_per_iteration"] / (
                    1e6 / row["q_updates_per_s"]
                )
                with open(out, "a") as f:
                    f.write(json.dumps(row) + "\n")
                _report(row, a)


def _per_transition(a, orders, out, fast):
    """Seconds for exactly N iterations (compile excluded), Q-learning timed
    before and after the MFPT-Q runs; one row per world."""
    import jax

    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax.experiments.sweep import time_train

    n = a.per_transition
    for side in (int(x) for x in a.sides.split(",")):
        shape = (side,) * a.dim
        env, mdp = ex.make_mdp(ex.random_grid(shape, 0.2, 0))
        S = mdp.num_states
        kw = dict(start=env.start, target=env.goal, iterations=n)
        key = jax.random.PRNGKey(0)
        load0 = os.getloadavg()
        qcfg = agents.AgentConfig(algorithm="q_learning")
        row = {"mode": "per_transition", "shape": list(shape), "num_states": S}
        row["iterations"] = n
        row["q_s"] = [time_train(key, mdp, qcfg, **kw)]
        for order in orders:
            mcfg = agents.AgentConfig(
                algorithm="mfpt_q", plan_every=ex.sized_plan_every(S), plan_order=order
            )
            row[f"mfpt_q_{order}_s"] = time_train(key, mdp, mcfg, **kw)
            run = agents.train(
                key,
                mdp,
                mcfg,
                max_iterations=n,
                eval_every=None,
                start=env.start,
                target=env.goal,
            )
            row[f"mfpt_q_{order}_plans"] = int(run.plans)
        row["q_s"].append(time_train(key, mdp, qcfg, **kw))
        q_s = min(row["q_s"])
        text = f"{len(shape)}D side {side} ({S} states), {n:,} iterations: "
        text += f"Q-learning {row['q_s'][0]:.2f} / {row['q_s'][1]:.2f} s"
        for order in orders:
            ratio = row[f"mfpt_q_{order}_s"] / q_s
            row[f"mfpt_q_{order}_over_q"] = ratio
            text += (
                f"; MFPT-Q ({order}, {row[f'mfpt_q_{order}_plans']} plans) "
                f"{row[f'mfpt_q_{order}_s']:.2f} s = {ratio:.2f}x"
            )
        row.update(
            jax=jax.__version__,
            cores=os.cpu_count(),
            load_average_start=list(load0),
            load_average_end=list(os.getloadavg()),
            fast_cpu_loops=fast,
        )
        with open(out.with_name("large_2d_per_transition.jsonl"), "a") as f:
            f.write(json.dumps(row) + "\n")
        print(text, flush=True)


def _row_key(r):
    return (
        r["side"],
        r.get("dim", 2),
        r["seed"],
        r.get("plan_order", "mfpt"),
        r.get("q_mode", f"budget x{r.get('budget_factor', 3.0):g}"),
    )


def _q_learning(a, key, mdp, qcfg, v_star, m_s, kw):
    """Q-learning's columns: to optimal (timed), or within a compute budget."""
    import numpy as np

    from mfpt_jax import agents
    from mfpt_jax.experiments.sweep import time_train

    probe = 2_000_000
    q_rate = probe / time_train(key, mdp, qcfg, iterations=probe, **kw)
    if a.q_to_optimal:
        budget, every = a.q_max, a.q_eval_every
    else:
        budget = int(min(a.budget_factor * m_s * q_rate, 2_000_000_000))
        every = max(budget // 20, 1000)
    q = agents.train(
        key, mdp, qcfg, max_iterations=budget, eval_every=every, v_star=v_star, **kw
    )
    gap = np.asarray(q.curve_gap)
    gap = gap[np.isfinite(gap)]
    row = {
        "q_updates_per_s": q_rate,
        "q_budget_iterations": budget,
        "q_eval_every": every,
        "q_converged_within_budget": bool(q.converged),
        "q_iterations_to_optimal": int(q.iterations_to_optimal)
        if bool(q.converged)
        else None,
        "q_gap_at_budget": float(gap[-1]) if gap.size else None,
    }
    if a.q_to_optimal and bool(q.converged):
        it = int(q.iterations_to_optimal)
        row["q_compute_s"] = time_train(key, mdp, qcfg, iterations=it, **kw)
        row["q_updates_per_s"] = it / row["q_compute_s"]
    return row


def _report(row, a):
    S, order = row["num_states"], row["plan_order"]
    text = (
        f"{row['dim']}D side {row['side']} ({S} states) seed {row['seed']}, "
        f"MFPT-Q ({order}): optimal after {row['mfpt_q_iterations']:,} "
        f"iterations, {row['mfpt_q_plans']} plans, {row['mfpt_q_compute_s']:.2f} s "
        f"compute ({row['mfpt_q_us_per_iteration']:.3f} us/iteration, "
        f"{row['per_iteration_ratio']:.2f}x Q-learning's); Q-learning "
    )
    if row["q_mode"] == "optimal":
        if row.get("q_compute_s"):
            text += (
                f"optimal at {row['q_iterations_to_optimal']:,} (evaluated every "
                f"{row['q_eval_every']:,}), {row['q_compute_s']:.1f} s compute: "
                f"MFPT-Q at {row['mfpt_q_over_q_compute']:.3f}x"
            )
        else:
            text += f"not optimal within {row['q_budget_iterations']:,}"
    else:
        text += f"with {a.budget_factor:g}x MFPT-Q's compute: " + (
            f"optimal at {row['q_iterations_to_optimal']:,}"
            if row["q_converged_within_budget"]
            else f"not optimal (gap {row['q_gap_at_budget']:.3g} > tol)"
        )
    print(text + f"  [{row['wall_s']:.0f} s]", flush=True)


if __name__ == "__main__":
    main()
