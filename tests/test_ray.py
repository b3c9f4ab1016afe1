"""Sweeps on Ray: one real local Ray instance (2 CPUs, loopback) for the module."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import jax
import pytest
from standin_learner import expected_iterations, make_fns

from mfpt_jax import _cli_ray, cli
from mfpt_jax import experiments as ex

TESTS = Path(__file__).parent
ROOT = TESTS.parent
# fields that differ between two runs of the same cell (clocks, batching, host)
RUN_FIELDS = {"compute_time_s", "batch_wall_s", "batch_size", "finished", "host"}


@pytest.fixture(scope="module")
def ray_address():
    pytest.importorskip("ray")
    import ray

    from mfpt_jax.experiments import ray_sweep

    saved = os.environ.get("PYTHONPATH")
    # workers import the stand-in learner (and this checkout's package)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(TESTS), str(ROOT), saved) if p
    )
    try:
        ctx = ray_sweep.start_local(num_cpus=2, object_store_memory=80 * 2**20)
        yield ctx.address_info["gcs_address"]
    finally:
        ray.shutdown()
        if saved is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = saved


def _executor(**kw):
    from mfpt_jax.experiments.ray_sweep import RayExecutor

    return RayExecutor(**kw)


def _standin_cells(n, seeds=range(4), algorithms=("q_learning", "mfpt_q")):
    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(n)]
    return ex.grid(algorithms, envs, seeds, max_iterations=10**6, eval_every=100)


def _lines(path):
    return [json.loads(ln) for ln in Path(path).read_text().splitlines()]


def _calls(log):
    if not Path(log).exists():
        return []
    return [json.loads(ln) for ln in Path(log).read_text().splitlines()]


def _assert_standin_rows(rows):
    for r in rows:
        assert r["iterations_to_optimal"] == expected_iterations(
            r["seed"], r["num_states"]
        )
        assert r["curve_iterations"] == [100, 200] and r["curve_gap"] == [5.0, 0.0]


def _mixed_fns():
    """The real learner for mfpt_q cells, the stand-in for the others."""
    AgentConfig, standin, time_train = make_fns()

    def train_batch(keys, mdp, cfg, **kw):
        from mfpt_jax import agents

        if cfg.algorithm != "mfpt_q":
            return standin(keys, mdp, cfg, **kw)
        v_star = agents.optimal_values(mdp)
        return agents.train_batch(keys, mdp, cfg, v_star=v_star, **kw)

    return AgentConfig, train_batch, time_train


@pytest.mark.slow  # compiles the real learner twice (here and in a worker)
def test_ray_sweep_stores_the_rows_of_the_local_sweep_bitwise(ray_address, tmp_path):
    real = ex.grid(
        ["mfpt_q"],
        [ex.random_grid((3, 4), density=0.0)],
        range(4),
        max_iterations=3000,
        eval_every=50,
        timing_repeats=0,
    )
    cells = real + _standin_cells(3, algorithms=("q_learning", "dyna_q"))
    local = ex.run_sweep(cells, tmp_path / "local.jsonl", fns=_mixed_fns())
    # two CPUs a task: the real cell's seeds split over 2 JAX devices, 2 a task
    run = _executor(cpus_per_task=2, seeds_per_task=2)
    rows = ex.run_sweep(
        cells, tmp_path / "ray.jsonl", progress=False, fns=_mixed_fns(), executor=run
    )
    assert len(rows) == len(_lines(tmp_path / "ray.jsonl")) == len(cells) * 4
    assert {t["devices"] for t in run.tasks} == {2}
    assert len(run.tasks) == 2 * len(cells) and run.appended_rows == len(rows)
    want = {(r["key"], r["seed"]): r for r in local}
    got = {(r["key"], r["seed"]): r for r in rows}
    assert got.keys() == want.keys()
    for ident, r in got.items():
        same = {k: v for k, v in r.items() if k not in RUN_FIELDS}
        assert same == {k: v for k, v in want[ident].items() if k not in RUN_FIELDS}
    learned = [r for r in rows if r["algorithm"] == "mfpt_q"]
    assert len(learned) == 4 and all(r["converged"] for r in learned)
    _assert_standin_rows([r for r in rows if r["algorithm"] != "mfpt_q"])


_DRIVER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from standin_learner import make_fns
    from mfpt_jax import experiments as ex
    from mfpt_jax.experiments.ray_sweep import RayExecutor
    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(8)]
    cells = ex.grid(["q_learning", "mfpt_q"], envs, range(4),
                    max_iterations=10**6, eval_every=100)
    fns = make_fns(sleep=float(sys.argv[3]), log=sys.argv[2])
    ex.run_sweep(cells, sys.argv[1], fns=fns, executor=RayExecutor({address!r}))
""")


