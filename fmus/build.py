#!/usr/bin/env python3
"""Build every FMU of this repository: fmus/<Model>/variables.toml -> <out>/<Model>.fmu.

    .venv/bin/python fmus/build.py --out build [--models ROVPlant,ROVController]
                                   [--cflags "..."] [--cc gcc] [--sanitize] [--force] [-v]

For each model: generate modelDescription.xml, the C variable table and documentation/index.html
from the spec, stage sources/ (every .c and .h the binary is made of, the FMI 2.0 headers taken
from the installed fmpy), compile the shared library FROM THE STAGED sources/ (so the source FMU is
known to be complete), check its dynamic symbols, and pack the .fmu.  A model whose inputs and
flags are unchanged is not recompiled.  --sanitize builds ASan+UBSan binaries into
<out>/sanitize (or --out if given explicitly together with --sanitize).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import fmugen  # noqa: E402
from fmuspec import ModelSpec, SpecError, find_specs, load_spec  # noqa: E402

log = logging.getLogger("fmus.build")

# -ffp-contract=off: no fused multiply-add, which gcc emits by default on aarch64 (and on x86_64
# with -mfma): the same C gives the same doubles on every target (cross-platform tests compare them).
BASE_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off",
               "-fvisibility=hidden", "-include", "fmu_glibc_compat.h"]  # see fmus/common/fmu_glibc_compat.h
# -Bsymbolic: calls inside the library never bind to another FMU's symbols (Reference-FMUs#215);
# --no-undefined: a missing function is a link error here, not a dlopen error at the user's.
BASE_LDFLAGS = ["-shared", "-Wl,-Bsymbolic", "-Wl,--no-undefined"]
SANITIZE_CFLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                   "-fno-sanitize-recover=undefined"]
SANITIZE_LDFLAGS = ["-fsanitize=address,undefined"]
FMI_HEADERS: dict[int, list[str]] = {2: ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"],
                                     3: ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"]}
#: The layer binding fmu_core.c to one FMI generation; every other file of common/ goes into both.
LAYER_C = {2: "fmu_layer.c", 3: "fmu3_layer.c"}
COMMON = HERE / "common"
PLATFORM = "linux64"
# Fixed timestamp for zip entries: the same inputs give the same .fmu bytes.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class Target:
    """One platform a binary is built for (`name` is the FMI 3.0 platform tuple)."""

    name: str
    fmi2_platform: str | None      # binaries/<this>/ in an FMI 2.0 FMU; None: not an FMI 2.0 platform
    cc: str
    tool_prefix: str               # of nm/objdump for this target's binaries
    suffix: str
    cflags: tuple[str, ...]
    ldflags: tuple[str, ...]
    debian_package: str
    native: bool = False


NATIVE = Target("x86_64-linux", "linux64", "gcc", "", ".so", tuple(BASE_CFLAGS), tuple(BASE_LDFLAGS), "gcc",
                native=True)
# mingw-w64: FMI2_Export / FMI3_Export are __declspec(dllexport) on _WIN32, so the DLL exports the
# API functions only; -static-libgcc leaves KERNEL32 and the C runtime as the only dependencies;
# __USE_MINGW_ANSI_STDIO: C99 printf (%zu, %g) from the static mingw runtime, not msvcrt's.
# --no-insert-timestamp, --disable-auto-image-base (else hashed from the output path): the same
# inputs give the same DLL bytes (and .fmu); the DLL stays relocatable (DYNAMIC_BASE).
WIN64 = Target("x86_64-windows", "win64", "x86_64-w64-mingw32-gcc", "x86_64-w64-mingw32-", ".dll",
               ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-D__USE_MINGW_ANSI_STDIO=1"),
               ("-shared", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp",
                "-Wl,--disable-auto-image-base", "-Wl,--no-undefined"), "gcc-mingw-w64-x86-64")
AARCH64 = Target("aarch64-linux", None, "aarch64-linux-gnu-gcc", "aarch64-linux-gnu-", ".so", tuple(BASE_CFLAGS),
                 tuple(BASE_LDFLAGS), "gcc-aarch64-linux-gnu")
#: Targets per FMI generation (FMI 2.0 has no standard platform name for aarch64 Linux).
TARGETS: dict[int, tuple[Target, ...]] = {2: (NATIVE, WIN64), 3: (NATIVE, AARCH64, WIN64)}
#: Windows DLLs a binary may import: the kernel and the C runtime, nothing the user must install.
WINDOWS_SYSTEM_DLLS = re.compile(r"(?i)^(kernel32|msvcrt|ucrtbase|api-ms-win-crt-[a-z0-9-]+)\.dll$")


class BuildError(RuntimeError):
    """A model could not be built; the message says which step failed and why."""


def fmi_header_dir(generation: int = 2) -> Path:
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI_HEADERS[generation] if not (d / h).exists()]
    if missing:
        raise BuildError(f"fmpy at {d} lacks the FMI {generation}.0 headers {missing}")
    return d


def common_files(generation: int) -> list[Path]:
    other = {LAYER_C[g] for g in LAYER_C if g != generation}
    return [p for p in sorted(COMMON.glob("*.[ch]")) if p.name not in other]


def stage_sources(spec: ModelSpec, stage: Path, generation: int = 2) -> tuple[dict[str, str], list[str]]:
    """Collect sources/ as {name: text}; return it and the .c files in compile order."""
    files: dict[str, str] = {}

    def add(name: str, text: str, origin: str) -> None:
        if name in files and files[name] != text:
            raise BuildError(f"{spec.model_identifier}: two different files named {name} in sources/ ({origin})")
        files[name] = text

    mid = spec.model_identifier
    add("fmu_config.h", fmugen.c_config_h(spec), "generated")
    add(f"{mid}_vars.h", fmugen.c_vars_h(spec), "generated")
    add(f"{mid}_vars.c", fmugen.c_vars_c(spec), "generated")
    for p in common_files(generation):
        add(p.name, p.read_text(encoding="utf-8"), str(p))
    glue = spec.dir / spec.glue
    if not glue.exists():
        raise BuildError(f"{mid}: glue file {glue} does not exist")
    add(glue.name, glue.read_text(encoding="utf-8"), str(glue))
    for extra in sorted(spec.dir.glob("*.h")):  # model-local headers next to the glue
        add(extra.name, extra.read_text(encoding="utf-8"), str(extra))
    for rel in spec.sources + spec.headers:
        p = ROOT / rel
        if not p.exists():
            raise BuildError(f"{mid}: {rel} (listed in {spec.path.name}) does not exist")
        add(p.name, p.read_text(encoding="utf-8"), str(p))
    hdr = fmi_header_dir(generation)
    for h in FMI_HEADERS[generation]:
        add(h, (hdr / h).read_text(encoding="utf-8"), str(hdr / h))
    c_files = [glue.name, f"{mid}_vars.c"] + [p.name for p in common_files(generation) if p.suffix == ".c"] + \
              [Path(rel).name for rel in spec.sources if rel.endswith(".c")]
    return files, c_files


def compile_command(cc: str, sources_dir: Path, c_files: list[str], out_so: Path,
                    cflags: list[str], ldflags: list[str]) -> list[str]:
    return [cc, *cflags, "-I", str(sources_dir), *[str(sources_dir / f) for f in c_files],
            "-o", str(out_so), *ldflags, "-lm"]


def _run_tool(target: Target, tool: str, *args: str) -> str:
    exe = target.tool_prefix + tool
    if shutil.which(exe) is None:
        raise BuildError(f"{exe} not found (Debian package binutils for {target.name}, comes with "
                         f"{target.debian_package}; scripts/bootstrap.sh installs it)")
    return subprocess.run([exe, *args], check=True, capture_output=True, text=True).stdout


def exported_symbols(so: Path, target: Target) -> set[str]:
    """Names of the functions and data the library exports (ELF dynamic symbols, PE export table)."""
    if target.suffix == ".dll":
        out = _run_tool(target, "objdump", "-p", str(so))
        names: set[str] = set()
        in_table = False
        for line in out.splitlines():
            if "[Ordinal/Name Pointer] Table" in line:
                in_table = True
            elif in_table:
                m = re.match(r"\s*\[\s*\d+\]\s+(\S+)", line)
                if m is None:
                    in_table = False
                else:
                    names.add(m.group(1))
        return names
    out = _run_tool(target, "nm", "-D", "--defined-only", str(so))
    return {parts[2] for parts in (line.split() for line in out.splitlines())
            if len(parts) >= 3 and parts[1] in "TDBRVWtdbr"}


def check_exports(so: Path, target: Target = NATIVE, prefix: str = "fmi2") -> list[str]:
    """Names of exported symbols that are not <prefix>* (must be none)."""
    return sorted(n for n in exported_symbols(so, target) if not n.startswith(prefix))


def dependencies(so: Path, target: Target) -> list[str]:
    """The shared libraries (DT_NEEDED) or DLLs (import table) the binary needs."""
    if target.suffix == ".dll":
        return re.findall(r"DLL Name:\s*(\S+)", _run_tool(target, "objdump", "-p", str(so)))
    return re.findall(r"NEEDED\s+(\S+)", _run_tool(target, "objdump", "-p", str(so)))


def glibc_versions(so: Path, target: Target = NATIVE) -> list[str]:
    out = _run_tool(target, "objdump", "-T", str(so))
    vers = sorted(set(re.findall(r"GLIBC_([0-9.]+)", out)), key=lambda s: tuple(int(x) for x in s.split(".")))
    return vers


def pack(fmu: Path, entries: dict[str, bytes]) -> None:
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, entries[name])
    os.replace(tmp, fmu)  # readers never see a half-written FMU


def binary_path(target: Target, mid: str, generation: int) -> str:
    """Path of the binary inside the FMU (FMI 2.0 section 2.1, FMI 3.0 section 2.5.1.1)."""
    plat = target.fmi2_platform if generation == 2 else target.name
    return f"binaries/{plat}/{mid}{target.suffix}"


def _check_binary(mid: str, so: Path, target: Target, generation: int) -> None:
    bad = check_exports(so, target, f"fmi{generation}")
    if bad:
        raise BuildError(f"{mid}: {so.name} ({target.name}) exports non-fmi{generation} symbols: {', '.join(bad)}")
    deps = dependencies(so, target)
    if target.suffix == ".dll":
        foreign = [d for d in deps if not WINDOWS_SYSTEM_DLLS.match(d)]
        if foreign:
            raise BuildError(f"{mid}: {so.name} ({target.name}) needs DLLs beyond the Windows system ones: {foreign}")
        log.info("%s: %s needs %s", mid, target.name, ", ".join(deps))
    else:
        log.info("%s: %s needs %s; GLIBC symbol versions %s", mid, target.name, ", ".join(deps),
                 ", ".join(glibc_versions(so, target)) or "none")


def fmu_file(out: Path, mid: str, generation: int) -> Path:
    """<out>/<Model>.fmu (FMI 2.0) or <out>/fmi3/<Model>.fmu: same file name, the generation's folder."""
    return out / f"{mid}.fmu" if generation == 2 else out / "fmi3" / f"{mid}.fmu"


