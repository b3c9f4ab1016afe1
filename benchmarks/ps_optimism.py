"""Why prioritized sweeping needed more samples than Dyna-Q on the paper's grids.

On the paper's protocol (random 2D grids, 20 % obstacles, 50 % random actions,
trials of at most 50 steps from random cells, goal reward 100, gamma 0.99) every
learner starts from Q = 0. Prioritized sweeping's exact model backups keep Q at
the learned model's fixed point, so as soon as the goal's reward has spread,
tried pairs are worth more than untried ones (0): the greedy half of the
behaviour stops exploring, and only the random half tries new pairs. Dyna-Q's
slow replays (alpha 0.1) leave tried pairs negative for longer, so its greedy
half keeps choosing untried actions.

Measured per learner, with q_init = 0 and with the optimistic q_init = the
world's largest reward (prioritized sweeping's default, `AgentConfig.q_init =
None`): median iterations to optimal over the seeds (95 % interval of the
median), and at a fixed number of iterations the share of pairs tried and the
largest Bellman residual of the tried pairs on the learned model (0 for exact
backups).

    python benchmarks/ps_optimism.py                 # sides 10, 20; 8 seeds
    python benchmarks/ps_optimism.py --sides 10 --seeds 4
    python benchmarks/ps_optimism.py --sides 10,20,30 \
        --learners prioritized_sweeping --eval-every 0.25   # finer medians

Writes results/benchmarks/ps_optimism.json (after every row) and prints a table.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "ps_optimism.json"
LEARNERS = ("prioritized_sweeping", "dyna_q", "mfpt_q", "q_learning")


def exploration(key, mdp, env, cfg, iterations):
    """(share of non-terminal pairs tried, max Bellman residual of the tried
    pairs on the learned model) after `iterations` iterations of one seed."""
    import mfpt_jax as mj

    r = mj.train(
        key,
        mdp,
        cfg,
        max_iterations=iterations,
        eval_every=iterations,
        target=env.goal,
    )
    if r.model is None:
        return None, None
    ns = np.asarray(mdp.next_state[..., 0])
    term = np.asarray(mdp.terminal)
    cnt = np.asarray(r.model.counts)[..., 0]
    rs = np.asarray(r.model.reward_sum, np.float64)[..., 0]
    q = np.asarray(r.q, np.float64)
    tried = cnt > 0
    v = np.where(term, 0.0, q.max(1))
    back = rs / np.maximum(cnt, 1) + float(mdp.gamma) * v[ns]
    free = ~term
    return float(tried[free].mean()), float(np.abs(back - q)[tried].max())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sides", default="10,20")
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--learners", default=",".join(LEARNERS))
    p.add_argument("--out", default=str(OUT))
    p.add_argument(
        "--eval-every",
        type=float,
        default=None,
        metavar="F",
        help="evaluate every F * S iterations (default: the paper budget's "
        "every 2 S log10 S)",
    )
    p.add_argument(
        "--return-bound",
        action="store_true",
        help="also start prioritized sweeping at r_max / (1 - gamma), the bound "
        "on the return",
    )
    a = p.parse_args(argv)
    from mfpt_jax.agents import fast_cpu_loops

    fast = fast_cpu_loops()
    import jax

    import mfpt_jax as mj
    from mfpt_jax import experiments as ex

    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    meta = {
        "jax": jax.__version__,
        "cores": os.cpu_count(),
        "fast_cpu_loops": fast,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "seeds": a.seeds,
        "load_average_start": os.getloadavg(),
    }
    t0 = time.perf_counter()
    keys = jax.random.split(jax.random.PRNGKey(0), a.seeds)
    print(
        f"{'states':>6} {'learner':>21} {'q_init':>7} {'conv':>5} "
        f"{'iterations to optimal [95% CI]':>34} {'tried@':>7} {'tried':>6} "
        f"{'resid':>8}"
    )
    for side in (int(x) for x in a.sides.split(",")):
        env, mdp = ex.make_mdp(ex.random_grid((side, side), 0.2, 0))
        S = mdp.num_states
        r_max = float(np.asarray(mdp.reward).max())
        at = 20 * S  # iterations at which exploration is compared
        for alg in a.learners.split(","):
            inits = [0.0, max(r_max, 0.0)]
            if a.return_bound and alg == "prioritized_sweeping":
                inits.append(max(r_max, 0.0) / (1.0 - float(mdp.gamma)))
            for q_init in inits:
                cfg = mj.AgentConfig(algorithm=alg, q_init=q_init)
                default = max(r_max, 0.0) if alg == "prioritized_sweeping" else 0.0
                cap, every = ex.default_budget(S, alg)
                if a.eval_every:
                    every = max(1, int(a.eval_every * S))
                t = time.perf_counter()
                r = mj.train_batch(
                    keys,
                    mdp,
                    cfg,
                    max_iterations=cap,
                    eval_every=every,
                    target=env.goal,
                )
                it = np.asarray(r.iterations_to_optimal, np.float64)
                _, lo, hi = ex.median_interval(it)
                tried, resid = exploration(keys[0], mdp, env, cfg, at)
                row = {
                    "side": side,
                    "num_states": int(S),
                    "algorithm": alg,
                    "q_init": q_init,
                    "is_default": q_init == default,
                    "converged": int(np.asarray(r.converged).sum()),
                    "iterations_to_optimal": it.tolist(),
                    "median": float(np.median(it)),
                    "median_lo": float(lo),
                    "median_hi": float(hi),
                    "eval_every": every,
                    "tried_at": at,
                    "tried_share": tried,
                    "max_residual": resid,
                    "wall_s": time.perf_counter() - t,
                }
                rows.append(row)
                out.write_text(json.dumps({"rows": rows, **meta}, indent=1))
                tr = "" if tried is None else f"{tried:6.1%}"
                rd = "" if resid is None else f"{resid:8.3g}"
                ci = f"{row['median']:,.0f} [{lo:,.0f}-{hi:,.0f}]"
                print(
                    f"{S:>6} {alg:>21} {q_init:>7g} {row['converged']:>2}/"
                    f"{a.seeds:<2} {ci:>34} {at:>7,} {tr:>6} {rd:>8}",
                    flush=True,
                )
    meta["wall_s"] = time.perf_counter() - t0
    meta["load_average_end"] = os.getloadavg()
    out.write_text(json.dumps({"rows": rows, **meta}, indent=1))
    print(f"wall {meta['wall_s']:.0f} s; wrote {out}")


if __name__ == "__main__":
    main()
