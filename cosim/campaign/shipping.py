"""FMUs shipped to the workers of a Dask cluster, for workers that share no file system with the
machine running the campaign (``rov-cosim campaign --scheduler ADDR --ship-fmus``).

The campaign registers a worker plugin (:mod:`cosim.campaign.worker_plugin`) holding the bytes of
both FMUs; the scheduler gives it to every worker, also to one that joins later, and the worker
writes them to ``<its temp folder>/rov-cosim-fmus/<sha256>/<name>`` (:func:`write_files`) before it
runs a task.  The tasks name the FMUs ``shipped:<sha256>/<name>``, which :func:`resolve` turns into
that file on the worker: the name is fixed by the content, so a worker never runs another
campaign's binaries.  This module does not import Dask (every run calls :func:`resolve`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

__all__ = ["SHIPPED", "ShippingError", "resolve", "shipped_dir", "shipped_name", "write_files"]

SHIPPED = "shipped:"


class ShippingError(RuntimeError):
    """A task names a shipped FMU the worker does not have."""


def shipped_dir() -> Path:
    return Path(tempfile.gettempdir()) / "rov-cosim-fmus"


def shipped_name(data: bytes, filename: str) -> str:
    """Where a file lands under :func:`shipped_dir`: ``<sha256 of the content>/<filename>``."""
    return f"{hashlib.sha256(data).hexdigest()}/{filename}"


def write_files(files: dict[str, bytes]) -> None:
    """Writes ``{shipped name: content}`` under :func:`shipped_dir`, each file atomically."""
    for name, data in files.items():
        dst = shipped_dir() / name
        if dst.is_file() and dst.stat().st_size == len(data):
            continue                 # the name is the content's hash: already there
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, dst)         # a task never sees a half-written FMU


def resolve(path: str) -> str:
    """The file a task's FMU path names on this machine: itself, or the shipped copy."""
    if not path.startswith(SHIPPED):
        return path
    local = shipped_dir() / path[len(SHIPPED):]
    if not local.is_file():
        raise ShippingError(f"{path}: not shipped to this worker (no {local})")
    return str(local)
