"""Save and load training results and MDPs as NumPy `.npz` archives.

    mj.save("run.npz", res, config={"algorithm": "mfpt_q", "seed": 0})
    res = mj.load("run.npz")                    # a TrainResult, arrays bitwise equal
    meta = mfpt_jax.io.read_metadata("run.npz") # schema, versions, config

What an archive holds:

  * one array per field, named after it: `q`, `converged`, ... for a
    `TrainResult`; `next_state`, `prob`, `reward`, `terminal`, `gamma` for a
    `TabularMDP`. A field that is itself a NamedTuple (`TrainResult.model`, a
    `LearnedModel`) is stored as `model.counts`, `model.reward_sum`; a field that
    is None is listed in the metadata and stored as nothing.
  * `__metadata__`: JSON text (a 0-d unicode array) with the schema name and
    version, the library version that wrote it, the stored fields, and the
    caller's `config`.

Fields are stored and read back by name, not by position, so an archive stays
readable when the result type gains a field that has a default; `load` always
returns the current type. Loading never executes code from the file: arrays are
read with `allow_pickle=False`, and the metadata is parsed as JSON. An archive of
another schema, of a newer schema version, or one that lacks a field the current
type needs, is refused with a ValueError that says which.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mfpt_jax.agents.learn import TrainResult
from mfpt_jax.agents.model import LearnedModel
from mfpt_jax.mdp import TabularMDP

__all__ = ["SCHEMAS", "SCHEMA_VERSION", "load", "read_metadata", "save"]

SCHEMA_VERSION = 1
META_KEY = "__metadata__"
# schema name -> the type it rebuilds; nested NamedTuple fields by their type name
SCHEMAS: dict[str, Any] = {  # NamedTuple classes
    "mfpt_jax.TrainResult": TrainResult,
    "mfpt_jax.TabularMDP": TabularMDP,
}
_NESTED: dict[str, Any] = {"LearnedModel": LearnedModel}


def _library_version() -> str:
    from mfpt_jax import __version__

    return __version__


def _schema_of(obj: Any) -> str:
    for name, cls in SCHEMAS.items():
        if type(obj) is cls:
            return name
    raise TypeError(
        "obj must be a TrainResult or a TabularMDP, got " + type(obj).__name__
    )


def _host(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind not in "biuf":  # bool, ints, floats: nothing that needs pickle
        raise TypeError(f"field {name} must be a numeric or bool array, got {a.dtype}")
    return a


def _flatten(obj: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays by dotted field name, and the field layout for the metadata."""
    arrays: dict[str, np.ndarray] = {}
    layout: dict[str, Any] = {}
    for field in obj._fields:
        value = getattr(obj, field)
        if value is None:
            layout[field] = None
        elif hasattr(value, "_fields"):  # a nested NamedTuple
            kind = type(value).__name__
            if _NESTED.get(kind) is not type(value):
                raise TypeError(f"field {field}: cannot store a {kind}")
            layout[field] = {"type": kind, "fields": list(value._fields)}
            for sub in value._fields:
                arrays[f"{field}.{sub}"] = _host(getattr(value, sub), f"{field}.{sub}")
        else:
            layout[field] = "array"
            arrays[field] = _host(value, field)
    return arrays, layout


