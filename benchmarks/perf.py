"""Issue 6 goals as benchmark rows: large-S MFPT and exact solvers against peers.

Every measurement runs in a fresh subprocess (so its peak memory, ru_maxrss, is
its own), contender and peer on the same model in the same run:

  goal 1  mfpt on open grids, slip 0.1, the drift-to-goal policy (each state moves
          along the sign of its offset to the goal: optimal on an open grid):
            2D 316x316 (~10^5)  vs scipy.sparse.linalg.spsolve (SuperLU), target
                                 no slower, aim 10x; same answer to 1e-6 relative
            2D 1000x1000 (10^6) target < 10 s and < 4 GB (spsolve run as peer)
            3D 46^3 (~10^5)     target < 2 s (spsolve fills in: full mode only)
            3D 100^3 (10^6)     target < 30 s (no peer here: pyamg not installed)
          plus the previous MFPT method ("jacobi") as a baseline row at 316x316.
  goal 2  value_iteration to V* (tol 1e-6, gamma 0.99) on 100x100 (10^4) vs
          pymdptoolbox ValueIteration on the same sparse model (same stopping
          threshold, same answer): target >= 10x; value_iteration on 1000x1000:
          target < 60 s. mfpt_vi against value_iteration in the same process
          (benchmarks/vi_speed.py: 2D 100^2, 316^2, 1000^2 with slip 0 and 0.1,
          3D 46^3): target no slower in seconds, fewer sweeps; 1000^2 < 60 s.
  goals 3-5 (learners, end to end, sharding) take tens of minutes and are measured
          by their own scripts; their rows are read from those result files:
            3  results/benchmarks/learners.json (benchmarks/learners.py: JAX vs numba)
               results/benchmarks/sharding.json (benchmarks/sharding.py: batches)
            4  results/reproduce_2d_summary.json (benchmarks/reproduce_2d.py)
            5  results/benchmarks/sharding.json

Timings: compile excluded (a warm-up call, or ahead-of-time compilation for the
long runs), then the median of several calls, `block_until_ready`. The machine is
shared with other engineers' jobs (2 cores): compare numbers within one run only;
the load average is recorded.

    python benchmarks/perf.py            # every row (~30-60 min on a busy machine)
    python benchmarks/perf.py --quick    # the 10^4..10^5 rows (< 3 min)
    python benchmarks/perf.py --xla-loops   # with XLA:CPU's loop limit raised
    python benchmarks/perf.py --reuse    # reread goals 3-5 only, keep rows 1-2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "benchmarks" / "perf.json"
GAMMA, SLIP, TOL_VI = 0.99, 0.1, 1e-6


# ----------------------------------------------------------------------------------
# models (NumPy only, so peers do not load JAX)


def open_grid(n, dim):
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from mfpt_jax.envs.grid import GridWorld

    free = np.ones((n,) * dim, bool)
    return GridWorld.from_array(free, (0,) * dim, (n - 1,) * dim, slip=SLIP)


def drift_policy(env):
    """Each state moves along the sign of its offset to the goal (2D: diagonals;
    3D: the axis of largest offset)."""
    import numpy as np

    d = np.asarray(env.cell_of(env.goal)) - env.cells
    if env.ndim == 3:
        j = np.argmax(np.abs(d), 1)
        step = np.zeros_like(d)
        step[np.arange(len(d)), j] = np.sign(d[np.arange(len(d)), j])
    else:
        step = np.sign(d)
    index = {tuple(m): a for a, m in enumerate(env.moves)}
    return np.array([index[tuple(s)] for s in step], np.int32)


def policy_chain_csr(env, policy):
    """I - P_pi on the non-goal states as a SciPy CSC matrix (goal absorbing)."""
    import numpy as np
    import scipy.sparse as sp

    succ = env.successors()  # [S, A] outcome of each executed action
    S, A = succ.shape
    prob = np.full((S, A), SLIP / A)
    prob[np.arange(S), policy] += 1 - SLIP
    P = sp.csr_matrix(
        (prob.ravel(), succ.ravel(), np.arange(0, S * A + 1, A)), shape=(S, S)
    )
    keep = np.arange(S) != env.goal
    return (sp.identity(S, format="csr") - P)[keep][:, keep].tocsc(), keep


# ----------------------------------------------------------------------------------
# one measurement (runs in a child process)


def _timed(fn, repeats):
    out = fn()  # warm-up (compile)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, ts


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(ROOT))
    return jax


def case_mfpt(n, dim, method, repeats):
    import numpy as np

    jax = _jax()
    import mfpt_jax as mj

    env = open_grid(n, dim)
    mdp = env.to_mdp(gamma=GAMMA)
    pol = jax.numpy.asarray(drift_policy(env))
    mu, ts = _timed(
        lambda: mj.mfpt(mdp, pol, env.goal, method=method).block_until_ready(),
        repeats,
    )
    return np.asarray(mu), ts, {"S": env.num_states, "method": method}


def case_spsolve(n, dim, repeats):
    import numpy as np
    import scipy.sparse.linalg as spla

    env = open_grid(n, dim)
    A, keep = policy_chain_csr(env, drift_policy(env))
    ts, x = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        x = spla.spsolve(A, np.ones(A.shape[0]))
        ts.append(time.perf_counter() - t)
    mu = np.zeros(env.num_states)
    mu[keep] = x
    return mu, ts, {"S": env.num_states, "peer": "scipy.sparse.linalg.spsolve"}


def case_vi(n, solver, repeats, aot):
    """value_iteration on an open n x n grid; aot: compile ahead of time and time
    one call of the executable (for runs of a minute). (mfpt_vi's rows come from
    benchmarks/vi_speed.py, against value_iteration in the same process.)"""
    import numpy as np

    jax = _jax()
    import mfpt_jax as mj
    from mfpt_jax.solvers import backup, vi

    env = open_grid(n, 2)
    mdp = env.to_mdp(gamma=GAMMA)
    S = env.num_states
    info = {"S": S, "solver": solver}
    if solver == "value_iteration":  # the only one
        if not aot:
            sol, ts = _timed(
                lambda: jax.block_until_ready(mj.value_iteration(mdp, tol=TOL_VI)),
                repeats,
            )
        else:
            v0 = vi._init_values(mdp, None)
            t = time.perf_counter()
            lay, rho = backup.model_info(mdp)  # as value_iteration calls it
            exe = vi._value_iteration.lower(
                mdp, v0, TOL_VI, rho, max_sweeps=100_000, layout=lay
            ).compile()
            info["compile_s"] = time.perf_counter() - t
            t = time.perf_counter()
            sol = jax.block_until_ready(exe(mdp, v0, TOL_VI, rho))
            ts = [time.perf_counter() - t]
    info.update(sweeps=int(sol.sweeps), converged=bool(sol.converged))
    return np.asarray(sol.values), ts, info


def case_vstar(n):
    """V* to 1e-12 (the accuracy reference of the VI rows)."""
    import numpy as np

    _jax()
    import mfpt_jax as mj

    env = open_grid(n, 2)
    sol = mj.value_iteration(env.to_mdp(gamma=GAMMA), tol=1e-12)
    return np.asarray(sol.values), [0.0], {"S": env.num_states}


def case_pymdptoolbox(n, repeats):
    import mdptoolbox.mdp as mtb
    import mdptoolbox.util
    import numpy as np
    import scipy.sparse as sp

    env = open_grid(n, 2)
    succ = env.successors()
    S, A = succ.shape
    goal = env.goal
    P = []
    for a in range(A):
        p = np.full((S, A), SLIP / A)
        p[:, a] += 1 - SLIP
        p[goal] = 0
        M = sp.csr_matrix(
            (p.ravel(), succ.ravel(), np.arange(0, S * A + 1, A)), shape=(S, S)
        ).tolil()
        M[goal, goal] = 1.0  # the goal is absorbing with reward 0
        P.append(M.tocsr())
    # expected reward of (s, a): -1 per step, +100 for entering the goal
    gain = np.where(succ == goal, 100.0, -1.0)  # [S, A] reward of each outcome
    R = np.stack(
        [
            (np.where(np.arange(A) == a, 1 - SLIP, 0) + SLIP / A) @ gain.T
            for a in range(A)
        ],
        1,
    )
    R[goal] = 0
    # its stopping rule: span(V' - V) < epsilon (1 - gamma) / gamma
    eps = TOL_VI * GAMMA / (1 - GAMMA)
    # Its model validation (mdptoolbox.util.check) took ~160 s at 10^4 states
    # here; it is skipped, and only the iteration loop, run(), is timed.
    mdptoolbox.util.check = lambda *a, **k: None
    ts, V, iters = [], None, 0
    for _ in range(repeats):
        m = mtb.ValueIteration(P, R, GAMMA, epsilon=eps, max_iter=100_000)
        t = time.perf_counter()
        m.run()
        ts.append(time.perf_counter() - t)
        V, iters = np.asarray(m.V), m.iter
    return (
        V,
        ts,
        {"S": S, "peer": "pymdptoolbox ValueIteration.run()", "iterations": int(iters)},
    )


CASES = {
    "mfpt2d_316": lambda r: case_mfpt(316, 2, "auto", r),
    "jacobi2d_316": lambda r: case_mfpt(316, 2, "jacobi", r),
    "spsolve2d_316": lambda r: case_spsolve(316, 2, r),
    "mfpt2d_1000": lambda r: case_mfpt(1000, 2, "auto", r),
    "spsolve2d_1000": lambda r: case_spsolve(1000, 2, r),
    "mfpt3d_46": lambda r: case_mfpt(46, 3, "auto", r),
    "spsolve3d_46": lambda r: case_spsolve(46, 3, r),
    "mfpt3d_100": lambda r: case_mfpt(100, 3, "auto", r),
    "vi_100": lambda r: case_vi(100, "value_iteration", r, False),
    "vstar_100": lambda r: case_vstar(100),
    "pymdptoolbox_100": lambda r: case_pymdptoolbox(100, r),
    "vi_1000": lambda r: case_vi(1000, "value_iteration", r, True),
}


def child(name, repeats, out):
    import numpy as np

    values, ts, info = CASES[name](repeats)
    np.save(out + ".npy", values)
    info.update(
        seconds=sorted(ts),
        median_s=float(np.median(ts)),
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    Path(out + ".json").write_text(json.dumps(info))


# ----------------------------------------------------------------------------------
# the parent: rows


XLA_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold="
ENV = dict(os.environ)


def run_case(name, repeats, timeout):
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, name)
        cmd = [
            sys.executable,
            __file__,
            "--child",
            name,
            "--repeats",
            str(repeats),
            "--child-out",
            out,
        ]
        t = time.perf_counter()
        try:
            proc = subprocess.run(
                cmd, capture_output=True, text=True, timeout=timeout, env=ENV
            )
        except subprocess.TimeoutExpired:
            return None, {"error": f"timeout after {timeout} s"}
        if proc.returncode:
            return None, {"error": proc.stderr.strip().splitlines()[-1][:300]}
        import numpy as np

        info = json.loads(Path(out + ".json").read_text())
        info["wall_with_startup_s"] = time.perf_counter() - t
        return np.load(out + ".npy"), info


def rel_err(a, b):
    import numpy as np

    if a is None or b is None:
        return None
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return float("inf")
    return float(np.max(np.abs(a[fa] - b[fa]) / np.maximum(np.abs(b[fa]), 1.0)))


def abs_err(a, b):
    import numpy as np

    return None if a is None or b is None else float(np.max(np.abs(a - b)))


def row(goal, what, size, c, p, target, accuracy, acc_name, c_info, p_info, note=""):
    ratio = None
    if c and p and "median_s" in c and "median_s" in p:  # not a failed case
        ratio = p["median_s"] / c["median_s"]
    return {
        "goal": goal,
        "what": what,
        "size": size,
        "contender_s": c and c.get("median_s"),
        "peer_s": p and p.get("median_s"),
        "peer_over_contender": ratio,
        "target": target,
        "accuracy": accuracy,
        "accuracy_measure": acc_name,
        "contender_peak_mb": c and c.get("peak_rss_mb"),
        "peer_peak_mb": p and p.get("peak_rss_mb"),
        "contender": c_info,
        "peer": p_info,
        "note": note,
    }


def goal_rows(quick, timeout):
    rows = []
    mu, ci = run_case("mfpt2d_316", 5, timeout)
    ref, pi = run_case("spsolve2d_316", 3, timeout)
    rows.append(
        row(
            1,
            "mfpt 2D open, slip 0.1",
            "316^2",
            ci,
            pi,
            "<= spsolve, aim 10x faster; 1e-6 rel",
            rel_err(mu, ref),
            "max rel diff vs spsolve",
            ci,
            pi,
        )
    )
    jac, ji = run_case("jacobi2d_316", 3, timeout)
    rows.append(
        row(
            1,
            "baseline: mfpt method='jacobi'",
            "316^2",
            ci,
            ji,
            "(previous method)",
            rel_err(jac, ref),
            "max rel diff vs spsolve",
            ci,
            ji,
            "peer column = the previous 'iterative' (Jacobi)",
        )
    )
    mu3, ci3 = run_case("mfpt3d_46", 5, timeout)
    if quick:
        rows.append(
            row(
                1,
                "mfpt 3D open, slip 0.1",
                "46^3",
                ci3,
                None,
                "< 2 s",
                None,
                "",
                ci3,
                None,
                "spsolve (598 s measured) in full mode",
            )
        )
    else:
        ref3, pi3 = run_case("spsolve3d_46", 1, max(timeout, 1800))
        rows.append(
            row(
                1,
                "mfpt 3D open, slip 0.1",
                "46^3",
                ci3,
                pi3,
                "< 2 s",
                rel_err(mu3, ref3),
                "max rel diff vs spsolve",
                ci3,
                pi3,
            )
        )
        mu6, ci6 = run_case("mfpt2d_1000", 3, timeout)
        ref6, pi6 = run_case("spsolve2d_1000", 1, timeout)
        rows.append(
            row(
                1,
                "mfpt 2D open, slip 0.1",
                "1000^2",
                ci6,
                pi6,
                "< 10 s, < 4 GB",
                rel_err(mu6, ref6),
                "max rel diff vs spsolve",
                ci6,
                pi6,
            )
        )
        mu7, ci7 = run_case("mfpt3d_100", 3, timeout)
        rows.append(
            row(
                1,
                "mfpt 3D open, slip 0.1",
                "100^3",
                ci7,
                None,
                "< 30 s",
                None,
                "",
                ci7,
                None,
                "no AMG peer installed",
            )
        )
    v, vi_i = run_case("vi_100", 5, timeout)
    vstar, _ = run_case("vstar_100", 1, timeout)
    vp, pi = run_case("pymdptoolbox_100", 3, timeout)
    rows.append(
        row(
            2,
            "value_iteration, gamma 0.99, tol 1e-6",
            "100^2",
            vi_i,
            pi,
            ">= 10x pymdptoolbox, same answer",
            abs_err(v, vp),
            "max |V - V_peer|",
            vi_i,
            dict(
                pi or {},
                err_vs_vstar=abs_err(vp, vstar),
                contender_err_vs_vstar=abs_err(v, vstar),
            ),
        )
    )
    if not quick:
        v6, i6 = run_case("vi_1000", 1, max(timeout, 1800))
        rows.append(
            row(
                2,
                "value_iteration, gamma 0.99, tol 1e-6",
                "1000^2",
                i6,
                None,
                "< 60 s",
                None,
                "",
                i6,
                None,
            )
        )
    rows += mfpt_vi_rows(quick, timeout)
    return rows


def mfpt_vi_rows(quick, timeout):
    """mfpt_vi against value_iteration, both timed in one fresh process per case
    (benchmarks/vi_speed.py: open grids, gamma 0.99, tol 1e-6; --quick: up to
    10^5 states). ratio = value_iteration s / mfpt_vi s: >= 1 is the goal."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import vi_speed

    rows = []
    for dim, side, slip, repeats in vi_speed.QUICK if quick else vi_speed.FULL:
        r = vi_speed.run_child(dim, side, slip, repeats, max(timeout, 1800), ENV)
        size = f"{side}^{dim}"
        if "error" in r:
            c = p = None
            info = r
        else:
            c = r["solvers"]["mfpt_vi"]
            p = r["solvers"]["value_iteration"]
            c = dict(c, peak_rss_mb=r["peak_rss_mb"])
            info = {k: v for k, v in r.items() if k != "solvers"}
        target = "<= value_iteration s, fewer sweeps"
        if side**dim >= 10**6:
            target += "; < 60 s"
        note = ""
        if c is not None:
            note = f"sweeps {c['sweeps']} vs {p['sweeps']}"
        rows.append(
            row(
                2,
                f"mfpt_vi vs value_iteration, slip {slip:g}",
                size,
                c,
                p,
                target,
                r.get("max_dv"),
                "max |V - V_value_iteration|",
                dict(info, mfpt_vi=c),
                p,
                note,
            )
        )
    return rows


