"""The command line fails before any compute, takes every AgentConfig field as a
flag, runs sweep files, writes JSON to stdout and summaries in four formats."""

from __future__ import annotations

import csv
import dataclasses
import io
import json

import numpy as np
import pytest
from readonly import read_only_fixture  # noqa: F401  (the read_only fixture)
from standin_learner import expected_iterations, make_fns

from mfpt_jax import _cliargs, agents, cli
from mfpt_jax import experiments as ex
from mfpt_jax.experiments import progress as progress_module
from mfpt_jax.experiments import sweep as sweep_module


@pytest.fixture
def no_compute(monkeypatch):
    """Any training run fails the test: checks must come first."""

    def boom(*a, **k):
        raise AssertionError("computed before the command line was checked")

    monkeypatch.setattr(agents, "train_batch", boom)
    monkeypatch.setattr(agents, "time_train", boom)
    monkeypatch.setattr(sweep_module, "_default_fns", boom)


@pytest.fixture
def standin(monkeypatch):
    """The stand-in learner behind `train` and `sweep`; records train configs."""
    _, train_batch, time_train = make_fns()
    seen = {"cfgs": [], "timed": [], "gammas": []}

    def tb(keys, mdp, cfg, progress=False, **kw):  # the stand-in draws no bar
        seen["cfgs"].append(cfg)
        seen["gammas"].append(float(mdp.gamma))
        return train_batch(keys, mdp, cfg, **kw)

    def tt(key, mdp, cfg, *, iterations, start, target, repeats):
        seen["timed"].append(repeats)
        return time_train(key, mdp, cfg, start=start, target=target,
                          iterations=iterations, repeats=repeats)  # fmt: skip

    monkeypatch.setattr(agents, "train_batch", tb)
    monkeypatch.setattr(agents, "time_train", tt)
    monkeypatch.setattr(sweep_module, "_default_fns", make_fns)
    return seen


def _usage_error(capsys, argv, *words):
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


def test_output_paths_are_checked_before_any_compute(
    tmp_path, capsys, no_compute, read_only
):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    locked = tmp_path / "locked"
    locked.mkdir()
    read_only(locked)
    f, d = str(tmp_path / "a_file"), str(tmp_path / "a_dir")
    train = ["train", "--size", "4x4"]
    sweep = ["sweep", "--sizes", "4x4"]
    cases = [
        (train + ["--json", str(tmp_path / "missing" / "t.json")], "--json", "missing"),
        (train + ["--json", d], "--json", "is a folder"),
        (train + ["--json", str(locked / "t.json")], "--json", "cannot create"),
        (sweep + ["--results", d], "--results", "is a folder"),
        (sweep + ["--results", ""], "--results", "empty"),
        (sweep + ["--results", f + "/r.jsonl"], "--results", "is a file"),
        (sweep + ["--results", str(locked / "sub" / "r.jsonl")], "cannot create"),
        (["plot", f, "--out", f], "--out", "is a file"),
        (["plot", f, "--out", str(locked)], "--out", "cannot write"),
        (["demo", "--out", f], "--out", "is a file"),
        (["demo", "--out", str(locked / "demo")], "--out", "cannot create"),
        (["train", "--map", str(tmp_path / "nomap.txt")], "--map", "no such file"),
        (["train", "--map", d], "--map", "is a folder"),
        (sweep + ["--config", d], "--config", "is a folder"),
    ]
    for argv, *words in cases:
        _usage_error(capsys, argv, *words)


@pytest.mark.parametrize(
    "argv,words",
    [
        (["sweep", "--sizes", "4x4", "--timing-repeats", "-1"], ["--timing-repeats"]),
        (["train", "--timing-repeats", "x"], ["--timing-repeats"]),
        (["sweep", "--sizes", ""], ["--sizes", "10x10,20x20"]),
        (["sweep", "--sizes", ","], ["--sizes"]),
        (["sweep"], ["--sizes", "--config", "--movingai", "--dyna-maze", "--gym"]),
        (["sweep", "--sizes", "4x4", "--dyna-maze", "2"], ["--sizes", "not both"]),
        (["train", "--movingai", "nope.map"], ["--movingai nope.map", "no such file"]),
        (["train", "--movingai", "arena.map:arena.map.scen:x"], ["MAP[:SCEN[:I]]"]),
        (["train", "--movingai", "arena.map:arena.map.scen:999"], ["scenario", "999"]),
        (["train", "--dyna-maze", "0"], ["--dyna-maze", "positive"]),
        (["train", "--dyna-maze", "2", "--gym", "Taxi-v3"], ["not allowed"]),
        (["train", "--map", "m.txt", "--movingai", "arena.map"], ["not allowed"]),
        (["train", "--gym", "FrozenLake-v1", "--slip", "0.1"], ["--slip", "--gym"]),
        (["train", "--gym", "NoSuchWorld-v0"], ["--gym NoSuchWorld-v0"]),
        (["demo", "--dyna-maze", "1", "--movingai", "arena.map"], ["not allowed"]),
        (["train", "--plan-every", "0"], ["plan_every"]),
        (["train", "--sampling", "sideways"], ["sampling"]),
        (["summary", "nofile.jsonl"], ["no such file"]),
    ],
)
def test_usage_errors_are_one_line_with_exit_status_2(capsys, no_compute, argv, words):
    _usage_error(capsys, argv, *words)


