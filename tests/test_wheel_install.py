"""The package as a user installs it: build the wheel from a copy of the checkout, install it into
a fresh virtual environment, and run ``rov-cosim`` from a directory that has no ``build/``.

Offline: the wheel is built without build isolation and installed with ``--no-deps``; the new
environment sees the dependencies (fmpy, numpy, ...) of the project's own environment through a
``.pth`` line, never the checkout's ``cosim``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from fmi_support import copy_checkout

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"
SHIPPED = ("ROVPlant.fmu", "ROVController.fmu", "rov_system.ssp")
pytestmark = pytest.mark.skipif(not all((BUILD / f).is_file() for f in SHIPPED),
                                reason="FMUs not built (scripts/bootstrap.sh)")


def _tracked_copy(dest: Path, with_fmus: bool = True) -> Path:
    """The files git tracks (what a fresh clone has), plus (``with_fmus``) the FMUs bootstrap built."""
    copy_checkout(dest)
    if not (dest / "setup.py").exists() and (ROOT / "setup.py").exists():  # not yet committed
        shutil.copy2(ROOT / "setup.py", dest / "setup.py")
    if not with_fmus:
        return dest
    (dest / "build").mkdir(exist_ok=True)
    for f in SHIPPED:
        shutil.copy2(BUILD / f, dest / "build" / f)
    return dest


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, Path]:
    base = tmp_path_factory.mktemp("wheel")
    src = _tracked_copy(base / "src")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "--disable-pip-version-check", "-w", str(base / "dist"), str(src)],
                       capture_output=True, text=True, cwd=base, timeout=300)
    assert p.returncode == 0, p.stderr
    wheel = next((base / "dist").glob("rov_ftc_fmu-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies of the project's environment, not its (editable) cosim: a path in a .pth is
    # appended after the new environment's own site-packages, and .pth files in it are not read
    (site / "project-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    p = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                        "--no-index", "--disable-pip-version-check", str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    work = base / "elsewhere"
    work.mkdir()
    return src, env_dir, work, wheel


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return env


def test_the_build_leaves_setuptools_output_out_of_the_fmu_folder(installed) -> None:
    src, _, _, wheel = installed
    assert sorted(p.name for p in (src / "build").iterdir()) == sorted(SHIPPED)   # no build/lib, bdist.*
    assert not list(src.glob("*.egg-info"))
    names = zipfile.ZipFile(wheel).namelist()
    for f in SHIPPED:
        assert f"cosim/data/fmus/{f}" in names


def test_installed_rov_cosim_runs_the_paper_scenario_from_any_directory(installed) -> None:
    _, env_dir, work, _ = installed
    exe = env_dir / "bin" / "rov-cosim"
    p = subprocess.run([str(exe), "run", "--stop", "75", "--out", "x", "--no-plots"], capture_output=True,
                       text=True, cwd=work, env=_clean_env(), timeout=300)
    assert p.returncode == 0, p.stderr
    assert "detected at 70.0" in p.stdout and "isolated T2" in p.stdout
    s = json.loads((work / "x" / "summary.json").read_text())
    assert s["completed"] and s["isolation"]["thruster"] == 2
    # the FMUs are the installed copies, and the package is the installed one, not the checkout
    info = subprocess.run([str(exe), "info"], capture_output=True, text=True, cwd=work, env=_clean_env(), timeout=120)
    assert info.returncode == 0, info.stderr
    first = info.stdout.splitlines()[0]
    assert first.startswith(str(env_dir)) and "cosim/data/fmus/ROVPlant.fmu" in first, first
    where = subprocess.run([str(env_dir / "bin" / "python"), "-c", "import cosim; print(cosim.__file__)"],
                           capture_output=True, text=True, cwd=work, env=_clean_env())
    assert where.stdout.startswith(str(env_dir)), where.stdout


def test_installed_subcommands_share_the_lookup_and_override_it(installed) -> None:
    _, env_dir, work, _ = installed
    exe = str(env_dir / "bin" / "rov-cosim")

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([exe, *args], capture_output=True, text=True, cwd=work, env=_clean_env(), timeout=300)

    v = run("validate")
    assert v.returncode == 0 and "cosim/data/fmus/ROVController.fmu: ok" in v.stdout, v.stdout + v.stderr
    pk = run("pack-ssp", "-o", "mine.ssp")
    assert pk.returncode == 0 and (work / "mine.ssp").is_file(), pk.stderr
    c = run("campaign", "shipped", "--runs", "1", "--out", "camp", "--no-plots", "-q")
    assert c.returncode == 0, c.stderr
    header = json.loads((work / "camp" / "campaign.json").read_text())
    assert "cosim/data/fmus/ROVPlant.fmu" in header["plant_source"]
    # an explicit --fmus wins, and a wrong one says what to do
    bad = run("run", "--fmus", "nowhere", "--stop", "1", "--out", "y")
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1
    assert str(work / "nowhere" / "ROVPlant.fmu") in bad.stderr and "--plant FMU --controller FMU" in bad.stderr
    assert "python fmus/build.py" not in bad.stderr.replace(".venv/bin/python fmus/build.py", "")


def test_a_wheel_from_a_fresh_clone_builds_the_fmus_it_ships(tmp_path: Path) -> None:
    # `pip install <checkout>` before any bootstrap: the build hook makes the FMUs (gcc, fmpy)
    src = _tracked_copy(tmp_path / "src", with_fmus=False)
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "--disable-pip-version-check", "-w", str(tmp_path / "dist"), str(src)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr
    names = zipfile.ZipFile(next((tmp_path / "dist").glob("*.whl"))).namelist()
    assert all(f"cosim/data/fmus/{f}" in names for f in SHIPPED)
    assert not (src / "build" / "lib").exists() and not list(src.glob("*.egg-info"))
