"""Sanitizer builds for the hardening checks, made from an FMU's own sources/ so that they work for
any source FMU (and match what a user compiling our source FMU gets):

* ``asan``: AddressSanitizer + UndefinedBehaviorSanitizer (clang), no recovery from UB;
* ``tsan``: ThreadSanitizer, for the concurrency check;
* ``plain``: gcc -O2 (the driver for valgrind and the long run).

``sanitized_fmu(fmu, kind, out)`` writes ``out/<kind>/<Model>.fmu`` (the FMU with its binary replaced)
and returns its description; ``driver(kind, out)`` builds hardening/fmu_loop.c with the same runtime.
A sanitized .so needs its runtime in the process: a driver built with the same -fsanitize flags, or
for Python ``LD_PRELOAD=asan_runtime()`` (see :func:`asan_env`).
"""
from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fmu_info import FmuInfo, describe  # noqa: E402

log = logging.getLogger(__name__)

HERE = Path(__file__).resolve().parent
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"

FLAGS = {
    "asan": ["clang", "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
             "-fno-omit-frame-pointer"],
    "tsan": ["clang", "-O1", "-g", "-fsanitize=thread"],
    "plain": ["gcc", "-O2", "-g"],
}


class BuildError(RuntimeError):
    """A compiler call failed; the message holds the command and the compiler's output."""


def _run(cmd: list[str]) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{p.stdout}{p.stderr}")


def asan_runtime() -> Path:
    """The shared ASan runtime of the installed clang (it carries the UBSan handlers too)."""
    out = subprocess.run(["clang", "-print-file-name=libclang_rt.asan-x86_64.so"],
                         capture_output=True, text=True, check=True).stdout.strip()
    p = Path(out)
    if not p.is_file():
        raise BuildError(f"clang has no ASan runtime at {p} (apt-get install libclang-rt-14-dev)")
    return p


def asan_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a Python process that loads ASan builds: the runtime preloaded, leaks of the
    interpreter itself not reported, any sanitizer report fatal."""
    env = dict(os.environ if base is None else base)
    env["LD_PRELOAD"] = str(asan_runtime())
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=1:halt_on_error=1"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    return env


def sanitized_fmu(fmu: Path, kind: str, out: Path) -> FmuInfo:
    """Rebuild `fmu`'s binary from its sources with the `kind` flags; returns the new FMU's info."""
    if kind not in FLAGS:
        raise ValueError(f"unknown build kind {kind!r}; one of {sorted(FLAGS)}")
    work = out / kind / (Path(fmu).stem + ".unpacked")
    if work.exists():
        shutil.rmtree(work)
    info = describe(Path(fmu), work)
    if not info.source_files:
        raise BuildError(f"{fmu} lists no SourceFiles: it cannot be rebuilt")
    src = [str(work / "sources" / s) for s in info.source_files]
    binary = info.binary
    binary.parent.mkdir(parents=True, exist_ok=True)
    _run(FLAGS[kind] + ["-std=c99", "-shared", "-fPIC", "-fvisibility=hidden",
                        "-I", str(work / "sources"), "-I", str(FMI_HEADERS), *src, "-lm", "-o", str(binary)])
    target = out / kind / Path(fmu).name
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(work.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(work).as_posix())
    log.info("built %s (%s)", target, kind)
    return describe(target, work)


def driver(kind: str, out: Path) -> Path:
    """hardening/fmu_loop.c built with the `kind` runtime, as out/<kind>/fmu_loop."""
    exe = out / kind / "fmu_loop"
    exe.parent.mkdir(parents=True, exist_ok=True)
    _run(FLAGS[kind] + ["-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(FMI_HEADERS),
                        str(HERE / "fmu_loop.c"), "-o", str(exe), "-ldl", "-lpthread"])
    return exe


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Build sanitizer variants of FMUs and of the C driver.")
    ap.add_argument("fmus", nargs="+", type=Path)
    ap.add_argument("--kind", choices=sorted(FLAGS), default="asan")
    ap.add_argument("--out", type=Path, default=Path("/tmp/hardening-san"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="sanbuild: %(message)s")
    try:
        for f in args.fmus:
            sanitized_fmu(f, args.kind, args.out)
        driver(args.kind, args.out)
    except (BuildError, OSError, zipfile.BadZipFile) as e:
        log.error("%s", e)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