@pytest.mark.slow  # a second Python process joins the instance
def test_a_ray_driver_killed_mid_sweep_resumes_with_every_row_once(
    ray_address, tmp_path
):
    path, log = tmp_path / "r.jsonl", tmp_path / "calls.jsonl"
    script = tmp_path / "driver.py"
    script.write_text(_DRIVER.format(tests=str(TESTS), address=ray_address))
    x64 = "1" if jax.config.jax_enable_x64 else "0"  # the rerun's: same keys
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path), str(log), "0.4"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "JAX_ENABLE_X64": x64},
    )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and len(path.read_bytes().splitlines()) >= 8:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = ex.ResultsFile(path).load()
    assert 8 <= len(before) < 64, "the driver must be cut off mid-sweep"
    cells = _standin_cells(8)
    rerun = tmp_path / "rerun.jsonl"
    rows = ex.run_sweep(
        cells, path, progress=False, fns=make_fns(log=rerun), executor=_executor()
    )
    idents = [(r["key"], r["seed"]) for r in _lines(path)]
    assert len(idents) == len(set(idents)) == 8 * 2 * 4 == len(rows)
    _assert_standin_rows(rows)
    # the rerun computed exactly the seeds that were missing
    ran = {(c["algorithm"], c["S"], s) for c in _calls(rerun) for s in c["seeds"]}
    stored = {(r["algorithm"], r["num_states"], r["seed"]) for r in rows}
    kept = {(r["algorithm"], r["num_states"], r["seed"]) for r in before}
    assert not kept & ran and ran | kept == stored


def _killing_fns(marker, log, num_states):
    """The stand-in, but a cell of `num_states` states SIGKILLs its own worker
    process the first time (while `marker` does not exist)."""
    AgentConfig, standin, time_train = make_fns(log=log)

    def train_batch(keys, mdp, cfg, **kw):
        if mdp.num_states == num_states and not os.path.exists(marker):
            open(marker, "w").close()
            os.kill(os.getpid(), signal.SIGKILL)
        return standin(keys, mdp, cfg, **kw)

    return AgentConfig, train_batch, time_train


def test_a_worker_killed_mid_task_is_retried_and_no_row_is_lost_or_doubled(
    ray_address, tmp_path
):
    assert ray_address.startswith("127.0.0.1:"), "the local instance is loopback only"
    path, marker, log = tmp_path / "r.jsonl", tmp_path / "killed", tmp_path / "l"
    cells = _standin_cells(3, algorithms=("mfpt_q",))
    fns = _killing_fns(str(marker), str(log), num_states=4 * 4)
    run = _executor(max_retries=2)
    rows = ex.run_sweep(cells, path, progress=False, fns=fns, executor=run)
    assert marker.exists(), "the worker must have been killed once"
    idents = [(r["key"], r["seed"]) for r in _lines(path)]
    assert len(idents) == len(set(idents)) == 3 * 4 == len(rows)
    _assert_standin_rows(rows)
    assert not any(t["error"] for t in run.tasks) and len(run.tasks) == 3
    # the killed attempt died before logging; its retry ran in another process
    assert sorted(c["S"] for c in _calls(log)) == [12, 16, 20]


def test_a_failing_cell_is_reported_not_retried_and_the_others_are_stored(
    ray_address, tmp_path, capsys
):
    from mfpt_jax.experiments.ray_sweep import SweepError

    path, log = tmp_path / "r.jsonl", tmp_path / "calls.jsonl"
    AgentConfig, standin, time_train = make_fns(log=str(log))

    def train_batch(keys, mdp, cfg, **kw):
        out = standin(keys, mdp, cfg, **kw)  # logs the call
        if mdp.num_states == 16 and cfg.algorithm == "q_learning":
            raise ValueError("alpha must lie in (0, 1], got 7")
        return out

    cells = _standin_cells(3)
    fns = (AgentConfig, train_batch, time_train)
    with pytest.raises(SweepError, match="q_learning on 4x4 random") as info:
        ex.run_sweep(cells, path, progress=False, fns=fns, executor=_executor())
    (failure,) = info.value.failures
    assert failure["error"] == "ValueError: alpha must lie in (0, 1], got 7"
    assert "alpha must lie in (0, 1], got 7" in capsys.readouterr().err
    stored = {(r["algorithm"], r["num_states"]) for r in info.value.rows}
    assert len(info.value.rows) == len(_lines(path)) == 5 * 4
    assert ("q_learning", 16) not in stored and len(stored) == 5
    bad = [c for c in _calls(log) if c["S"] == 16 and c["algorithm"] == "q_learning"]
    assert len(bad) == 1, "an error raised by the task is not retried"