def _load(rel):
    path = ROOT / rel
    return (json.loads(path.read_text()), rel) if path.exists() else (None, rel)


def _per_million(rate):
    """Seconds per 10^6 updates of a rate, as a timing dict for `row`."""
    return None if not rate else {"median_s": 1e6 / rate}


def learner_rows():
    """Goals 3-5 from the result files of the learner benchmarks (they run for
    tens of minutes, so perf.py reads them instead of rerunning them). Rates are
    shown as seconds per 10^6 updates, so `ratio` = peer s / ours s throughout."""
    rows = []
    lj, lsrc = _load("results/benchmarks/learners.json")
    p2 = (lj or {}).get("part2") or {}
    rows.append(
        row(
            3,
            "Q-learning s/10^6 updates vs numba loop",
            f"{p2.get('states', '-')} st",
            _per_million(p2.get("jax_single")),
            _per_million(p2.get("numba_single")),
            ">= 0.5 (50 % of numba's updates/s)",
            None,
            "",
            {"source": lsrc, "fast_cpu_loops": (lj or {}).get("fast_cpu_loops")},
            None,
            f"from {lsrc}" if lj else f"run benchmarks/learners.py ({lsrc} missing)",
        )
    )
    sj, ssrc = _load("results/benchmarks/sharding.json")
    if sj:
        one, many = sj["runs"][0], sj["runs"][-1]
        for alg, m in many["by_algorithm"].items():
            single = one["by_algorithm"][alg]
            rows.append(
                row(
                    3 if alg == "q_learning" else 5,
                    f"{alg} {sj['batch']}-seed batch, {many['devices']} dev vs 1 seed",
                    f"{many['states']} st",
                    _per_million(m["batch_updates_per_s"]),
                    _per_million(single["single_updates_per_s"]),
                    ">= 1 (batch per update not slower); both cores used",
                    None,
                    "",
                    {"source": ssrc, "batch": m, "one_device_batch": single},
                    None,
                    f"{m['speedup_vs_one_device']:.2f}x the same batch on 1 device; "
                    f"from {ssrc}",
                )
            )
    else:
        rows.append(
            row(
                5,
                "sweeps sharded over devices",
                "-",
                None,
                None,
                "",
                None,
                "",
                None,
                None,
                f"run benchmarks/sharding.py ({ssrc} missing)",
            )
        )
    rj, rsrc = _load("results/reproduce_2d_summary.json")
    summary = (rj or {}).get("summary", [])
    med = {(r["algorithm"], r["num_states"]): r for r in summary}
    pairs = (("q_learning", "mfpt_q"), ("dyna_q", "mfpt_dyna"))
    pairs += (("q_learning", "mfpt_q_sized"), ("dyna_q", "mfpt_dyna_sized"))
    for base, var in pairs:
        sizes = sorted(n for a, n in med if a == var and (base, n) in med)
        for n in sizes:
            b, v = med[(base, n)], med[(var, n)]
            rows.append(
                row(
                    4,
                    f"{var} compute to optimal vs {base}",
                    f"{n} st",
                    {"median_s": v["compute_time_s"]},
                    {"median_s": b["compute_time_s"]},
                    ">= 1 (variant no slower), medians of 8 seeds",
                    None,
                    "",
                    {
                        "source": rsrc,
                        "iterations": v["iterations_to_optimal"],
                        "converged": v.get("converged"),
                    },
                    {
                        "iterations": b["iterations_to_optimal"],
                        "converged": b.get("converged"),
                    },
                    f"iterations {v['iterations_to_optimal']:.3g} vs "
                    f"{b['iterations_to_optimal']:.3g}; from {rsrc}",
                )
            )
    if not summary:
        rows.append(
            row(
                4,
                "MFPT variants' compute vs baselines",
                "-",
                None,
                None,
                "",
                None,
                "",
                None,
                None,
                f"run benchmarks/reproduce_2d.py ({rsrc} missing)",
            )
        )
    return rows


