"""Shared pieces of tests/test_hardening_*.py: which FMUs the repository defines, where their built
archives are, and unpacked private copies of them (build/ is rebuilt by others at any time).

HARDENING_FMU_DIR (or ROV_FMU_DIR) points the suite at other builds of the same FMUs (sanitizers).
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from fmu_info import FmuInfo, describe  # noqa: E402


def fmu_dir() -> Path:
    """HARDENING_FMU_DIR, else ROV_FMU_DIR (the FMI suites' variable), else build/."""
    return Path(os.environ.get("HARDENING_FMU_DIR") or os.environ.get("ROV_FMU_DIR") or ROOT / "build")


def defined_models() -> list[str]:
    """Every FMU the repository defines (fmus/<Model>/variables.toml): each must be built."""
    return sorted(p.parent.name for p in (ROOT / "fmus").glob("*/variables.toml"))


def private_copy(model: str, dest: Path) -> FmuInfo:
    """Copy <fmu_dir>/<model>.fmu into dest and unpack it there."""
    src = fmu_dir() / f"{model}.fmu"
    if not src.is_file():
        raise FileNotFoundError(f"{src} missing: build it with `.venv/bin/python fmus/build.py --out build`")
    dest.mkdir(parents=True, exist_ok=True)
    fmu = dest / src.name
    shutil.copyfile(src, fmu)
    return describe(fmu, dest / "unpacked")