def test_a_cell_another_sweep_holds_is_left_to_it_and_not_computed_again(
    ray_address, tmp_path
):
    path, log = tmp_path / "r.jsonl", tmp_path / "calls.jsonl"
    cells = _standin_cells(3, algorithms=("mfpt_q",))
    other = cells[1]
    claims = ex.Claims(path)
    assert claims.try_claim(other.key)  # a live process (this one) holds it

    def other_sweep():  # stores the cell, then lets go of it, as sweeps do
        time.sleep(1.0)
        ex.ResultsFile(path).append(ex.run_cell(other, fns=make_fns()))
        claims.release(other.key)

    thread = threading.Thread(target=other_sweep)
    thread.start()
    try:
        rows = ex.run_sweep(
            cells, path, progress=False, fns=make_fns(log=log), executor=_executor()
        )
    finally:
        thread.join()
    idents = [(r["key"], r["seed"]) for r in _lines(path)]
    assert len(idents) == len(set(idents)) == 3 * 4 == len(rows)
    assert sorted(c["S"] for c in _calls(log)) == [12, 20], "cell 16 not rerun"


@pytest.mark.slow  # ~70 s: the CLI's real learner compiled in the Ray workers
def test_cli_sweep_with_ray_stores_every_cell_and_rerun_skips_them(
    ray_address, tmp_path, capsys
):
    path = tmp_path / "r.jsonl"
    argv = ["sweep", "--sizes", "3x3", "--algorithms", "q_learning", "--seeds", "2"]
    argv += ["--max-iterations", "2000", "--eval-every", "50"]
    argv += ["--timing-repeats", "0", "--results", str(path), "--quiet"]
    assert cli.main([*argv, "--ray", ray_address]) == 0
    rows = _lines(path)
    assert sorted(r["seed"] for r in rows) == [0, 1]
    for r in rows:
        assert (r["algorithm"], r["max_iterations"], r["eval_every"]) == (
            "q_learning",
            2000,
            50,
        )
        assert r["converged"] or r["iterations"] == 2000
        assert r["curve_iterations"] and all(i % 50 == 0 for i in r["curve_iterations"])
    assert cli.main([*argv, "--ray", ray_address]) == 0
    assert len(_lines(path)) == 2


def test_ray_flags_are_checked_before_any_compute_and_the_core_needs_no_ray(
    tmp_path, capsys
):
    base = ["sweep", "--sizes", "3x3", "--results", str(tmp_path / "r.jsonl")]
    for bad, name in [
        (["--ray", "nohost"], "--ray"),
        (["--ray", "h:70000"], "--ray"),
        (["--ray-cpus", "2"], "--ray-cpus"),
        (["--ray", "auto", "--ray-cpus", "2"], "--ray-cpus"),
    ]:
        try:
            status = cli.main([*base, *bad])
        except SystemExit as e:  # argparse's own errors
            status = e.code
        err = capsys.readouterr().err
        assert status == 2 and name in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.jsonl").exists()
    flags = ["--ray", "--ray-cpus", "3", "--ray-seeds-per-task", "2", "--ray-gpus"]
    args = cli.build_parser().parse_args([*base, *flags, "0.5", "--cpu-devices", "2"])
    run = _cli_ray.from_cli_args(args)
    assert (run.address, run.num_cpus, run.cpus_per_task) == (None, 3, 2)
    assert (run.seeds_per_task, run.gpus_per_task, run.max_retries) == (2, 0.5, 3)
    # Without ray: the package and CLI import, and --ray names the extra.
    code = textwrap.dedent("""
        import sys
        sys.modules["ray"] = None  # import ray fails
        import mfpt_jax, mfpt_jax.experiments, mfpt_jax.cli
        from mfpt_jax.experiments import ray_sweep
        assert "ray" not in [m.split(".")[0] for m in sys.modules if sys.modules[m]]
        try:
            ray_sweep.RayExecutor()
        except ImportError as e:
            print("ImportError:", e)
        sys.exit(mfpt_jax.cli.main(sys.argv[1:]))
    """)
    out = subprocess.run(
        [sys.executable, "-c", code, *base, "--ray"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert "ImportError: sweeps on Ray need the 'ray' extra" in out.stdout, out.stderr
    assert "mfpt-jax[ray]" in out.stdout
    assert out.returncode == 2 and "mfpt-jax[ray]" in out.stderr