def fmt(x, spec):
    width = int(spec.split(".")[0]) if spec[0].isdigit() else 0
    return "-".rjust(width) if x is None else format(x, spec)


def table(rows):
    head = (
        f"{'goal':>4} {'what':40} {'size':>7} {'ours s':>8} {'peer s':>8} "
        f"{'ratio':>7} {'accuracy':>9} {'MB ours':>8} {'MB peer':>8}  target"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        err = r["contender"].get("error") if isinstance(r["contender"], dict) else None
        lines.append(
            f"{r['goal']:>4} {r['what'][:40]:40} {r['size']:>7} "
            f"{fmt(r['contender_s'], '8.3f')} {fmt(r['peer_s'], '8.3f')} "
            f"{fmt(r['peer_over_contender'], '7.1f')} {fmt(r['accuracy'], '9.1e')} "
            f"{fmt(r['contender_peak_mb'], '8.0f')} {fmt(r['peer_peak_mb'], '8.0f')}"
            f"  {r['target']}"
            + (f"  [{err}]" if err else "")
            + (f"  ({r['note']})" if r["note"] else "")
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="10^4..10^5 rows only")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--timeout", type=int, default=900, help="seconds per case")
    p.add_argument(
        "--xla-loops",
        action="store_true",
        help="raise XLA:CPU's small-while-loop limit in every child (as "
        "mfpt_jax.agents.fast_cpu_loops does; opt-in, not the library default)",
    )
    p.add_argument(
        "--reuse",
        action="store_true",
        help="keep the goal 1-2 rows of the existing --out file and only reread "
        "the learner benchmarks' result files (goals 3-5)",
    )
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--child-out", help=argparse.SUPPRESS)
    p.add_argument("--repeats", type=int, default=3, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        return child(a.child, a.repeats, a.child_out)
    sys.path.insert(0, str(ROOT))
    import jax

    if a.xla_loops:
        flags = ENV.get("XLA_FLAGS", "") + f" {XLA_LOOPS}1000000000"
        ENV["XLA_FLAGS"] = flags.strip()
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    if a.reuse:
        before = json.loads(Path(a.out).read_text())
        solver_rows = [r for r in before["rows"] if r["goal"] in (1, 2)]
        meta_before = before["meta"]
    else:
        solver_rows, meta_before = goal_rows(a.quick, a.timeout), None
    rows = solver_rows + learner_rows()
    meta = {
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "quick": a.quick,
        "seconds": time.perf_counter() - t0,
        "xla_flags": ENV.get("XLA_FLAGS", ""),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "note": "shared 2-core machine, other jobs running: compare within a run",
    }
    if meta_before is not None:  # the solver rows' own run
        meta = dict(meta_before, learner_rows_reread=meta["date"])
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(table(rows))
    print(
        f"\njax {meta['jax']} on {meta['device']}, load average "
        f"{load0[0]:.1f} -> {meta['load_average_end'][0]:.1f}, "
        f"{meta['seconds']:.0f} s; written to {out}"
    )


if __name__ == "__main__":
    main()
