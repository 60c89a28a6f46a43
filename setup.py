"""Build hooks (the metadata is in pyproject.toml).

* The wheel carries the built FMUs and the SSP as package data (``cosim/data/fmus/``), so that an
  installed ``rov-cosim run`` works from any directory: they are taken from ``build/`` (made by
  ``scripts/bootstrap.sh``) or, in a checkout where they are missing, built here with
  ``fmus/build.py`` (needs gcc and fmpy in the building Python: ``pip install --no-build-isolation``).
* setuptools' own build output goes to ``.setuptools/`` instead of ``build/`` (which holds the FMUs)
  and its egg-info there too, not into the repository root.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build import build
from setuptools.command.build_py import build_py
from setuptools.command.egg_info import egg_info

ROOT = Path(__file__).resolve().parent
WORK = ".setuptools"
FMU_DIR = ROOT / "build"
SHIPPED = ("ROVPlant.fmu", "ROVController.fmu", "rov_system.ssp")


class Build(build):
    def initialize_options(self) -> None:
        super().initialize_options()
        self.build_base = os.path.join(WORK, "build")


class EggInfo(egg_info):
    def initialize_options(self) -> None:
        super().initialize_options()
        os.makedirs(ROOT / WORK, exist_ok=True)
        self.egg_base = WORK


def _make_fmus() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    steps = [[sys.executable, str(ROOT / "fmus" / "build.py"), "--out", str(FMU_DIR)],
             [sys.executable, "-m", "cosim", "pack-ssp", "--fmus", str(FMU_DIR), "-o", str(FMU_DIR / SHIPPED[2])]]
    for cmd in steps:
        p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(
                "rov-ftc-fmu: the wheel ships the built FMUs, and building them failed:\n  " + " ".join(cmd) + "\n"
                + (p.stderr or p.stdout).strip()[-2000:] + "\nBuild them first (bash scripts/bootstrap.sh), or "
                "install with `pip install --no-build-isolation .` from a Python that has fmpy, with gcc.")


class BuildPy(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install runs from the checkout, whose build/ the lookup finds
        if not all((FMU_DIR / f).is_file() for f in SHIPPED):
            _make_fmus()
        dest = Path(self.build_lib) / "cosim" / "data" / "fmus"
        dest.mkdir(parents=True, exist_ok=True)
        for f in SHIPPED:
            shutil.copyfile(FMU_DIR / f, dest / f)


setup(cmdclass={"build": Build, "egg_info": EggInfo, "build_py": BuildPy})
