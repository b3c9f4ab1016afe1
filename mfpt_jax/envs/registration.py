"""Registers the grid world with Gymnasium, without importing Gymnasium early.

After `import mfpt_jax`, `gymnasium.make("mfpt_jax/GridWorld-v0")` works, in
either import order:

  * Gymnasium < 1.0 loads the package's `gymnasium.envs` entry point
    (`register_envs`, declared in pyproject.toml) when it is imported.
  * Gymnasium >= 1.0 has no entry-point plugins, so `import mfpt_jax` calls
    `install()`: it registers at once if Gymnasium is already imported, and
    otherwise leaves a one-shot import hook that registers right after
    Gymnasium's own import finishes. `import mfpt_jax` never imports Gymnasium.

The registered creator is `make_env`: `world` is a `GridWorld`, an ASCII map, or
nothing (a small default maze); `render_mode` is None, "rgb_array", "ansi" or
"human" (Gymnasium's pygame window over the RGB frames; refused with
`gymnasium.error.DependencyNotInstalled` at `make` if pygame is missing).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
import warnings
from collections.abc import Callable
from typing import Any

ENV_ID = "mfpt_jax/GridWorld-v0"
ENTRY_POINT = "mfpt_jax.envs.registration:make_env"
RENDER_MODES = ["human", "rgb_array", "ansi"]
DEFAULT_MAP = """
S...#....
.##.#.##.
....#..#.
.#......G
"""


def make_env(world: Any = None, render_mode: str | None = None, **kwargs: Any) -> Any:
    """The Gymnasium creator of `ENV_ID`: a `GridWorldEnv`.

    Args:
      world: a `GridWorld`, an ASCII map for `GridWorld.from_ascii` (slip 0), or
        None for `DEFAULT_MAP`.
      render_mode: None, "rgb_array", "ansi" or "human" (needs pygame).
      **kwargs: passed on to `GridWorldEnv` (cell_pixels, random_start).

    Raises:
      TypeError: world is of another type.
      ValueError: an unknown render_mode.
      gymnasium.error.DependencyNotInstalled: "human" without pygame.
    """
    from gymnasium.error import DependencyNotInstalled

    from mfpt_jax.envs.grid import GridWorld
    from mfpt_jax.envs.gymnasium import GridWorldEnv

    if world is None:
        world = GridWorld.from_ascii(DEFAULT_MAP)
    elif isinstance(world, str):
        world = GridWorld.from_ascii(world)
    elif not isinstance(world, GridWorld):
        raise TypeError(
            f"world must be a GridWorld, an ASCII map or None, got "
            f"{type(world).__name__}"
        )
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}"
        )
    if render_mode != "human":
        return GridWorldEnv(world, render_mode=render_mode, **kwargs)
    if importlib.util.find_spec("pygame") is None:
        raise DependencyNotInstalled(
            'render_mode="human" draws in a pygame window and pygame is not '
            "installed: pip install pygame, or use render_mode='rgb_array' "
            "(an image per frame) or 'ansi' (text)"
        )
    from gymnasium.wrappers import HumanRendering

    return HumanRendering(GridWorldEnv(world, render_mode="rgb_array", **kwargs))


make_env.metadata = {"render_modes": RENDER_MODES, "render_fps": 4}  # type: ignore[attr-defined]


def register_envs() -> None:
    """Registers `ENV_ID` (idempotent; the `gymnasium.envs` entry point)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(ENV_ID, entry_point=ENTRY_POINT)


class _Loader(importlib.abc.Loader):
    """Runs a module's own loader, then a callback."""

    def __init__(self, loader: Any, callback: Callable[[], None]):
        self._loader = loader
        self._callback = callback

    def create_module(self, spec: Any) -> Any:
        return self._loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self._loader.exec_module(module)
        try:
            self._callback()
        except Exception as e:  # never break the import of gymnasium itself
            warnings.warn(f"mfpt_jax could not register {ENV_ID}: {e}", stacklevel=2)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loader, name)


class _AfterImport(importlib.abc.MetaPathFinder):
    """A one-shot hook: calls `callback` once module `name` has been imported."""

    def __init__(self, name: str, callback: Callable[[], None]):
        self.name = name
        self.callback = callback

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != self.name:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _Loader(spec.loader, self.callback)
        return spec


def install() -> None:
    """Makes `ENV_ID` available to Gymnasium >= 1.0 (called by `import mfpt_jax`)."""
    if "gymnasium" in sys.modules:
        register_envs()
        return
    if any(isinstance(f, _AfterImport) for f in sys.meta_path):
        return
    try:
        if importlib.util.find_spec("gymnasium") is None:
            return  # not installed: nothing to register with
    except (ImportError, ValueError):
        return
    sys.meta_path.insert(0, _AfterImport("gymnasium", register_envs))