def test_a_moving_ai_map_without_its_scenario_file_is_a_usage_error(
    tmp_path, capsys, no_compute
):
    m = tmp_path / "room.map"
    m.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n..\n")
    _usage_error(capsys, ["train", "--movingai", str(m)], f"{m}.scen", "no such file")


def _counted(path, passable=".GS"):
    """Passable cells of a Moving AI map file, counted from its text."""
    grid = open(path).read().split("map\n", 1)[1]
    return sum(grid.count(c) for c in passable)


def test_named_worlds_train_at_their_own_discount_unless_gamma_is_given(
    capsys, standin
):
    from mfpt_jax.envs import movingai

    arena = _counted(movingai.bundled("arena.map"))
    cases = [  # (flags, states, gamma): Dyna maze 6 x 9 with 7 walls; 4 x 4 lake
        (["--dyna-maze", "1"], 6 * 9 - 7, 0.95),
        (["--dyna-maze", "2"], 4 * (6 * 9 - 7), 0.95),
        (["--movingai", "arena.map"], arena, 1.0),
        (["--movingai", "arena.map::5", "--gamma", "0.9"], arena, 0.9),
        (["--gym", "FrozenLake-v1"], 16, 0.99),
        (["--size", "3x5", "--density", "0"], 15, 0.99),
    ]
    for flags, S, gamma in cases:
        assert cli.main(["train", *flags, "--seeds", "2", "--json", "-"]) == 0, flags
        record = json.loads(capsys.readouterr().out)
        assert standin["gammas"][-1] == pytest.approx(gamma), flags
        for r in record["runs"]:
            assert r["iterations_to_optimal"] == expected_iterations(r["seed"], S)
    assert record["env"] == "3x5 random"


def test_a_sweep_and_a_demo_run_on_a_named_world_without_sizes(
    tmp_path, capsys, standin
):
    results = tmp_path / "r.jsonl"
    argv = ["sweep", "--dyna-maze", "1", "--algorithms", "q_learning,mfpt_q"]
    assert cli.main(argv + ["--seeds", "2", "--results", str(results), "--quiet"]) == 0
    rows = ex.ResultsFile(results).load()
    assert {(r["algorithm"], r["seed"]) for r in rows} == {
        (a, s) for a in ("q_learning", "mfpt_q") for s in (0, 1)
    }
    assert {(r["env"]["kind"], r["env"]["gamma"], r["num_states"]) for r in rows} == {
        ("dyna_maze", 0.95, 47)
    }
    out = tmp_path / "demo"
    argv = ["demo", "--gym", "FrozenLake-v1", "--seeds", "2", "--out", str(out)]
    assert cli.main(argv + ["--algorithms", "mfpt_q", "--quiet"]) == 0
    assert "FrozenLake-v1" in capsys.readouterr().out
    rows = ex.ResultsFile(out / "results.jsonl").load()
    assert {r["env"]["id"] for r in rows} == {"FrozenLake-v1"} and len(rows) == 2
    assert all(r["num_states"] == 16 for r in rows)
    assert not (out / "landscape.png").exists()  # no grid to draw the maps on