def build_model(spec: ModelSpec, out: Path, cc: str, cflags: list[str], ldflags: list[str], force: bool,
                targets: tuple[Target, ...] = (NATIVE,), generation: int = 2) -> Path:
    """The FMU of one FMI generation with one binary per target; cc/cflags/ldflags are the native target's."""
    mid = spec.model_identifier
    stage = out / ".stage" / mid if generation == 2 else out / ".stage" / "fmi3" / mid
    src_dir = stage / "sources"
    files, c_files = stage_sources(spec, stage, generation)
    if generation == 2:
        md_xml = fmugen.model_description(spec, c_files)
    else:
        md_xml = fmugen.model_description_fmi3(spec)
        files["buildDescription.xml"] = fmugen.build_description(spec, c_files)
    doc = fmugen.documentation(spec, generation)
    builds: list[tuple[Target, Path, list[str]]] = []
    digest = hashlib.sha256()
    for target in targets:
        if target.native:
            target = replace(target, cc=cc, cflags=tuple(cflags), ldflags=tuple(ldflags))
        elif shutil.which(target.cc) is None:
            raise BuildError(f"{mid}: no {target.cc} for the {target.name} binary (Debian package "
                             f"{target.debian_package}; scripts/bootstrap.sh installs it)")
        so = stage / binary_path(target, mid, generation)
        cmd = compile_command(target.cc, src_dir, c_files, so, list(target.cflags), list(target.ldflags))
        cc_version = subprocess.run([target.cc, "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
        digest.update(shlex.join(cmd).encode() + "".join(cc_version).encode())
        builds.append((target, so, cmd))

    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(md_xml.encode() + doc.encode())
    stamp = stage / "stamp"
    fmu = fmu_file(out, mid, generation)
    if not force and fmu.exists() and all(so.exists() for _, so, _ in builds) and stamp.exists() \
            and stamp.read_text() == digest.hexdigest():
        log.info("%s: up to date (%s)", mid, fmu)
        return fmu

    if src_dir.exists():
        shutil.rmtree(src_dir)  # nothing stale may ship
    if (stage / "binaries").exists():
        shutil.rmtree(stage / "binaries")  # nor a binary of a target no longer built
    for name, text in files.items():
        fmugen.write_if_changed(src_dir / name, text)
    entries: dict[str, bytes] = {
        "modelDescription.xml": md_xml.encode("utf-8"),
        "documentation/index.html": doc.encode("utf-8"),
    }
    for target, so, cmd in builds:
        so.parent.mkdir(parents=True, exist_ok=True)
        log.info("%s: %s", mid, shlex.join(cmd))
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise BuildError(f"{mid}: compilation for {target.name} failed:\n{res.stderr}")
        _check_binary(mid, so, target, generation)
        entries[binary_path(target, mid, generation)] = so.read_bytes()
    for name, text in files.items():
        entries[f"sources/{name}"] = text.encode("utf-8")
    fmu.parent.mkdir(parents=True, exist_ok=True)
    pack(fmu, entries)
    fmugen.write_if_changed(stage / "modelDescription.xml", md_xml)
    stamp.write_text(digest.hexdigest())
    log.info("%s: wrote %s (GUID %s)", mid, fmu, spec.guid())
    return fmu


def interface_markdown(specs: list[ModelSpec]) -> str:
    head = ("<!-- GENERATED by `fmus/build.py --interface-md fmus/INTERFACE.md` from fmus/*/variables.toml; "
            "do not edit -->\n\n")
    return head + "\n".join(fmugen.markdown_interface(s) for s in specs)


@contextlib.contextmanager
def build_lock(out: Path):
    """Several engineers rebuild the same build/ at any time: one build per out dir at once."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".build.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fmus/build.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None, help="output directory (default: build)")
    ap.add_argument("--models", default=None, help="comma-separated model identifiers (default: all)")
    ap.add_argument("--cc", default=os.environ.get("CC", "gcc"), help="C compiler (default: $CC or gcc)")
    ap.add_argument("--cflags", default="", help="extra compiler flags, appended")
    ap.add_argument("--sanitize", action="store_true", help="ASan+UBSan build (default out: build/sanitize)")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument("--fmi", default="2,3", help="FMI generations to build, comma-separated (default: 2,3)")
    ap.add_argument("--native-only", action="store_true",
                    help="only the x86_64-linux binary (default: every platform; --sanitize implies it)")
    ap.add_argument("--interface-md", type=Path, default=None, metavar="FILE",
                    help="also write the models' interface tables (Markdown) to FILE")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(message)s")

    out = args.out if args.out is not None else (Path("build/sanitize") if args.sanitize else Path("build"))
    out = out.resolve()
    cflags = BASE_CFLAGS + (SANITIZE_CFLAGS if args.sanitize else []) + shlex.split(args.cflags)
    ldflags = BASE_LDFLAGS + (SANITIZE_LDFLAGS if args.sanitize else [])
    if args.sanitize:  # the sanitizer runtime is a shared library the importer must preload
        ldflags = [f for f in ldflags if f != "-Wl,--no-undefined"]
    native_only = args.native_only or args.sanitize
    try:
        generations = sorted({int(g) for g in args.fmi.split(",")})
        if not generations or any(g not in TARGETS for g in generations):
            raise ValueError(args.fmi)
    except ValueError:
        log.error("build failed: --fmi takes 2, 3 or 2,3, not %r", args.fmi)
        return 1
    specs = find_specs(HERE)
    wanted = set(args.models.split(",")) if args.models else None
    try:
        if wanted is not None:
            unknown = wanted - {p.parent.name for p in specs}
            if unknown:
                raise BuildError(f"unknown models {sorted(unknown)}; have {sorted(p.parent.name for p in specs)}")
            specs = [p for p in specs if p.parent.name in wanted]
        if not specs:
            raise BuildError(f"no fmus/*/variables.toml found under {HERE}")
    except BuildError as e:
        log.error("build failed: %s", e)
        return 1
    # Each model on its own: a broken model does not keep the others from being built.
    failed: list[str] = []
    loaded: list[ModelSpec] = []
    with build_lock(out):
        for path in specs:
            try:
                spec = load_spec(path)
                loaded.append(spec)
                for g in generations:
                    targets = (NATIVE,) if native_only else TARGETS[g]
                    build_model(spec, out, args.cc, cflags, ldflags, args.force, targets, g)
            except (SpecError, BuildError) as e:
                log.error("build of %s failed: %s", path.parent.name, e)
                failed.append(path.parent.name)
    if args.interface_md is not None and not failed:
        fmugen.write_if_changed(args.interface_md, interface_markdown(loaded))
        log.info("wrote %s", args.interface_md)
    if failed:
        log.error("failed: %s", ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
