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
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import fmugen  # noqa: E402
from fmuspec import ModelSpec, SpecError, find_specs, load_spec  # noqa: E402

log = logging.getLogger("fmus.build")

BASE_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden",
               "-include", "fmu_glibc_compat.h"]  # see fmus/common/fmu_glibc_compat.h
# -Bsymbolic: calls inside the library never bind to another FMU's symbols (Reference-FMUs#215);
# --no-undefined: a missing function is a link error here, not a dlopen error at the user's.
BASE_LDFLAGS = ["-shared", "-Wl,-Bsymbolic", "-Wl,--no-undefined"]
SANITIZE_CFLAGS = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                   "-fno-sanitize-recover=undefined"]
SANITIZE_LDFLAGS = ["-fsanitize=address,undefined"]
FMI_HEADERS = ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"]
COMMON = HERE / "common"
PLATFORM = "linux64"
# Fixed timestamp for zip entries: the same inputs give the same .fmu bytes.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


class BuildError(RuntimeError):
    """A model could not be built; the message says which step failed and why."""


def fmi_header_dir() -> Path:
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (d / h).exists()]
    if missing:
        raise BuildError(f"fmpy at {d} lacks the FMI 2.0 headers {missing}")
    return d


def stage_sources(spec: ModelSpec, stage: Path) -> tuple[dict[str, str], list[str]]:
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
    for p in sorted(COMMON.glob("*.[ch]")):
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
    hdr = fmi_header_dir()
    for h in FMI_HEADERS:
        add(h, (hdr / h).read_text(encoding="utf-8"), str(hdr / h))
    c_files = [glue.name, f"{mid}_vars.c"] + [p.name for p in sorted(COMMON.glob("*.c"))] + \
              [Path(rel).name for rel in spec.sources if rel.endswith(".c")]
    return files, c_files


def compile_command(cc: str, sources_dir: Path, c_files: list[str], out_so: Path,
                    cflags: list[str], ldflags: list[str]) -> list[str]:
    return [cc, *cflags, "-I", str(sources_dir), *[str(sources_dir / f) for f in c_files],
            "-o", str(out_so), *ldflags, "-lm"]


def check_exports(so: Path) -> list[str]:
    """Names of dynamic symbols the library defines that are not fmi2* (must be none)."""
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], check=True, capture_output=True,
                         text=True).stdout
    bad = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[1] in "TDBRVWtdbr" and not parts[2].startswith("fmi2"):
            bad.append(parts[2])
    return bad


def glibc_versions(so: Path) -> list[str]:
    out = subprocess.run(["objdump", "-T", str(so)], check=True, capture_output=True, text=True).stdout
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


def build_model(spec: ModelSpec, out: Path, cc: str, cflags: list[str], ldflags: list[str], force: bool) -> Path:
    mid = spec.model_identifier
    stage = out / ".stage" / mid
    src_dir = stage / "sources"
    files, c_files = stage_sources(spec, stage)
    md_xml = fmugen.model_description(spec, c_files)
    doc = fmugen.documentation(spec)
    so = stage / "binaries" / PLATFORM / f"{mid}.so"
    cmd = compile_command(cc, src_dir, c_files, so, cflags, ldflags)
    cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[:1]

    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(md_xml.encode() + doc.encode())
    digest.update(shlex.join(cmd).encode() + "".join(cc_version).encode())
    stamp = stage / "stamp"
    fmu = out / f"{mid}.fmu"
    if not force and fmu.exists() and so.exists() and stamp.exists() and stamp.read_text() == digest.hexdigest():
        log.info("%s: up to date (%s)", mid, fmu)
        return fmu

    if src_dir.exists():
        shutil.rmtree(src_dir)  # nothing stale may ship
    for name, text in files.items():
        fmugen.write_if_changed(src_dir / name, text)
    so.parent.mkdir(parents=True, exist_ok=True)
    log.info("%s: %s", mid, shlex.join(cmd))
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildError(f"{mid}: compilation failed:\n{res.stderr}")
    bad = check_exports(so)
    if bad:
        raise BuildError(f"{mid}: {so.name} exports non-fmi2 symbols: {', '.join(bad)}")
    log.info("%s: GLIBC symbol versions needed: %s", mid, ", ".join(glibc_versions(so)) or "none")

    entries: dict[str, bytes] = {
        "modelDescription.xml": md_xml.encode("utf-8"),
        f"binaries/{PLATFORM}/{mid}.so": so.read_bytes(),
        "documentation/index.html": doc.encode("utf-8"),
    }
    for name, text in files.items():
        entries[f"sources/{name}"] = text.encode("utf-8")
    out.mkdir(parents=True, exist_ok=True)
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
                build_model(spec, out, args.cc, cflags, ldflags, args.force)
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