def _jsonable_config(config: Any) -> Any:
    if config is None:
        return None
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    if not isinstance(config, Mapping):
        raise TypeError(
            f"config must be a mapping or a dataclass instance, got "
            f"{type(config).__name__}"
        )
    try:
        json.dumps(config, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise TypeError(f"config must be JSON-serialisable: {e}") from None
    return dict(config)


def save(
    path: str | os.PathLike[str],
    obj: TrainResult | TabularMDP,
    *,
    config: Mapping[str, Any] | Any = None,
    compress: bool = False,
) -> str:
    """Writes a `TrainResult` (one run, or a `train_batch` batch) or a
    `TabularMDP` to an `.npz` archive.

    The file is written whole or not at all (a temporary file renamed into
    place). The name is kept as given (NumPy's habit of appending ".npz" is not
    followed).

    Args:
      path: the file to write; its folder must exist.
      obj: the result or model.
      config: what produced it (a JSON-serialisable mapping, or a dataclass such
        as an `AgentConfig` with plain fields), stored in the metadata.
      compress: zip-deflate the arrays (smaller, slower).

    Returns:
      The path written, as a string.

    Raises:
      TypeError: obj is neither type, or config is not JSON-serialisable.
    """
    schema = _schema_of(obj)
    arrays, layout = _flatten(obj)
    meta = {
        "schema": schema,
        "schema_version": SCHEMA_VERSION,
        "library_version": _library_version(),
        "fields": layout,
        "config": _jsonable_config(config),
    }
    arrays[META_KEY] = np.array(json.dumps(meta, allow_nan=True))
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".mfpt_jax-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as f:
            write: Any = np.savez_compressed if compress else np.savez
            write(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _open(path: str | os.PathLike[str]) -> Any:
    name = os.fspath(path)
    try:
        archive = np.load(name, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ValueError(f"{name} is not an mfpt-jax .npz archive: {e}") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(f"{name} is not an mfpt-jax .npz archive (a bare array)")
    return archive


def _metadata(archive: Any, path: str) -> dict[str, Any]:
    if not hasattr(archive, "files") or META_KEY not in archive.files:
        raise ValueError(f"{path} is not an mfpt-jax archive (no {META_KEY} entry)")
    raw = archive[META_KEY]
    if raw.dtype.kind != "U" or raw.shape != ():
        raise ValueError(f"{path}: {META_KEY} must be JSON text")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: {META_KEY} is not valid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: {META_KEY} must be a JSON object")
    schema, version = meta.get("schema"), meta.get("schema_version")
    if schema not in SCHEMAS:
        raise ValueError(
            f"{path} holds schema {schema!r}; this mfpt-jax reads {sorted(SCHEMAS)}"
        )
    if version != SCHEMA_VERSION:
        newer = isinstance(version, int) and version > SCHEMA_VERSION
        raise ValueError(
            f"{path} holds {schema} schema version {version!r} (written by mfpt-jax "
            f"{meta.get('library_version')}); this mfpt-jax "
            f"({_library_version()}) reads version {SCHEMA_VERSION}"
            + (": upgrade mfpt-jax to read it" if newer else "")
        )
    if not isinstance(meta.get("fields"), dict):
        raise ValueError(f"{path}: the metadata lacks its field layout")
    return meta


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata of an archive written by `save`: schema, schema_version,
    library_version, fields (the stored layout) and config.

    Raises:
      ValueError: not an mfpt-jax archive, or of an unknown schema or version.
    """
    with _open(path) as archive:
        return _metadata(archive, os.fspath(path))


def _to_jax(a: np.ndarray, name: str, path: str) -> jax.Array:
    if a.dtype.itemsize == 8 and not jax.config.read("jax_enable_x64"):
        raise ValueError(
            f"{path}: field {name} is {a.dtype}, and float64/int64 arrays would be "
            "cast to 32 bits: enable 64-bit JAX (JAX_ENABLE_X64=1 or "
            "jax.config.update('jax_enable_x64', True)) or load(..., as_numpy=True)"
        )
    return jnp.asarray(a)


def load(
    path: str | os.PathLike[str], *, as_numpy: bool = False
) -> TrainResult | TabularMDP:
    """Reads an archive written by `save` back into the current type.

    Args:
      path: the archive.
      as_numpy: give NumPy arrays instead of JAX arrays (needed to keep 64-bit
        arrays bitwise when 64-bit JAX is off).

    Returns:
      A `TrainResult` or a `TabularMDP`, every array bitwise equal to the saved
      one.

    Raises:
      ValueError: not an mfpt-jax archive; another schema or schema version; a
        field the current type needs (and has no default for) is missing, or the
        archive holds a field the current type does not have; 64-bit arrays
        while 64-bit JAX is off (unless `as_numpy`).
    """
    name = os.fspath(path)
    with _open(name) as archive:
        meta = _metadata(archive, name)
        cls = SCHEMAS[meta["schema"]]
        layout: dict[str, Any] = meta["fields"]
        convert = (lambda a, _n: a) if as_numpy else (lambda a, n: _to_jax(a, n, name))

        def array(key: str) -> Any:
            if key not in archive.files:
                raise ValueError(f"{name}: the archive lacks its array {key!r}")
            a = archive[key]
            if a.dtype.kind not in "biuf":
                raise ValueError(f"{name}: array {key!r} has dtype {a.dtype}")
            return convert(a, key)

        unknown = sorted(set(layout) - set(cls._fields))
        if unknown:
            raise ValueError(
                f"{name} holds fields {unknown} that {cls.__name__} of this mfpt-jax "
                f"({_library_version()}) does not have"
            )
        values: dict[str, Any] = {}
        for field in cls._fields:
            if field not in layout:
                if field in cls._field_defaults:
                    continue
                raise ValueError(
                    f"{name} lacks field {field!r} of {cls.__name__} (written by "
                    f"mfpt-jax {meta.get('library_version')})"
                )
            kind = layout[field]
            if kind is None:
                values[field] = None
            elif kind == "array":
                values[field] = array(field)
            elif isinstance(kind, dict) and kind.get("type") in _NESTED:
                sub_cls = _NESTED[kind["type"]]
                if list(kind.get("fields", [])) != list(sub_cls._fields):
                    raise ValueError(
                        f"{name}: field {field!r} stores {kind['type']} fields "
                        f"{kind.get('fields')}, this mfpt-jax has "
                        f"{list(sub_cls._fields)}"
                    )
                values[field] = sub_cls(
                    *(array(f"{field}.{s}") for s in sub_cls._fields)
                )
            else:
                raise ValueError(f"{name}: field {field!r} has layout {kind!r}")
    obj = cls(**values)
    if cls is TabularMDP and not as_numpy:
        from mfpt_jax import _checks

        _checks.mdp(obj)
    return obj