def test_training_commands_raise_the_xla_loop_limit_first_unless_default_xla(
    tmp_path, capsys, standin, monkeypatch
):
    events = []
    monkeypatch.setattr(agents, "fast_cpu_loops", lambda: events.append("fast"))
    train_batch = agents.train_batch
    monkeypatch.setattr(
        agents,
        "train_batch",
        lambda *a, **k: events.append("train") or train_batch(*a, **k),
    )
    argv = ["train", "--size", "3x3", "--density", "0", "--json", "-"]
    assert cli.main(argv) == 0
    assert events == ["fast", "train"]
    capsys.readouterr()
    events.clear()
    assert cli.main(argv + ["--default-xla"]) == 0
    assert events == ["train"]
    assert json.loads(capsys.readouterr().out)["fast_cpu_loops"] is False
    events.clear()
    sweep = ["sweep", "--sizes", "3x3", "--seeds", "1", "--quiet"]
    assert cli.main(sweep + ["--results", str(tmp_path / "r.jsonl")]) == 0
    assert cli.main(["summary", str(tmp_path / "r.jsonl")]) == 0  # trains nothing
    assert events == ["fast"]


def test_every_settable_agentconfig_field_is_a_flag_of_train_and_sweep(capsys):
    settable = [
        f.name
        for f in dataclasses.fields(agents.AgentConfig)
        if f.name != "algorithm" and type(f.default) in (bool, int, float, str)
    ]
    assert "plan_every" in settable and "tol" in settable
    for sub in ("train", "sweep"):
        with pytest.raises(SystemExit):
            cli.main([sub, "--help"])
        text = capsys.readouterr().out
        for name in settable:
            assert "--" + name.replace("_", "-") in text, (sub, name)
        assert "schedules are set from Python only" in text


def test_a_new_config_field_becomes_a_flag_without_editing_the_cli():
    @dataclasses.dataclass(frozen=True)
    class Config:
        """A config.

        Attributes:
          algorithm: which.
          plan_order: how to order the plan
            (two lines of help).
          greedy_ties: break ties at random.
          schedule: not settable.
        """

        algorithm: str = "q_learning"
        plan_order: str = "mfpt"
        greedy_ties: bool = False
        schedule: object = None

    p = _cliargs.Parser(prog="x")
    _cliargs.add_agent_flags(p, Config)
    args = p.parse_args(["--plan-order", "index", "--greedy-ties"])
    assert _cliargs.agent_overrides(args) == {
        "plan_order": "index",
        "greedy_ties": True,
    }
    assert _cliargs.agent_overrides(p.parse_args([])) == {}
    help_text = p.format_help()
    assert "two lines of help" in help_text and "--schedule" not in help_text


def test_train_passes_agent_flags_times_when_asked_and_writes_json_to_stdout(
    capsys, standin
):
    argv = ["train", "--size", "4x4", "--density", "0", "--seeds", "2"]
    argv += ["--algorithm", "mfpt_q"]
    argv += ["--plan-every", "7", "--sampling", "uniform", "--epsilon", "0.25"]
    assert cli.main(argv + ["--timing-repeats", "3", "--json", "-"]) == 0
    out, err = capsys.readouterr()
    record = json.loads(out)  # stdout is only the JSON; the report went to stderr
    assert "median iterations to optimal" in err
    (cfg,) = standin["cfgs"]
    assert (cfg.plan_every, cfg.sampling, cfg.epsilon) == (7, "uniform", 0.25)
    assert record["agent_config"]["plan_every"] == 7
    runs = record["runs"]
    assert [r["seed"] for r in runs] == [0, 1] and standin["timed"] == [3, 3]
    for r in runs:  # an open 4 x 4 grid: 16 states
        assert r["iterations_to_optimal"] == expected_iterations(r["seed"], 16)
        assert r["compute_time_s"] == pytest.approx(1e-6 * r["iterations_to_optimal"])
    standin["timed"].clear()
    assert cli.main(argv + ["--json", "-"]) == 0  # train's default: no timing
    assert standin["timed"] == [] and "compute_time_s" not in capsys.readouterr().out


SWEEP_TOML = """
seeds = 2
algorithms = ["q_learning", "mfpt_q"]
max_iterations = 1000000
eval_every = 100
timing_repeats = 1

[[worlds]]
kind = "random"
shape = [3, 4]
density = 0.0

[[worlds]]
kind = "random"
shape = [4, 4]
density = 0.0
slip = 0.1

[[configs]]
name = "authors"

[[configs]]
name = "planning"
planning_steps = 3
"""


