"""The two FMUs of another git revision, built outside the checkout (for before/after comparisons).

:func:`build_revision` exports the revision's tree with ``git archive`` into a directory under the
system's temporary directory (never the checkout, its build/ or its .git worktree list) and runs
that tree's own ``fmus/build.py`` on it, for the native FMI 2.0 binaries only.  The result is kept
under the full commit id, so a second comparison against the same revision does not rebuild; a
half-finished build is never reused (the directory is renamed into place when complete).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["build_revision", "resolve_commit", "BaselineError"]


class BaselineError(RuntimeError):
    """The revision cannot be resolved, exported or built (the message says which and why)."""


def resolve_commit(rev: str, repo: Path = ROOT) -> str:
    r = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                       capture_output=True, text=True)
    if r.returncode != 0 or not r.stdout.strip():
        raise BaselineError(f"baseline: {rev!r} is not a commit of the repository at {repo}")
    return r.stdout.strip()


def build_revision(rev: str, repo: Path = ROOT, python: str = sys.executable,
                   cache: Path | None = None) -> tuple[Path, Path]:
    """(plant, controller) FMI 2.0 FMUs of ``rev``, built from that revision's own sources and build script."""
    commit = resolve_commit(rev, repo)
    base = cache if cache is not None else Path(tempfile.gettempdir()) / f"rov-baseline-{os.getuid()}"
    final = base / commit
    fmus = (final / "build" / "ROVPlant.fmu", final / "build" / "ROVController.fmu")
    if all(f.is_file() for f in fmus):
        return fmus
    if final.exists():   # left incomplete by hand (builds are renamed into place only when done)
        shutil.rmtree(final, ignore_errors=True)
    base.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{commit[:12]}.", dir=base))
    try:
        tar = work / "tree.tar"
        with tar.open("wb") as fh:
            r = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", commit], stdout=fh,
                               stderr=subprocess.PIPE, text=True)
        if r.returncode != 0:
            raise BaselineError(f"baseline: git archive {commit[:12]} failed: {r.stderr.strip()}")
        with tarfile.open(tar) as tf:
            tf.extractall(work / "src", filter="data")
        tar.unlink()
        r = subprocess.run([python, str(work / "src" / "fmus" / "build.py"), "--out", str(work / "src" / "build"),
                            "--fmi", "2", "--native-only"], capture_output=True, text=True, cwd=work / "src")
        if r.returncode != 0:
            raise BaselineError(f"baseline: building the FMUs of {commit[:12]} failed:\n{r.stdout[-2000:]}"
                                f"{r.stderr[-2000:]}")
        if final.exists():   # another process finished the same build meanwhile
            shutil.rmtree(work, ignore_errors=True)
        else:
            os.replace(work / "src", final)
            shutil.rmtree(work, ignore_errors=True)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    missing = [str(f) for f in fmus if not f.is_file()]
    if missing:
        raise BaselineError(f"baseline: the build of {commit[:12]} made no {', '.join(missing)}")
    return fmus
