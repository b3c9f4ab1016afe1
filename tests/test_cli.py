"""The `mfpt-jax` command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mfpt_jax import cli
from mfpt_jax import experiments as ex


def test_help_of_every_subcommand_explains_itself(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    top = capsys.readouterr().out
    for word in ("demo", "train", "sweep", "plot", "summary", "iterations", "MFPT"):
        assert word in top
    for sub, words in {
        "demo": ("--out", "results/demo", "--seeds", "--dyna-maze", "--gym"),
        "train": ("--size", "--algorithm", "example", "--movingai", "--gamma"),
        "sweep": ("--sizes", "--results", "resume", "kill -9", "--config", "at once")
        + ("--movingai", "--dyna-maze", "--gym"),
        "plot": ("results", "--out", "summary.csv", "read only"),
        "summary": ("--format", "markdown", "latex", "csv", "--by"),
    }.items():
        with pytest.raises(SystemExit):
            cli.main([sub, "--help"])
        text = capsys.readouterr().out
        for w in words:
            assert w in text, (sub, w)


def test_console_script_module_runs_and_bad_arguments_name_the_option():
    out = subprocess.run(
        [sys.executable, "-m", "mfpt_jax.cli", "sweep", "--sizes", "10y10"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "--sizes" in out.stderr and "20x20" in out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "mfpt_jax.cli", "demo", "--algorithms", "sarsa"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "q_learning" in out.stderr


def test_no_subcommand_prints_help_and_fails(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_format_table_shows_medians_and_intervals():
    rows = [
        {
            "algorithm": "mfpt_q",
            "num_states": 9,
            "iterations_to_optimal": v,
            "trials": v // 10,
            "compute_time_s": 0.5,
            "converged": True,
        }
        for v in (100, 200, 300)
    ]
    text = cli.format_table(ex.summarize(rows, by=("algorithm",)))
    assert "mfpt_q" in text and "200 [100, 300]" in text and "100%" in text


def test_tiny_demo_writes_a_table_figures_and_the_results_file(tmp_path, capsys):
    out = tmp_path / "demo"
    code = cli.main(
        [
            "demo",
            "--out",
            str(out),
            "--size",
            "6",
            "--seeds",
            "2",
            "--algorithms",
            "q_learning,mfpt_q",
            "--quiet",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "q_learning" in text and "mfpt_q" in text and "iterations" in text
    rows = ex.ResultsFile(out / "results.jsonl").load()
    assert sorted((r["algorithm"], r["seed"]) for r in rows) == [
        ("mfpt_q", 0),
        ("mfpt_q", 1),
        ("q_learning", 0),
        ("q_learning", 1),
    ]
    assert all(r["converged"] and r["compute_time_s"] > 0 for r in rows)
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) >= 3 and "landscape.png" in pngs and "policy.png" in pngs
    assert (out / "summary.csv").read_text().startswith("algorithm")


def test_tiny_train_prints_each_seed_and_writes_json(tmp_path, capsys):
    path = tmp_path / "t.json"
    code = cli.main(
        [
            "train",
            "--size",
            "6x6",
            "--blocks",
            "--algorithm",
            "mfpt_q",
            "--seeds",
            "2",
            "--json",
            str(path),
        ]
    )
    assert code == 0
    assert "median iterations to optimal" in capsys.readouterr().out
    runs = json.loads(path.read_text())["runs"]
    assert [r["seed"] for r in runs] == [0, 1] and all(r["converged"] for r in runs)


def test_plot_reads_a_results_file_and_writes_figures_and_a_summary(tmp_path, capsys):
    from standin_learner import make_fns

    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(2)]
    cells = ex.grid(
        ["q_learning", "mfpt_q"], envs, range(3), max_iterations=10**6, eval_every=100
    )
    ex.run_sweep(cells, tmp_path / "r.jsonl", progress=False, fns=make_fns())
    out = tmp_path / "plots"
    assert cli.main(["plot", str(tmp_path / "r.jsonl"), "--out", str(out)]) == 0
    assert {"scaling.png", "iterations.png", "curves.png"} <= {
        p.name for p in out.glob("*.png")
    }
    lines = (out / "summary.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 2  # header + (algorithm x size)
    assert cli.main(["plot", str(tmp_path / "missing.jsonl")]) == 2  # usage error


def test_train_on_two_cpu_devices_gives_the_one_device_result(tmp_path):
    runs = []
    for n in ("1", "2"):
        path = tmp_path / f"t{n}.json"
        out = subprocess.run(
            [sys.executable, "-m", "mfpt_jax.cli", "train", "--size", "6x6"]
            + ["--algorithm", "q_learning", "--seeds", "3", "--cpu-devices", n]
            + ["--json", str(path)],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        written = json.loads(path.read_text())
        assert written["devices"] == int(n)
        assert written["fast_cpu_loops"] is True  # the CLI's default
        assert "xla_cpu_small_while_loop_byte_threshold" in written["xla_flags"]
        runs.append(written["runs"])
    assert runs[0] == runs[1] and len(runs[0]) == 3
