"""Results files: reading never writes, only the writer repairs, bad rows are named,
read-only files load, concurrent sweeps split the work, keys cover dtype/version."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from readonly import read_only_fixture  # noqa: F401  (the read_only fixture)
from standin_learner import make_fns

from mfpt_jax import cli
from mfpt_jax import experiments as ex
from mfpt_jax.experiments import sweep as sweep_module

TESTS = Path(__file__).parent
ROW = b'{"key": "a", "seed": %d, "v": %d}\n'


def _rows(*seeds) -> bytes:
    return b"".join(ROW % (s, 10 * s) for s in seeds)


def test_loading_a_torn_last_line_warns_skips_it_and_leaves_the_file_alone(tmp_path):
    path = tmp_path / "r.jsonl"
    blob = _rows(0, 1) + b'{"key": "a", "seed": 2, "v"'
    path.write_bytes(blob)
    before = os.stat(path).st_mtime_ns
    with pytest.warns(ex.ResultsWarning, match=r"r\.jsonl: line 3 is truncated"):
        rows = ex.ResultsFile(path).load()
    assert [r["seed"] for r in rows] == [0, 1]
    assert path.read_bytes() == blob and os.stat(path).st_mtime_ns == before
    assert not (tmp_path / "r.jsonl.fragments").exists()


def test_a_whole_last_row_without_its_newline_is_kept_and_the_writer_ends_it(tmp_path):
    path = tmp_path / "r.jsonl"
    blob = _rows(0) + b'{"key": "a", "seed": 1, "v": 10}'
    path.write_bytes(blob)
    assert [r["seed"] for r in ex.ResultsFile(path).load()] == [0, 1]
    assert path.read_bytes() == blob  # reading did not add the newline
    ex.ResultsFile(path).append([{"key": "a", "seed": 2, "v": 20}])
    lines = path.read_bytes().splitlines()
    assert [json.loads(x)["seed"] for x in lines] == [0, 1, 2]
    assert path.read_bytes().startswith(blob + b"\n")


def test_the_writer_moves_a_torn_line_to_the_fragments_file_and_keeps_every_row(
    tmp_path,
):
    path = tmp_path / "r.jsonl"
    torn = b'{"key": "a", "seed": 2, "v"'
    path.write_bytes(_rows(0, 1) + torn)
    ex.ResultsFile(path).append([{"key": "b", "seed": 5}])
    assert (tmp_path / "r.jsonl.fragments").read_bytes() == torn + b"\n"
    assert path.read_bytes().startswith(_rows(0, 1))
    rows = ex.ResultsFile(path).load()
    assert [(r["key"], r["seed"]) for r in rows] == [("a", 0), ("a", 1), ("b", 5)]


@pytest.mark.parametrize(
    "line,match",
    [
        (b"42", "not a results row"),
        (b"{}", "needs a str 'key' and an int 'seed'"),
        (b'{"key": 3, "seed": 0}', "needs a str 'key'"),
        (b'{"key": "a", "seed": "0"}', "int 'seed'"),
        (b'{"schema": "other/2", "key": "a", "seed": 0}', "schema 'other/2'"),
        (b"not json", "not valid JSON"),
    ],
)
def test_lines_that_are_not_results_rows_are_errors_naming_file_and_line(
    tmp_path, line, match
):
    path = tmp_path / "r.jsonl"
    path.write_bytes(_rows(0) + line + b"\n" + _rows(1))
    with pytest.raises(ex.ResultsFormatError, match=match) as e:
        ex.ResultsFile(path).load()
    assert isinstance(e.value, ValueError) and f"{path}: line 2" in str(e.value)


def test_the_cli_reports_a_foreign_results_file_in_one_line_with_exit_2(
    tmp_path, capsys
):
    path = tmp_path / "r.jsonl"
    path.write_text('{"runs": []}\n')
    assert cli.main(["plot", str(path), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "line 1" in err and "Traceback" not in err


def test_a_results_file_in_a_read_only_folder_loads_and_plots(
    tmp_path, read_only, capsys
):
    data = tmp_path / "data"
    cells = ex.grid(
        ["q_learning", "mfpt_q"],
        [ex.random_grid((3 + i, 4), density=0.0) for i in range(2)],
        range(2),
        max_iterations=10**6,
        eval_every=100,
    )
    ex.run_sweep(cells, data / "r.jsonl", progress=False, fns=make_fns())
    with open(data / "r.jsonl", "ab") as f:  # and a torn tail, which is skipped
        f.write(b'{"key": "x", "se')
    before = (data / "r.jsonl").read_bytes()
    read_only(data)
    with pytest.warns(ex.ResultsWarning):
        assert len(ex.ResultsFile(data / "r.jsonl").load()) == 8
    out = tmp_path / "plots"
    with pytest.warns(ex.ResultsWarning):
        assert cli.main(["plot", str(data / "r.jsonl"), "--out", str(out)]) == 0
    assert (out / "summary.csv").exists()
    with pytest.warns(ex.ResultsWarning):
        assert cli.main(["summary", str(data / "r.jsonl"), "--format", "csv"]) == 0
    assert "mfpt_q" in capsys.readouterr().out
    assert (data / "r.jsonl").read_bytes() == before


# -- what the key covers ----------------------------------------------------------


def test_cell_keys_change_with_dtype_and_library_version(monkeypatch):
    (cell,) = ex.grid(["mfpt_q"], [ex.random_grid((3, 4))], [0], max_iterations=9,
                      eval_every=3)  # fmt: skip
    f64 = ex.Cell(**{**cell.__dict__, "dtype": "float64"})
    default = cell.key
    assert cell.config()["dtype"] == sweep_module.effective_dtype()
    if sweep_module.effective_dtype() == "float32":  # JAX without x64
        assert f64.config()["dtype"] == "float32" and f64.key == default
    monkeypatch.setattr(sweep_module, "library_version", lambda: "99.0")
    assert cell.key != default and cell.config()["version"] == "99.0"


_RUN = textwrap.dedent("""
    import json, os, sys, time
    sys.path.insert(0, {tests!r})
    from standin_learner import make_fns
    from mfpt_jax import experiments as ex
    path, log, go, sleep, n = sys.argv[1:6]
    open(go + "." + str(os.getpid()), "w").close()   # ready
    while not os.path.exists(go):
        time.sleep(0.01)
    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(int(n))]
    cells = ex.grid(["q_learning", "mfpt_q"], envs, range(2),
                    max_iterations=10**6, eval_every=100)
    ex.run_sweep(cells, path, progress=False, fns=make_fns(float(sleep), log=log),
                 poll_s=0.05)
