"""Compiles ``_fastloop.c`` into a cached shared library on first use."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("_fastloop.c")
# -ffp-contract=off: t0 + n*h must round as Python's float arithmetic does (no fused multiply-add).
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]


class BuildError(RuntimeError):
    """The C compiler is missing or rejected the fast-loop source."""


def cache_dir() -> Path:
    """Where compiled libraries are kept (created on demand)."""
    env = os.environ.get("ROV_COSIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "rov-cosim"


def compiler() -> str:
    """The C compiler to use: ``$CC`` or the first of cc, gcc, clang on PATH."""
    cc = os.environ.get("CC")
    if cc:
        return cc
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    raise BuildError("no C compiler found (set CC or install gcc) to build the fast stepping loop")


def _compiler_id(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"cannot run the C compiler {cc!r}: {exc}") from exc
    return out.stdout.splitlines()[0] if out.stdout else cc


def library_file() -> Path:
    """Path of the compiled library for the current source, compiler and flags (may not exist)."""
    cc = compiler()
    digest = hashlib.sha256()
    digest.update(SOURCE.read_bytes())
    digest.update(_compiler_id(cc).encode())
    digest.update(" ".join(CFLAGS).encode())
    digest.update(sys.platform.encode())
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    return cache_dir() / f"fastloop-{digest.hexdigest()[:16]}{suffix}"


def build() -> Path:
    """Returns the compiled library, compiling it if this source has not been compiled yet."""
    target = library_file()
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    cc = compiler()
    # Compile to a private name and rename: parallel workers may race to build the same library.
    fd, tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".tmp", dir=target.parent)
    os.close(fd)
    cmd = [cc, *CFLAGS, str(SOURCE), "-o", tmp]
    log.info("compiling the fast stepping loop: %s", " ".join(cmd))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise BuildError(f"{cc} failed to compile {SOURCE.name} (exit {proc.returncode}): "
                             f"{proc.stderr.strip()}")
        os.replace(tmp, target)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"cannot compile {SOURCE.name} with {cc!r}: {exc}") from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target
