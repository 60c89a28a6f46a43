"""The Dask worker plugin that ships files to every worker (see :mod:`cosim.campaign.shipping`).
Imported only by :meth:`cosim.campaign.executors.DaskExecutor.ship`: it needs ``distributed``."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from .shipping import SHIPPED, shipped_name, write_files

__all__ = ["ShippedFiles", "ship"]


class ShippedFiles(WorkerPlugin):
    """Writes its files into the worker's shipped-file folder when the worker takes the plugin."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = files               # shipped name (sha256/filename) -> content

    def setup(self, worker: Any) -> None:
        write_files(self.files)


def ship(client: Any, paths: list[Path]) -> list[str]:
    """Registers the files at ``paths`` with every worker of ``client``'s cluster (also those that
    join later); returns the names tasks use for them (``shipped:<sha256>/<filename>``)."""
    names, files = [], {}
    for p in map(Path, paths):
        data = p.read_bytes()
        names.append(shipped_name(data, p.name))
        files[names[-1]] = data
    key = hashlib.sha256("\n".join(sorted(files)).encode()).hexdigest()[:16]
    client.register_plugin(ShippedFiles(files), name=f"rov-cosim-fmus-{key}")
    return [SHIPPED + n for n in names]
