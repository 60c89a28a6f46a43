"""FMUs shipped to the workers of a Dask cluster, for workers that share no file system with the
machine running the campaign (``rov-cosim campaign --scheduler ADDR --ship-fmus``).

The campaign registers a worker plugin holding the bytes of both FMUs; the scheduler gives it to
every worker, also to one that joins later, and the worker writes them to
``<its temp folder>/rov-cosim-fmus/<sha256>/<name>`` before it runs a task.  The tasks name the
FMUs ``shipped:<sha256>/<name>``, which :func:`resolve` turns into that file on the worker: the
name is fixed by the content, so a worker never runs another campaign's binaries.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

try:  # an optional extra; only the machine starting a shipped campaign and its workers need it
    from distributed import WorkerPlugin as _PluginBase
except ImportError:  # pragma: no cover - without dask there is no cluster to ship to
    _PluginBase = object

__all__ = ["SHIPPED", "ShippedFiles", "resolve", "ship", "shipped_dir"]

SHIPPED = "shipped:"


class ShippingError(RuntimeError):
    """A task names a shipped FMU the worker does not have."""


def shipped_dir() -> Path:
    return Path(tempfile.gettempdir()) / "rov-cosim-fmus"


def _name(data: bytes, filename: str) -> str:
    return f"{hashlib.sha256(data).hexdigest()}/{filename}"


class ShippedFiles(_PluginBase):  # type: ignore[misc, valid-type]
    """Worker plugin: writes its files into :func:`shipped_dir` when a worker takes it."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = files               # shipped name (sha256/filename) -> content

    def setup(self, worker: Any = None) -> None:
        for name, data in self.files.items():
            dst = shipped_dir() / name
            if dst.is_file() and dst.stat().st_size == len(data):
                continue                 # the name is the content's hash: already there
            dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, dst)         # a task never sees a half-written FMU


def ship(client: Any, paths: list[Path]) -> list[str]:
    """Registers the files at ``paths`` with every worker of ``client``'s cluster; returns the
    names the tasks use for them (``shipped:<sha256>/<filename>``)."""
    files = {}
    for p in paths:
        data = Path(p).read_bytes()
        files[_name(data, Path(p).name)] = data
    key = hashlib.sha256("".join(sorted(files)).encode()).hexdigest()[:16]
    client.register_plugin(ShippedFiles(files), name=f"rov-cosim-fmus-{key}")
    return [SHIPPED + _name(Path(p).read_bytes(), Path(p).name) for p in paths]


def resolve(path: str) -> str:
    """The file a task's FMU path names on this machine: itself, or the shipped copy."""
    if not path.startswith(SHIPPED):
        return path
    local = shipped_dir() / path[len(SHIPPED):]
    if not local.is_file():
        raise ShippingError(f"{path}: not shipped to this worker (no {local})")
    return str(local)
