"""Where the FMUs and the SSP come from: one lookup for every subcommand.

In this order: the files named explicitly (``--plant``/``--controller``, ``--fmus DIR``, a
campaign file's ``simulation.plant``), else ``build/`` of the working directory, else ``build/``
of the source checkout this package runs from, else the copies shipped in the package
(``cosim/data/fmus/``: the wheel carries them, ``scripts/bootstrap.sh`` refreshes them in a
checkout). An installed ``rov-cosim run --out x`` thus works from any directory.
"""

from __future__ import annotations

from pathlib import Path

from .errors import FMUError

__all__ = ["PLANT_FMU", "CONTROLLER_FMU", "SSP_FILE", "BUILD_HINT", "PACKAGED", "candidate_dirs",
           "find_fmus", "find_ssp"]

PLANT_FMU, CONTROLLER_FMU, SSP_FILE = "ROVPlant.fmu", "ROVController.fmu", "rov_system.ssp"
PACKAGED = Path(__file__).resolve().parent / "data" / "fmus"
_CHECKOUT = Path(__file__).resolve().parents[1]

BUILD_HINT = ("name them with --fmus DIR or --plant FMU --controller FMU; in the source checkout "
              "`bash scripts/bootstrap.sh` builds them into build/ (or `.venv/bin/python fmus/build.py --out build`)")


def candidate_dirs(cwd: Path | None = None) -> list[Path]:
    """The directories searched when no FMU is named, in order."""
    dirs = [(cwd or Path.cwd()) / "build"]
    if (_CHECKOUT / "fmus" / "build.py").is_file():  # running from a checkout, not an installed wheel
        dirs.append(_CHECKOUT / "build")
    dirs.append(PACKAGED)
    out: list[Path] = []
    for d in dirs:
        d = d.resolve()
        if d not in out:
            out.append(d)
    return out


def find_fmus(fmu_dir: str | Path | None = None, plant: str | Path | None = None,
              controller: str | Path | None = None, cwd: Path | None = None, fmi: int = 2) -> tuple[Path, Path]:
    """(plant, controller) FMU paths: the given ones, else both from the first directory of
    :func:`candidate_dirs` that holds both (its fmi3/ folder for ``fmi = 3``). Raises
    :class:`FMUError` (with the directories searched and how to get the FMUs) if a file does not
    exist."""
    def gen(d: Path) -> Path:
        return d if fmi == 2 else d / "fmi3"
    if fmu_dir is not None:
        d = gen(Path(fmu_dir))
        found = (Path(plant) if plant else d / PLANT_FMU, Path(controller) if controller else d / CONTROLLER_FMU)
    elif plant and controller:
        found = (Path(plant), Path(controller))
    else:
        dirs = [gen(d) for d in candidate_dirs(cwd)]
        base = next((d for d in dirs if (d / PLANT_FMU).is_file() and (d / CONTROLLER_FMU).is_file()), None)
        if base is None:
            searched = ", ".join(str(d) for d in dirs)
            missing = PLANT_FMU if not plant else CONTROLLER_FMU
            raise FMUError(missing, "load", detail=f"no {missing} given and none found in {searched}; {BUILD_HINT}")
        found = (Path(plant) if plant else base / PLANT_FMU, Path(controller) if controller else base / CONTROLLER_FMU)
    for p in found:
        if not p.is_file():
            raise FMUError(p.name, "load", detail=f"no such file: {p.resolve()}"
                           + (f"; {BUILD_HINT}" if p.name in (PLANT_FMU, CONTROLLER_FMU) else ""))
    return found


def find_ssp(path: str | Path | None = None, cwd: Path | None = None) -> Path:
    """The SSP archive: the given one, else rov_system.ssp of the first directory that has one."""
    if path is not None:
        return Path(path)
    for d in candidate_dirs(cwd):
        if (d / SSP_FILE).is_file():
            return d / SSP_FILE
    raise FMUError(SSP_FILE, "load", detail=f"none found in {', '.join(map(str, candidate_dirs(cwd)))}; "
                   "`rov-cosim pack-ssp -o FILE` writes one")
