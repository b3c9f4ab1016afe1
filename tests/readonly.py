"""A fixture that makes a folder read-only for the test process, also as root."""

from __future__ import annotations

import builtins
import errno
import os
from pathlib import Path

import pytest


@pytest.fixture(name="read_only")
def read_only_fixture(monkeypatch):
    """Makes a folder read-only for this process: chmod, and (since root ignores
    modes) every open of a path inside it for writing fails as on a read-only
    filesystem."""

    def apply(folder: Path):
        folder = os.path.realpath(folder)
        inside = lambda p: os.path.realpath(os.fspath(p)).startswith(folder + os.sep)  # noqa: E731
        write_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
        real_open, real_builtin, real_mkdir = os.open, builtins.open, os.mkdir

        def os_open(p, flags, *a, **k):
            if flags & write_flags and inside(p):
                raise OSError(errno.EROFS, "Read-only file system", os.fspath(p))
            return real_open(p, flags, *a, **k)

        def builtin_open(p, mode="r", *a, **k):
            if isinstance(p, str | os.PathLike) and set(mode) & set("wax+"):
                if inside(p):
                    raise OSError(errno.EROFS, "Read-only file system", os.fspath(p))
            return real_builtin(p, mode, *a, **k)

        def mkdir(p, *a, **k):
            if inside(p):
                raise OSError(errno.EROFS, "Read-only file system", os.fspath(p))
            return real_mkdir(p, *a, **k)

        for f in os.listdir(folder):
            os.chmod(os.path.join(folder, f), 0o444)
        os.chmod(folder, 0o555)
        monkeypatch.setattr(os, "open", os_open)
        monkeypatch.setattr(builtins, "open", builtin_open)
        monkeypatch.setattr(os, "mkdir", mkdir)
        return folder

    folders = []
    yield lambda folder: folders.append(folder) or apply(folder)
    for f in folders:  # let pytest clean up
        os.chmod(f, 0o755)
