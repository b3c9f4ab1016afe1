"""Every module of mfpt_jax imports on its own, and the lower layers never import
the higher ones (not even inside a function)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parent.parent
PACKAGE = ROOT / "mfpt_jax"


def _module_names() -> list[str]:
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names.append(".".join(parts))
    return names


# One interpreter, one module at a time: before each import every mfpt_jax module
# is dropped from sys.modules (and the import hooks it installed from sys.meta_path),
# so each import starts from nothing of ours, as `python -c "import NAME"` would;
# jax and the other dependencies stay loaded, which keeps this to seconds.
_SCRIPT = """
import importlib, sys, traceback
names = sys.argv[1:]
hooks = list(sys.meta_path)
failed = []
for name in names:
    for m in [m for m in sys.modules if m == "mfpt_jax" or m.startswith("mfpt_jax.")]:
        del sys.modules[m]
    sys.meta_path[:] = hooks
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name and not e.name.startswith("mfpt_jax"):
            print(f"skipped {name}: needs {e.name}")
        else:
            failed.append(f"{name}:\\n{traceback.format_exc()}")
    except Exception:
        failed.append(f"{name}:\\n{traceback.format_exc()}")
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_every_module_imports_alone_in_a_fresh_interpreter():
    names = _module_names()
    assert "mfpt_jax.envs.gymnasium" in names and "mfpt_jax.mdp" in names
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT, *names],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def _imports(path: Path) -> set[str]:
    """Every mfpt_jax module a file imports, at the top or inside a function
    (imports under `if TYPE_CHECKING:` are left out: they never run)."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return {n for n in found if n.startswith("mfpt_jax.")}


# The model layer (data flow step 1-2 of docs/design.md): environments, solvers,
# learners, experiments, plotting and the CLI build on it, never the reverse.
_LOWER = ["_checks", "_dense", "_toytext", "chain", "mdp", "precision"]
_HIGHER = ("agents", "envs", "experiments", "plotting", "solvers", "cli", "io")


def _is_higher(module: str) -> bool:
    top = module.split(".")[1]
    return top in _HIGHER or top.startswith(("cli", "_cli"))


def test_the_model_layer_never_imports_the_layers_above_it():
    bad = {}
    for name in _LOWER:
        above = {m for m in _imports(PACKAGE / f"{name}.py") if _is_higher(m)}
        if above:
            bad[name] = sorted(above)
    assert not bad, bad
