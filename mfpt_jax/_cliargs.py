"""Argument types, path checks, worlds from flags and the AgentConfig flags of
`mfpt-jax`.

Every check here runs before any compute and raises `UsageError` (a ValueError):
the command prints it as one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import os
import re

ALGORITHMS = ("q_learning", "dyna_q", "prioritized_sweeping", "mfpt_q", "mfpt_dyna")


class UsageError(ValueError):
    """A bad command line (exit status 2, one line on stderr)."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `prog: error: message (see prog --help)`."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- argument types ------------------------------------------------------------


def size(text: str) -> tuple[int, ...]:
    try:
        dims = tuple(int(d) for d in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"size must look like 20x20 or 8x8x8, got {text!r}"
        ) from None
    if len(dims) not in (2, 3) or min(dims) < 2:
        raise argparse.ArgumentTypeError(
            f"size must have 2 or 3 dimensions of at least 2, got {text!r}"
        )
    return dims


def sizes(text: str):
    out = [size(t.strip()) for t in text.split(",") if t.strip()]
    if not out:
        raise argparse.ArgumentTypeError(
            f"sizes must be a comma list such as 10x10,20x20, got {text!r}"
        )
    return out


def algorithms(text: str):
    algs = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in algs if a not in ALGORITHMS]
    if bad or not algs:
        raise argparse.ArgumentTypeError(
            f"algorithms must be a comma list of {', '.join(ALGORITHMS)}; got {text!r}"
        )
    return algs


def _int(text: str, lo: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return v


def positive(text: str) -> int:
    return _int(text, 1, "a positive integer")


def nonnegative(text: str) -> int:
    return _int(text, 0, "an integer >= 0")


def movingai(text: str) -> tuple[str, str, int]:
    """MAP[:SCEN[:I]] -> (map, scen, i); SCEN defaults to MAP + '.scen', I to 0."""
    parts = text.split(":")
    try:
        if len(parts) > 3 or not parts[0]:
            raise ValueError
        i = int(parts[2]) if len(parts) == 3 else 0
        if i < 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            "must be MAP[:SCEN[:I]] with I >= 0, e.g. arena.map:arena.map.scen:7, "
            f"got {text!r}"
        ) from None
    scen = parts[1] if len(parts) > 1 and parts[1] else parts[0] + ".scen"
    return parts[0], scen, i


# -- paths, checked before any compute -----------------------------------------


def _can_create_in(folder: str):
    """None if a file can be created in the existing folder, else why not."""
    probe = os.path.join(folder, f".mfpt-jax-probe-{os.getpid()}")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return None
    except OSError as e:
        return e.strerror or str(e)
    os.close(fd)
    os.unlink(probe)
    return None


def _existing_ancestor(path: str) -> str:
    p = os.path.abspath(path)
    while not os.path.exists(p):
        p = os.path.dirname(p)
    return p


def _creatable(folder: str, flag: str, shown: str) -> None:
    """The missing `folder` can be made: its nearest existing ancestor is a
    writable folder (`shown`: the path named in the message)."""
    top = _existing_ancestor(folder)
    if not os.path.isdir(top):
        raise UsageError(f"{flag} {shown}: {top} is a file, not a folder")
    why = _can_create_in(top)
    if why:
        raise UsageError(f"{flag} {shown}: cannot create folders in {top} ({why})")


def output_file(path, flag: str, *, make_parents: bool = False) -> str:
    """Checks that `path` can be written as a file. Without `make_parents` its
    folder must exist; with it, missing folders must be creatable."""
    if not path:
        raise UsageError(f"{flag}: the path is empty")
    path = os.fspath(path)
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path}: is a folder, expected a file")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        if not make_parents:
            what = "a file" if os.path.exists(parent) else "missing"
            raise UsageError(f"{flag} {path}: folder {parent} is {what}")
        _creatable(parent, flag, path)
        return path
    if os.path.exists(path):
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as e:
            raise UsageError(
                f"{flag} {path}: cannot write to it ({e.strerror})"
            ) from None
    else:
        why = _can_create_in(parent)
        if why:
            raise UsageError(f"{flag} {path}: cannot create files in {parent} ({why})")
    return path


def output_dir(path, flag: str) -> str:
    """Checks that `path` is, or can be made, a folder we can write files in."""
    if not path:
        raise UsageError(f"{flag}: the path is empty")
    path = os.fspath(path)
    if os.path.exists(path):
        if not os.path.isdir(path):
            raise UsageError(f"{flag} {path}: is a file, expected a folder")
        why = _can_create_in(path)
        if why:
            raise UsageError(f"{flag} {path}: cannot write in this folder ({why})")
    else:
        _creatable(path, flag, path)
    return path


def input_file(path, flag: str) -> str:
    """Checks that `path` is a readable file."""
    if not path:
        raise UsageError(f"{flag}: the path is empty")
    path = os.fspath(path)
    if not os.path.exists(path):
        raise UsageError(f"{flag} {path}: no such file")
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path}: is a folder, expected a file")
    try:
        os.close(os.open(path, os.O_RDONLY))
    except OSError as e:
        raise UsageError(f"{flag} {path}: cannot read it ({e.strerror})") from None
    return path


def movingai_file(path: str, flag: str = "--movingai") -> str:
    """Checks a Moving AI file: a readable file, or the bare name of a bundled
    one ("arena.map"). Returns `path` unchanged (the spec records the name)."""
    if path and not os.path.exists(path) and not os.path.dirname(path):
        from mfpt_jax.envs import movingai as mai

        try:
            mai.bundled(path)
            return path
        except ValueError:
            raise UsageError(
                f"{flag} {path}: no such file (nor a bundled one; try arena.map)"
            ) from None
    return input_file(path, flag)