def test_a_sweep_file_runs_worlds_by_algorithms_by_configs_by_seeds(
    tmp_path, capsys, standin
):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP_TOML)
    results = tmp_path / "out" / "r.jsonl"
    argv = ["sweep", "--config", str(cfg), "--results", str(results), "--quiet"]
    assert cli.main(argv) == 0
    rows = ex.ResultsFile(results).load()
    assert len(rows) == 2 * 2 * 2 * 2
    combos = {(r["algorithm"], r["num_states"], r["agent"].get("planning_steps"))
              for r in rows}  # fmt: skip
    assert combos == {(a, S, p) for a in ("q_learning", "mfpt_q") for S in (12, 16)
                      for p in (None, 3)}  # fmt: skip
    assert {r["env"]["slip"] for r in rows} == {0.0, 0.1}
    assert {r["config_name"] for r in rows} == {"authors", "planning"}
    (copy,) = (tmp_path / "out").glob("r.jsonl.sweep-*.toml")
    assert copy.read_text() == SWEEP_TOML
    assert "[sweep]" not in capsys.readouterr().err  # --quiet
    calls = len(standin["cfgs"])
    assert cli.main(argv) == 0  # resumes: nothing to do
    assert len(standin["cfgs"]) == calls


@pytest.mark.parametrize(
    "text,words",
    [
        ("seeds = 2\nalgorithms = ['mfpt_q']\n", ["[[worlds]]"]),
        ("sedes = 2\n", ["unknown keys", "sedes"]),
        ("algorithms = ['mfpt_q']\n[[worlds]]\nshape = [3, 3]\n", ["needs a 'kind'"]),
        (
            "algorithms = ['mfpt_q']\n[[worlds]]\nkind = 'random'\nshape = [3, 3]\n"
            "[[configs]]\nplan_every = -1\n",
            ["[[configs]] #1", "plan_every"],
        ),
        ("x = [", ["not a valid TOML file"]),
    ],
)
def test_bad_sweep_files_are_named_usage_errors(
    tmp_path, capsys, no_compute, text, words
):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    _usage_error(capsys, ["sweep", "--config", str(cfg)], str(cfg), *words)


@pytest.fixture
def results_file(tmp_path):
    cells = ex.grid(
        ["q_learning", "mfpt_q"],
        [ex.random_grid((3, 4), density=0.0), ex.random_grid((4, 4), density=0.0)],
        range(3),
        max_iterations=10**6,
        eval_every=100,
    )
    path = tmp_path / "r.jsonl"
    ex.run_sweep(cells, path, progress=False, fns=make_fns())
    return path


def _medians(path):
    rows = ex.ResultsFile(path).load()
    out = {}
    for a in ("q_learning", "mfpt_q"):
        for S in (12, 16):
            its = [r["iterations_to_optimal"] for r in rows
                   if r["algorithm"] == a and r["num_states"] == S]  # fmt: skip
            out[a, S] = float(np.median(its))
    return out


def test_summary_prints_markdown_latex_and_csv_with_the_medians(results_file, capsys):
    want = _medians(results_file)
    assert cli.main(["summary", str(results_file), "--format", "csv"]) == 0
    table = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    got = {(r["algorithm"], int(r["num_states"])): float(r["iterations_to_optimal"])
           for r in table}  # fmt: skip
    assert got == want
    assert cli.main(["summary", str(results_file), "--format", "markdown"]) == 0
    md = capsys.readouterr().out.strip().splitlines()
    assert md[0].startswith("| algorithm | num_states |") and len(md) == 2 + 4
    assert all(line.count("|") == md[0].count("|") for line in md)
    assert any(f"{want['mfpt_q', 16]:,.0f} [" in line for line in md)
    assert cli.main(["summary", str(results_file), "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert tex.startswith("\\begin{tabular}") and "\\toprule" in tex
    assert "q\\_learning" in tex and tex.count("\\\\") == 1 + 4
    assert cli.main(["summary", str(results_file), "--by", "algorithm"]) == 0
    assert "num_states" not in capsys.readouterr().out.splitlines()[0]


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_progress_bar_draws_on_a_terminal_with_an_eta_weighted_by_cell_size(
    monkeypatch,
):
    now = [0.0]
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: now[0])
    stream = _Tty()
    bar = ex.Progress(3, weight=1 + 1 + 8, stream=stream)
    now[0] = 10.0
    bar.update("small", weight=1)  # 10 s for weight 1 -> 9 weight left: 90 s
    assert bar.eta() == pytest.approx(90.0)
    bar.close()
    text = stream.getvalue()
    assert "[sweep] 1/3 cells" in text and "ETA" in text and "\r" in text
    log = io.StringIO()  # not a terminal: one plain line per cell, no bar
    ex.Progress(2, stream=log).update("a")
    assert log.getvalue().startswith("[sweep] 1/2 cells") and "\r" not in log.getvalue()
    quiet = _Tty()
    q = ex.Progress(2, stream=quiet, enabled=False)
    q.update("a")
    q.close()
    assert quiet.getvalue() == ""
