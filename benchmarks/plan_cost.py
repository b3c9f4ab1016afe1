"""Seconds per MFPT-Q plan against the number of states: the exact MFPT order
(`plan_order="mfpt"`, the paper) against the hop-level order
(`plan_order="levels"`), on random 2D grids and 3D voxel grids (20 % obstacles,
map seed 0) from ~10^3 to ~10^5 states.

The learned model of each world is what an agent has at its first plan under the
size rule (S / 2 trials of <= 50 steps): counts and Q of 25 S iterations of
model-counting Q-learning (Dyna-Q with no replays), default config otherwise.
Timed, compile excluded, median of `--repeats` calls of one jitted function:

  * previous plan (the baseline): the MFPT order of the greedy policy, then
    `sweeps_per_plan` = 2 sweeps by `mfpt_planner.gs_sweeps` (a scan carrying
    all of Q), as every plan was swept before `level_plan.ordered_sweeps`;
  * mfpt plan: `mfpt_planner.plan` with plan_order="mfpt" (the MFPT order, then
    the same 2 sweeps by `ordered_sweeps`, carrying only V);
  * levels plan: `mfpt_planner.plan` with plan_order="levels" (hop-level order,
    then the same 2 sweeps by `ordered_sweeps`);
  * the pieces: each order alone (what the order costs apart from the sweeps).

A log-log least-squares fit of seconds against S gives each column's exponent.

    nice -n 10 python benchmarks/plan_cost.py                # 2D and 3D, ~10 min
    python benchmarks/plan_cost.py --sides-2d 36,112 --sides-3d 10 --repeats 1

Prints a table and writes results/benchmarks/plan_cost.json (jax version, load
average, core count).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "plan_cost.json"
COLUMNS = ("previous_plan", "mfpt_plan", "levels_plan", "mfpt_order", "levels_order")


def timed(f, args, repeats):
    """(median seconds of `repeats` calls after a compiling call, result)."""
    import jax
    import numpy as np

    out = jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def measure(shape, repeats, exact_max):
    import jax
    import jax.numpy as jnp

    from mfpt_jax import agents
    from mfpt_jax import experiments as ex
    from mfpt_jax.agents import _random, level_plan, mfpt_planner
    from mfpt_jax.agents.config import split_config
    from mfpt_jax.agents.table import Layout

    env, mdp = ex.make_mdp(ex.random_grid(shape, 0.2, 0))
    S, A, K = mdp.next_state.shape
    learner = agents.AgentConfig(algorithm="dyna_q", planning_steps=0)
    r = agents.train(
        jax.random.PRNGKey(0),
        mdp,
        learner,
        max_iterations=25 * S,
        eval_every=None,
        start=env.start,
        target=env.goal,
    )
    lay = Layout(K=K, model=True, prio=False)
    tab = jnp.concatenate(
        [r.q[..., None], r.model.counts.astype(r.q.dtype), r.model.reward_sum], -1
    )
    kp = _random.run_key(jax.random.key(0))
    depth = level_plan.support_depth(mdp.next_state, mdp.terminal)
    state = mfpt_planner.init(S)
    method = "dense" if S <= 128 else "block_gs"
    words = _random.plan_words(kp, 0, 0, S)
    row = {"shape": list(shape), "num_states": int(S), "slots": int(A * K)}

    def plan_fn(order):
        st, hy = split_config(agents.AgentConfig(algorithm="mfpt_q", plan_order=order))

        @jax.jit
        def f(tab, mdp):
            t, _, n = mfpt_planner.plan(
                tab,
                lay,
                state,
                0,
                mdp,
                mdp.terminal,
                kp,
                st=st,
                plan_tol=0.0,
                depth=depth,
            )
            return t, n

        return f

    def order_fn(order):
        @jax.jit
        def f(q, model, mdp):
            return mfpt_planner.plan_order(
                q,
                model,
                mdp,
                mdp.terminal,
                words,
                order=order,
                method=method,
                depth=depth,
            )

        return f

    @jax.jit
    def previous_plan(q, model, mdp):
        o = order_fn("mfpt")(q, model, mdp)
        return mfpt_planner.gs_sweeps(q, model, mdp, o, 2)

    model = r.model
    row["mfpt_plan"], _ = timed(plan_fn("mfpt"), (tab, mdp), repeats)
    row["levels_plan"], _ = timed(plan_fn("levels"), (tab, mdp), repeats)
    row["levels_order"], _ = timed(order_fn("levels"), (r.q, model, mdp), repeats)
    row["mfpt_order"], _ = timed(order_fn("mfpt"), (r.q, model, mdp), repeats)
    row["previous_plan"] = None
    if S <= exact_max:  # its sweeps grow faster than S: one call past 10^4
        row["previous_plan"], _ = timed(
            previous_plan, (r.q, model, mdp), repeats if S < 10_000 else 1
        )
    return row


def fit(rows, col):
    """Exponent b of seconds ~ a S^b (least squares in log-log), or None."""
    import numpy as np

    pts = [(r["num_states"], r[col]) for r in rows if r.get(col)]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sides-2d", default="36,71,112,224,354")
    p.add_argument("--sides-3d", default="11,17,23,34,46")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--exact-max", type=int, default=40_000, help="largest S for the previous plan"
    )
    p.add_argument("--out", default=str(OUT))
    a = p.parse_args(argv)
    from mfpt_jax.agents import fast_cpu_loops

    fast = fast_cpu_loops()
    import jax

    load0 = os.getloadavg()
    t0 = time.perf_counter()
    result = {"rows": {}, "fits": {}}
    for dim, sides in ((2, a.sides_2d), (3, a.sides_3d)):
        rows = []
        for side in (int(x) for x in sides.split(",") if x):
            rows.append(measure((side,) * dim, a.repeats, a.exact_max))
            r = rows[-1]
            cells = "  ".join(
                f"{c} {r[c]:.4f}" if r[c] is not None else f"{c} -" for c in COLUMNS
            )
            print(f"{dim}D {side}: S={r['num_states']:>7}  {cells}", flush=True)
        result["rows"][f"{dim}d"] = rows
        result["fits"][f"{dim}d"] = {c: fit(rows, c) for c in COLUMNS}
    print()
    print("seconds per plan (2 sweeps) and per order; exponent b of t ~ S^b")
    head = f"{'world':>10} {'S':>8} " + " ".join(f"{c:>13}" for c in COLUMNS)
    print(head)
    for key, rows in result["rows"].items():
        for r in rows:
            vals = " ".join(
                f"{r[c]:>13.4f}" if r[c] is not None else f"{'-':>13}" for c in COLUMNS
            )
            print(f"{key + ' ' + str(r['shape'][0]):>10} {r['num_states']:>8} {vals}")
        fits = result["fits"][key]
        vals = " ".join(
            f"{fits[c]:>13.2f}" if fits[c] is not None else f"{'-':>13}"
            for c in COLUMNS
        )
        print(f"{key + ' fit':>10} {'':>8} {vals}")
    result.update(
        jax=jax.__version__,
        platform=platform.platform(),
        cores=os.cpu_count(),
        load_average_start=list(load0),
        load_average_end=list(os.getloadavg()),
        fast_cpu_loops=fast,
        repeats=a.repeats,
        wall_s=time.perf_counter() - t0,
        columns={
            "previous_plan": "MFPT order + 2 gs_sweeps (the plan before)",
            "mfpt_plan": "plan_order='mfpt': MFPT order + 2 ordered_sweeps",
            "levels_plan": "plan_order='levels': level order + 2 ordered_sweeps",
            "mfpt_order": "the MFPT order alone",
            "levels_order": "the level order alone",
        },
    )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out} ({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
