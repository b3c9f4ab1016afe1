"""Packaging: license, typing marker, metadata, the Gymnasium registration."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]


def test_the_license_is_mit_in_the_file_and_as_an_spdx_string_in_pyproject():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Permission is hereby granted, free of charge" in text
    assert PROJECT["license"] == "MIT"  # a string, not the deprecated table
    assert PROJECT["license-files"] == ["LICENSE"]
    assert "License :: OSI Approved :: MIT License" not in PROJECT["classifiers"]


def test_the_typing_marker_ships_as_package_data():
    assert (ROOT / "mfpt_jax" / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["mfpt_jax"]
    assert "Typing :: Typed" in PROJECT["classifiers"]


def test_pyproject_names_urls_classifiers_and_the_docs_and_type_check_extras():
    assert all(u.startswith("https://") for u in PROJECT["urls"].values())
    assert any("Python :: 3.11" in c for c in PROJECT["classifiers"])
    extras = PROJECT["optional-dependencies"]
    assert any(d.startswith("mypy") for d in extras["test"])
    for extra in ("docs", "test"):  # the tests build the docs too
        assert any(d.startswith("mkdocstrings[python]") for d in extras[extra])
        assert any(d.startswith("mkdocs>") for d in extras[extra])


def test_the_gymnasium_entry_point_names_a_function_that_registers_the_grid():
    gym = pytest.importorskip("gymnasium")
    target = PYPROJECT["project"]["entry-points"]["gymnasium.envs"]["mfpt_jax"]
    module, attr = target.split(":")
    register = getattr(importlib.import_module(module), attr)
    register()
    register()  # idempotent
    assert "mfpt_jax/GridWorld-v0" in gym.registry


def _python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env
    )


@pytest.mark.parametrize(
    "imports",
    ["import mfpt_jax; import gymnasium", "import gymnasium; import mfpt_jax"],
)
def test_gymnasium_make_works_after_import_mfpt_jax_in_either_order(imports):
    pytest.importorskip("gymnasium")
    code = f"""{imports}
import sys
env = gymnasium.make("mfpt_jax/GridWorld-v0")
obs, _ = env.reset(seed=0)
world = env.unwrapped.world
assert obs == world.start, obs
assert env.action_space.n == 9
# an ASCII map is a world too; a step into the goal terminates with its reward
env = gymnasium.make("mfpt_jax/GridWorld-v0", world="SG")
env.reset(seed=0)
_, reward, terminated, _, _ = env.step(2)  # E
assert terminated and reward == 100.0, (reward, terminated)
print("ok")
"""
    out = _python(code)
    assert out.stdout.strip() == "ok", out.stderr


def test_importing_mfpt_jax_leaves_gymnasium_unimported_until_someone_imports_it():
    pytest.importorskip("gymnasium")
    out = _python(
        "import sys, mfpt_jax; print('gymnasium' in sys.modules); "
        "import gymnasium; print('mfpt_jax/GridWorld-v0' in gymnasium.registry)"
    )
    assert out.stdout.split() == ["False", "True"], out.stderr


def test_human_rendering_works_with_pygame_or_is_refused_clearly_at_make():
    gym = pytest.importorskip("gymnasium")
    import mfpt_jax  # noqa: F401  (registers the id)

    if importlib.util.find_spec("pygame") is None:
        with pytest.raises(
            gym.error.DependencyNotInstalled, match="pip install pygame"
        ):
            gym.make("mfpt_jax/GridWorld-v0", render_mode="human")
    else:  # pragma: no cover - depends on the installed extras
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        env = gym.make("mfpt_jax/GridWorld-v0", render_mode="human")
        env.reset(seed=0)
        env.step(2)
        env.close()
    with warnings.catch_warnings():  # gymnasium warns about the unknown mode first
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="render_mode must be None or one of"):
            gym.make("mfpt_jax/GridWorld-v0", render_mode="video")
    with pytest.raises(TypeError, match="world must be a GridWorld"):
        gym.make("mfpt_jax/GridWorld-v0", world=3)
