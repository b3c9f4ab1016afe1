"""The repository's own checks, so that `make test` (all that CI runs) runs them
too: `make lint` (ruff check, ruff format --check, mypy) and `make docs` (mkdocs
build --strict), with the tools of the environment that runs the tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
# The environment's scripts (ruff, mypy, mkdocs) lie next to its python; the path
# is not resolved, since a virtual environment's python is a link out of it.
BIN = Path(sys.executable).parent
LINTED = ["mfpt_jax", "tests", "benchmarks"]  # as in the Makefile's lint target

CHECKS = {
    "ruff check": ["ruff", "check", *LINTED],
    "ruff format --check": ["ruff", "format", "--check", *LINTED],
    "mypy": ["mypy"],  # the files [tool.mypy] in pyproject.toml lists
    "mkdocs build --strict": ["mkdocs", "build", "--strict", "--quiet"],
}


def _run(argv: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    tool = BIN / argv[0]
    if not tool.exists():
        pytest.fail(
            f"{tool} is missing: install the test extra (pip install -e '.[test]')"
        )
    if argv[0] == "mkdocs":
        argv = [*argv, "--site-dir", str(tmp_path / "site")]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [str(tool), *argv[1:]],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize("name", list(CHECKS))  # mypy from a cold cache: ~25 s
def test_the_repository_check_passes(name, tmp_path):
    out = _run(CHECKS[name], tmp_path)
    assert out.returncode == 0, (
        f"{name} failed (exit {out.returncode}):\n{out.stdout}\n{out.stderr}"
    )


def test_the_checks_are_the_makefiles():
    makefile = (ROOT / "Makefile").read_text()
    for name in ("ruff check", "ruff format --check"):
        assert f"$(VENV)/bin/{' '.join(CHECKS[name])}\n" in makefile, name
    assert "$(VENV)/bin/mypy " in makefile
    assert "$(VENV)/bin/mkdocs build --strict" in makefile
