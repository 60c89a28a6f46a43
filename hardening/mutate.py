#!/usr/bin/env python3
"""Mutation testing of the C cores, the FMI layer and the co-simulation master (issue 13).

Not part of the suite: a command that applies one-line mutants from ``hardening/mutants.txt`` one
at a time, runs the tests that should notice, restores the file, and prints killed/survived per
mutant.

    .venv/bin/python hardening/mutate.py                 # every mutant
    .venv/bin/python hardening/mutate.py c-eq7-lambda     # just these ids (or id prefixes)
    .venv/bin/python hardening/mutate.py --list

A mutant line is ``id @@ file @@ pattern @@ replacement @@ what it changes``; ``pattern`` must
occur exactly once in ``file`` (a substring of one line), so a mutant that no longer applies is
reported as such instead of silently testing the original code.  Lines starting with ``#`` are
comments.  Which tests run follows from the file:

* ``controller_c/``, ``plant_c/``: the C unit tests, which compile the core directly (no FMU
  rebuild), gcc only;
* ``fmus/common/``: both FMUs are rebuilt (native only) into a temporary directory and the FMI
  tests run against it through ``ROV_FMU_DIR``; ``build/`` is never touched;
* ``cosim/master.py``: the master's tests.

Every test command runs with ``pytest -x`` and a timeout (a mutant that hangs is killed).  The
file is restored in a ``finally`` (also on Ctrl-C).  A mutant that does not compile (with the
project's -Werror flags, e.g. a variable left unused) is reported ``invalid`` and counts as neither
killed nor survived: it tests the compiler, not the tests.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "hardening" / "mutants.txt"
PY = str(ROOT / ".venv" / "bin" / "python")
TIMEOUT_S = 300

# the tests that should kill a mutant of a file under each prefix
TESTS: dict[str, list[str]] = {
    "controller_c/": ["tests/test_controller_core.py::test_controller_core_c_unit_tests[gcc]"],
    "plant_c/": ["tests/test_plant_core.py::test_plant_core_c_unit_tests[gcc]"],
    "fmus/common/": ["tests/test_fmi_conformance.py", "tests/test_fmi_misuse.py", "tests/test_fmi_state.py",
                     # the fast paths' fallbacks: non-finite values amid runs, outputs, wrong types
                     "tests/test_fmi_fastpath.py",
                     # builds a model of its own from the (mutated) fmus/common: tunable parameters
                     "tests/test_fmi_build.py::test_a_new_model_is_built_from_its_spec_and_glue"],
    "cosim/master.py": ["tests/test_cosim_master.py", "tests/test_cosim_engines.py", "tests/test_cosim_mission.py"],
}


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str
    pattern: str
    replacement: str
    what: str


def load(path: Path) -> list[Mutant]:
    out: list[Mutant] = []
    seen: set[str] = set()
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [p.strip() for p in line.split(" @@ ")]
        if len(parts) != 5:
            raise ValueError(f"{path}:{n}: expected 5 fields separated by ' @@ ', got {len(parts)}")
        m = Mutant(*parts)
        if m.id in seen:
            raise ValueError(f"{path}:{n}: duplicate id {m.id}")
        seen.add(m.id)
        out.append(m)
    return out


def tests_for(file: str) -> list[str]:
    for prefix, tests in TESTS.items():
        if file.startswith(prefix):
            return tests
    raise ValueError(f"no tests known for {file}")


def run(cmd: list[str], env: dict[str, str] | None = None) -> tuple[int, str]:
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S,
                              env=env, check=False)
    except subprocess.TimeoutExpired:
        return 124, f"timeout after {TIMEOUT_S} s"
    return proc.returncode, proc.stdout + proc.stderr


def c_function_at(path: Path, line: int) -> str:
    """The C test function a failed check's line belongs to (the last definition above it)."""
    name = ""
    for ln in path.read_text().splitlines()[:line]:
        m = re.match(r"static \w+ (test_\w+)\(", ln)
        if m:
            name = m.group(1)
    return name


def first_failure(output: str) -> str:
    """The failing test id and the first failed C check (with its C test function)."""
    test = next((ln.split(" ", 1)[1].split(" - ")[0] for ln in output.splitlines()
                 if ln.startswith("FAILED ")), "")
    check = next((ln.strip() for ln in output.splitlines() if "FAIL " in ln and ".c:" in ln), "")
    if check:
        check = check[check.index("FAIL "):]
        m = re.match(r"FAIL (\S+\.c):(\d+): ", check)
        if m and Path(m.group(1)).is_file():
            check = f"{c_function_at(Path(m.group(1)), int(m.group(2)))}: {check[m.end():]}"
        check = check[:140]
    return f"{test} {check}".strip()


def apply_and_test(m: Mutant, build_dir: Path, tests: list[str] | None = None) -> tuple[str, str]:
    path = ROOT / m.file
    original = path.read_text()
    if original.count(m.pattern) != 1:
        return "not-applied", f"pattern occurs {original.count(m.pattern)} times"
    mutated = original.replace(m.pattern, m.replacement)
    env = dict(os.environ)
    try:
        path.write_text(mutated)
        if m.file.startswith("fmus/common/"):
            rc, out = run([PY, "fmus/build.py", "--out", str(build_dir), "--native-only", "--fmi", "2",
                           "--force"])
            if rc != 0:
                return "invalid", "the mutant does not build"
            env["ROV_FMU_DIR"] = str(build_dir)
        rc, out = run([PY, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *(tests or tests_for(m.file))], env)
    finally:
        path.write_text(original)
    if rc == 0:
        return "survived", ""
    if "FAIL " not in out and ("error:" in out or "Error:" in out) and "failed:\n" in out:
        return "invalid", "the mutant does not compile"  # the C test wrappers assert the build
    return "killed", first_failure(out) or f"rc {rc}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ids", nargs="*", help="mutant ids or id prefixes (default: all)")
    ap.add_argument("--mutants", type=Path, default=MUTANTS)
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--table", type=Path, help="also write the results as a Markdown table to this file")
    ap.add_argument("--tests", nargs="+", help="run these pytest ids instead of the file's default tests")
    args = ap.parse_args(argv)
    mutants = load(args.mutants)
    if args.ids:
        mutants = [m for m in mutants if any(m.id.startswith(i) for i in args.ids)]
    if args.list:
        for m in mutants:
            print(f"{m.id:24s} {m.file:32s} {m.what}")
        return 0
    counts: dict[str, int] = {}
    rows: list[str] = ["| mutant | file | what it changes | result | first failure (test, C check) |",
                       "|---|---|---|---|---|"]
    build_dir = Path(tempfile.mkdtemp(prefix="rov-mutate-"))
    try:
        for m in mutants:
            t0 = time.monotonic()
            status, detail = apply_and_test(m, build_dir, args.tests)
            counts[status] = counts.get(status, 0) + 1
            print(f"{status:11s} {m.id:24s} {time.monotonic() - t0:6.1f} s  {detail}", flush=True)
            cell = detail.replace("|", "\\|").replace(str(ROOT) + "/", "")
            what = m.what.replace("|", "\\|")
            rows.append(f"| `{m.id}` | `{m.file}` | {what} | {status} | {cell} |")
    finally:
        shutil.rmtree(build_dir, ignore_errors=True)
    if args.table is not None:
        args.table.write_text("\n".join(rows) + "\n")
    total = sum(counts.values())
    killed = counts.get("killed", 0)
    print(f"{killed}/{total} killed, " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    return 0 if counts.get("not-applied", 0) == 0 and counts.get("invalid", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