""")


def _start(tmp_path, sleep, n, env=None, go_now=False):
    script = tmp_path / "run.py"
    script.write_text(_RUN.format(tests=str(TESTS)))
    go = tmp_path / "go"
    if go_now:
        go.touch()
    args = [sys.executable, str(script), str(tmp_path / "r.jsonl")]
    args += [str(tmp_path / "calls.log"), str(go), str(sleep), str(n)]
    return subprocess.Popen(
        args,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _calls(tmp_path):
    p = tmp_path / "calls.log"
    if not p.exists():
        return []
    return [json.loads(x) for x in p.read_text().splitlines()]


def _go_when_ready(tmp_path, procs):
    deadline = time.monotonic() + 120
    while len(list(tmp_path.glob("go.*"))) < len(procs):
        assert time.monotonic() < deadline, "the sweeps did not start"
        assert all(p.poll() is None for p in procs), procs[0].stderr.read()
        time.sleep(0.02)
    (tmp_path / "go").touch()


def _stored(tmp_path):
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    return [(json.loads(x)["key"], json.loads(x)["seed"]) for x in lines]


@pytest.mark.slow
def test_two_concurrent_sweeps_split_the_cells_and_survive_a_kill_9(tmp_path):
    n_sizes, seeds = 8, 2
    a = _start(tmp_path, 0.3, n_sizes)
    b = _start(tmp_path, 0.3, n_sizes)
    _go_when_ready(tmp_path, [a, b])
    deadline = time.monotonic() + 120
    while sum(c["pid"] == a.pid for c in _calls(tmp_path)) < 3:
        assert time.monotonic() < deadline and a.poll() is None
        time.sleep(0.01)
    os.kill(a.pid, signal.SIGKILL)
    a.wait()
    _, err = b.communicate(timeout=120)
    assert b.returncode == 0, err
    stored = _stored(tmp_path)
    assert len(stored) == len(set(stored)) == 2 * n_sizes * seeds
    calls = _calls(tmp_path)
    by_cell = {}
    for c in calls:
        by_cell.setdefault((c["algorithm"], c["S"]), []).append(c["pid"])
    assert len(by_cell) == 2 * n_sizes
    twice = {k: v for k, v in by_cell.items() if len(v) > 1}
    # only the cell in flight when A was killed ran again, and B redid it
    assert len(twice) <= 1 and all(v == [a.pid, b.pid] for v in twice.values())
    assert {a.pid, b.pid} <= {c["pid"] for c in calls}  # both did work
    # a rerun finds everything done
    c = _start(tmp_path, 0.0, n_sizes, go_now=True)
    _, err = c.communicate(timeout=120)
    assert c.returncode == 0, err
    assert len(_calls(tmp_path)) == len(calls) and _stored(tmp_path) == stored


def test_a_stale_claim_of_a_dead_process_is_taken_over(tmp_path):
    claims = ex.Claims(tmp_path / "r.jsonl")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    os.makedirs(claims.dir)
    rec = {"pid": dead.pid, "host": claims.host, "ticks": None}
    (Path(claims.dir) / "k").write_text(json.dumps(rec))
    assert claims.is_stale("k") and claims.try_claim("k")
    assert claims.owner("k")["pid"] == os.getpid()
    other = ex.Claims(tmp_path / "r.jsonl")
    other.pid = os.getppid()  # a live process on this host
    assert not other.try_claim("k")  # we are alive: no takeover
    claims.release("k")
    assert claims.owner("k") is None


def test_a_float64_rerun_does_not_count_float32_rows_as_done(tmp_path):
    envs = {**os.environ, "JAX_ENABLE_X64": "0"}
    p = _start(tmp_path, 0.0, 1, env=envs, go_now=True)
    assert p.wait(timeout=120) == 0, p.stderr.read()
    envs["JAX_ENABLE_X64"] = "1"
    p = _start(tmp_path, 0.0, 1, env=envs, go_now=True)
    assert p.wait(timeout=120) == 0, p.stderr.read()
    rows = ex.ResultsFile(tmp_path / "r.jsonl").load()
    assert sorted(r["dtype"] for r in rows) == ["float32"] * 4 + ["float64"] * 4
    assert {r["x64"] for r in rows} == {False, True}
    assert len(_calls(tmp_path)) == 4  # 2 cells x 2 dtypes
    import jax

    import mfpt_jax

    assert all(
        r["version"] == mfpt_jax.__version__ and r["jax_version"] == jax.__version__
        for r in rows
    )
