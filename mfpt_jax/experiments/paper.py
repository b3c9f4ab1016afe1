"""The paper's experiments as functions (used by benchmarks/ and the notebooks).

rows = scaling_sweep([10, 20, 30], dim=2, seeds=range(8), results="r.jsonl")
summary = summarize(rows)
crossovers(summary)   # where MFPT variants stop being faster in compute
"""

from __future__ import annotations

from collections.abc import Sequence

from mfpt_jax.experiments.metrics import summarize
from mfpt_jax.experiments.sweep import grid, run_sweep
from mfpt_jax.experiments.worlds import make_env, random_grid

ALGORITHMS = ("q_learning", "dyna_q", "prioritized_sweeping", "mfpt_q", "mfpt_dyna")
PAIRS = (("q_learning", "mfpt_q"), ("dyna_q", "mfpt_dyna"))
SIZED = {"mfpt_q": "mfpt_q_sized", "mfpt_dyna": "mfpt_dyna_sized"}
SIZED_PAIRS = (("q_learning", "mfpt_q_sized"), ("dyna_q", "mfpt_dyna_sized"))


def sized_plan_every(num_states: int) -> int:
    """The size rule for `AgentConfig.plan_every` (trials between MFPT plans in
    episodic sampling): max(100, S // 2), i.e. the authors' 100 trials on small
    worlds and a plan per ~S/2 trials (~20 visits per state at ~40 steps per
    trial) on large ones.

    Why: in episodic sampling an exact plan makes the greedy half of the
    epsilon-greedy behaviour head straight for the goal, which ends trials and
    narrows what the agent tries; planning too often costs samples, not only
    compute. Measured by `python benchmarks/plan_every.py` on the 30 x 30 grid
    (725 states, 8 seeds, median
    iterations to optimal): MFPT-Q 583k / 100k / 95k / 270k and MFPT-DYNA
    336k / 288k / 93k / 106k at plan_every 20 / 100 / 400 / 1600 trials
    (Dyna-Q: 176k). benchmarks/reproduce_2d.py runs the MFPT variants with
    both the authors' 100 and this rule.
    """
    return max(100, int(num_states) // 2)


# Trials to converge on the 30x30 grid recorded by the authors' released code.
AUTHORS_TRIALS_30X30 = {
    "q_learning": 279_874,
    "mfpt_q": 300,
    "dyna_q": 10_529,
    "mfpt_dyna": 800,
}


def default_budget(num_states: int, algorithm: str) -> tuple[int, int]:
    """(max_iterations, eval_every) with room for every algorithm to converge.

    Measured with the default AgentConfig on 2D block worlds (8 seeds, slowest
    seed): Q-learning needed 0.74 M iterations at 112 states and 3.4 M at 319,
    and on random grids up to 11 M at 725 (growing like S^1.4-1.9); the planners
    at most 0.4 M at 319 (prioritized sweeping). The budget is c * S * log10(S),
    c = 20000 for Q-learning (~600 M at 100 x 100) and 2000 for the others; a run
    stops as soon as its greedy policy is optimal, so a generous cap costs only
    for runs that never converge. Evaluation every budget / 1000 iterations.
    """
    import math

    c = 20000 if algorithm == "q_learning" else 2000
    max_it = int(
        min(
            max(c * num_states * max(1.0, math.log10(num_states)), 20_000),
            2_000_000_000,
        )
    )
    return max_it, max(50, max_it // 1000)


def scaling_sweep(
    sides: Sequence[int],
    *,
    dim: int = 2,
    seeds=range(8),
    algorithms: Sequence[str] = ALGORITHMS,
    density: float = 0.2,
    map_seed: int = 0,
    results,
    agent: dict | None = None,
    budget=default_budget,
    timing_repeats: int = 1,
    progress: bool = True,
    fns=None,
    max_side: dict | None = None,
    sized: bool = False,
) -> list[dict]:
    """Fig. 3 (dim=2) / Fig. 5 (dim=3): every algorithm on random grids of side
    `sides`, resumable through the `results` file. Returns the rows.

    `max_side` ({algorithm: side}) leaves an algorithm out above that side (for a
    learner too slow to run at every size). `sized=True` runs only the MFPT
    variants among `algorithms`, with `plan_every = sized_plan_every(S)`; their
    rows are renamed with `SIZED` by `rename_sized`.
    """
    max_side = max_side or {}
    envs = [random_grid((n,) * dim, density, map_seed) for n in sides]
    states = {id(e): make_env(e).num_states for e in envs}
    cells = []
    for e in envs:
        S = states[id(e)]
        side = e["shape"][0]
        algs = [a for a in algorithms if side <= max_side.get(a, side)]
        if sized:
            algs = [a for a in algs if a in SIZED]
            cell_agent = dict(agent or {}, plan_every=sized_plan_every(S))
        else:
            cell_agent = agent
        cells += grid(
            algs,
            [e],
            seeds,
            max_iterations=lambda _e, a, S=S: budget(S, a)[0],
            eval_every=lambda _e, a, S=S: budget(S, a)[1],
            agent=cell_agent,
            timing_repeats=timing_repeats,
        )
    return run_sweep(cells, results, progress=progress, fns=fns)


def rename_sized(rows: Sequence[dict]) -> list[dict]:
    """Rows of MFPT variants run with the size rule, renamed (`SIZED`) so that
    summaries and figures keep them apart from the authors' plan_every."""
    out = []
    for r in rows:
        pe = (r.get("agent") or {}).get("plan_every")
        if r["algorithm"] in SIZED and pe is not None:
            r = dict(r, algorithm=SIZED[r["algorithm"]])
        out.append(r)
    return out


def crossovers(summary: Sequence[dict], pairs=PAIRS, metric="compute_time_s"):
    """For each (baseline, MFPT variant): per size, the ratio variant / baseline of
    the median `metric`, and the smallest size from which the variant is slower.

    Returns:
      {variant: {"ratios": [(num_states, ratio), ...], "slower_from": S or None}}
    """
    out = {}
    for base, var in pairs:
        b = {s["num_states"]: s[metric] for s in summary if s["algorithm"] == base}
        v = {s["num_states"]: s[metric] for s in summary if s["algorithm"] == var}
        ratios = [(n, v[n] / b[n]) for n in sorted(set(b) & set(v)) if b[n] > 0]
        slower = None
        for i, (n, _) in enumerate(ratios):
            if all(r > 1 for _, r in ratios[i:]):
                slower = n
                break
        out[var] = {"baseline": base, "ratios": ratios, "slower_from": slower}
    return out


def headline(rows: Sequence[dict]) -> list[dict]:
    """Summary by (algorithm, num_states)."""
    return summarize(rows, by=("algorithm", "num_states"))