# -- worlds from flags --------------------------------------------------------


def spec_of(args, size=None):
    """The world spec of the flags: a named world, else a random or block grid
    of `size` (default `args.size`); grids default to gamma 0.99."""
    from mfpt_jax import experiments as ex

    named = named_spec(args)
    if named is not None:
        return named
    size = size or args.size
    common = {"slip": args.slip, "gamma": 0.99 if args.gamma is None else args.gamma}
    if getattr(args, "blocks", False):
        start = ex.WALLS_3D["start"] if len(size) == 3 else None
        return ex.box_world(size, start=start, **common)
    return ex.random_grid(size, args.density, args.map_seed, **common)


def named_spec(args):
    """The spec of --movingai / --dyna-maze / --gym (files and the gymnasium
    package checked, as UsageError), or None."""
    from mfpt_jax import experiments as ex

    gamma = {} if args.gamma is None else {"gamma": args.gamma}
    if getattr(args, "movingai", None):
        path, scen, i = args.movingai
        movingai_file(path)
        movingai_file(scen, "--movingai scenario file")
        return ex.movingai_world(path, scen, i, slip=args.slip, **gamma)
    if getattr(args, "dyna_maze", None):
        return ex.dyna_maze_world(args.dyna_maze, slip=args.slip, **gamma)
    if getattr(args, "gym", None):
        import importlib.util

        if importlib.util.find_spec("gymnasium") is None:
            raise UsageError("--gym needs gymnasium: pip install 'mfpt-jax[gym]'")
        if args.slip:
            raise UsageError("--slip does not apply to --gym (its model is fixed)")
        return ex.gymnasium_world(args.gym, **gamma)
    return None


def make_world(spec, mdp=False, dtype=None):
    """The env (or (env, mdp)) of a spec; a Gymnasium id that cannot be made is
    a UsageError."""
    from mfpt_jax import experiments as ex

    make = (
        (lambda: ex.make_mdp(spec, dtype=dtype)) if mdp else (lambda: ex.make_env(spec))
    )
    if spec.get("kind") != "gymnasium":
        return make()
    import gymnasium

    try:
        return make()
    except gymnasium.error.Error as e:
        raise UsageError(f"--gym {spec['id']}: {e}") from None


# -- AgentConfig fields as flags -----------------------------------------------


def field_docs(cls) -> dict[str, str]:
    """{field: text} from the "Attributes:" section of a Google docstring."""
    out, name, inside = {}, None, False
    for line in (inspect.getdoc(cls) or "").splitlines():
        if line.strip() == "Attributes:":
            inside = True
            continue
        if not inside:
            continue
        m = re.match(r"^ {2}(\w+): ?(.*)$", line)
        if m:
            name = m.group(1)
            out[name] = m.group(2)
        elif line.startswith("    ") and name:
            out[name] += " " + line.strip()
        elif line.strip():
            break
    return out


def _flag_type(default):
    """(argparse type, metavar) for a field's default, or None if not settable."""
    if isinstance(default, bool):
        return "bool", None
    for t, meta in ((int, "INT"), (float, "FLOAT"), (str, "STR")):
        if type(default) is t:
            return t, meta
    return None


def agent_fields(cls=None, skip=("algorithm",)):
    """[(field name, default, type, metavar)] of the fields settable from the
    command line (defaults of type bool, int, float or str); the rest (schedules,
    callables, containers) are left to Python or sweep files."""
    if cls is None:
        from mfpt_jax.agents import AgentConfig as cls
    out = []
    for f in dataclasses.fields(cls):
        if f.name in skip or f.default is dataclasses.MISSING:
            continue
        kind = _flag_type(f.default)
        if kind is not None:
            out.append((f.name, f.default, *kind))
    return out


def add_agent_flags(parser, cls=None) -> None:
    """One flag per settable AgentConfig field (`--plan-every 400`), generated
    from `dataclasses.fields`, so new fields appear without editing the CLI."""
    if cls is None:
        from mfpt_jax.agents import AgentConfig as cls
    docs = field_docs(cls)
    g = parser.add_argument_group(
        "agent (AgentConfig fields; schedules are set from Python only)"
    )
    taken = {s for a in parser._actions for s in a.option_strings}
    dests = {}
    for name, default, kind, meta in agent_fields(cls):
        flag = "--" + name.replace("_", "-")
        if flag in taken:
            flag = "--agent-" + name.replace("_", "-")
        dest = "agent__" + name
        text = (docs.get(name, "") + f" (default {default!r})").strip()
        text = text.replace("%", "%%")
        if kind == "bool":
            g.add_argument(
                flag, dest=dest, action=argparse.BooleanOptionalAction, help=text
            )
        else:
            g.add_argument(flag, dest=dest, type=kind, metavar=meta, help=text)
        dests[dest] = name
    parser.set_defaults(_agent_dests=dests)


def agent_overrides(args) -> dict:
    """The AgentConfig fields given on the command line."""
    dests = getattr(args, "_agent_dests", {}) or {}
    return {
        name: getattr(args, dest)
        for dest, name in dests.items()
        if getattr(args, dest, None) is not None
    }


def agent_config(algorithm: str, fields: dict, where: str = ""):
    """AgentConfig(algorithm, **fields), its errors as UsageError."""
    from mfpt_jax.agents import AgentConfig

    try:
        return AgentConfig(algorithm=algorithm, **fields)
    except (TypeError, ValueError) as e:
        raise UsageError(f"{where}{e}") from None
