"""Deliberately broken copies of an FMU, for testing what a master does when an FMU misbehaves.

``failing_fmu(fmu, out, fail_at)`` rebuilds the FMU from its sources with its own ``fmi2DoStep``
renamed (objcopy) and a wrapper in front that answers ``fmi2Error`` for every step from
``fail_at`` on, without a log message, and notes what the master calls after that (a file named at
build time): the FMU is otherwise unchanged (same GUID, same
modelDescription), so to a master it is a real FMU that fails mid-run.
``corrupt_binary(fmu, out)`` keeps the archive valid but replaces the shared object by garbage.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fmu_info import describe  # noqa: E402
from sanbuild import FMI_HEADERS, BuildError  # noqa: E402

_WRAPPER = r"""
#include <stdio.h>
#include "fmi2Functions.h"
fmi2Status hardening_inner_fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
void hardening_inner_fmi2FreeInstance(fmi2Component);
fmi2Status hardening_inner_fmi2Terminate(fmi2Component);

/* What the master did to this FMU, one line a call, so a test can check it (CALL_LOG "" = none). */
static void note(const char *what, double t)
{
    FILE *f;
    if (CALL_LOG[0] == 0 || (f = fopen(CALL_LOG, "a")) == NULL)
        return;
    fprintf(f, "%s %.17g\n", what, t);
    fclose(f);
}

/* the deliberately broken step: fmi2Error from FAIL_AT on, without a word in the log */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior)
{
    if (t + 0.5 * h >= FAIL_AT) {
        note("dostep-error", t);
        return fmi2Error;
    }
    return hardening_inner_fmi2DoStep(c, t, h, no_set_prior);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    note("terminate", 0.0);
    return hardening_inner_fmi2Terminate(c);
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    note("free", 0.0);
    hardening_inner_fmi2FreeInstance(c);
}
"""

WRAPPED = ("fmi2DoStep", "fmi2Terminate", "fmi2FreeInstance")


def _run(cmd: list[str]) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{p.stdout}{p.stderr}")


def _repack(unpacked: Path, target: Path) -> None:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(unpacked.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(unpacked).as_posix())


def failing_fmu(fmu: Path, out: Path, fail_at: float, call_log: Path | None = None) -> Path:
    """out/<name>.fmu: `fmu` whose fmi2DoStep returns fmi2Error for steps starting at >= fail_at.
    With call_log, each refused step, fmi2Terminate and fmi2FreeInstance appends a line there."""
    work = out / (Path(fmu).stem + ".broken")
    if work.exists():
        shutil.rmtree(work)
    info = describe(Path(fmu), work / "unpacked")
    objs = work / "objs"
    objs.mkdir()
    inc = ["-I", str(info.unpacked / "sources"), "-I", str(FMI_HEADERS)]
    for k, src in enumerate(info.source_files):
        o = objs / f"{k}.o"
        _run(["gcc", "-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", *inc, "-c",
              str(info.unpacked / "sources" / src), "-o", str(o)])
        _run(["objcopy", *[a for f in WRAPPED for a in ("--redefine-sym", f"{f}=hardening_inner_{f}")], str(o)])
    wrapper = work / "wrapper.c"
    wrapper.write_text(_WRAPPER)
    log_literal = '"' + str(call_log or "").replace("\\", "\\\\").replace('"', '\\"') + '"'
    _run(["gcc", "-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", f"-DFAIL_AT={fail_at!r}",
          f"-DCALL_LOG={log_literal}", *inc, "-c",
          str(wrapper), "-o", str(objs / "wrapper.o")])
    _run(["gcc", "-shared", *map(str, sorted(objs.glob("*.o"))), "-lm", "-o", str(info.binary)])
    target = out / Path(fmu).name
    out.mkdir(parents=True, exist_ok=True)
    _repack(info.unpacked, target)
    return target


def corrupt_binary(fmu: Path, out: Path) -> Path:
    """out/<name>.fmu: a valid archive whose binaries/linux64/<id>.so is not a shared object."""
    work = out / (Path(fmu).stem + ".corrupt")
    if work.exists():
        shutil.rmtree(work)
    info = describe(Path(fmu), work)
    info.binary.write_bytes(b"\x7fELF this is not a shared object" * 64)
    target = out / Path(fmu).name
    out.mkdir(parents=True, exist_ok=True)
    _repack(work, target)
    return target
