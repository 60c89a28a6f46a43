"""rov_system.ssp runs in libcosim, ecos and fmpy's simulate_ssp (each in a child process) and gives
what our master gives: libcosim equals our Jacobi run to 1e-9 (relative to each signal's peak, at
least absolute 1e-9), every engine reaches the same detection and isolation outcome."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.engines import DEFAULT_RECORD, EngineError, run_engine
from cosim.run import simulate
from cosim.scenario import load_scenario
from cosim.ssp import pack_rov_ssp

ROOT = Path(__file__).resolve().parents[1]
PLANT, CTRL = ROOT / "build" / "ROVPlant.fmu", ROOT / "build" / "ROVController.fmu"
pytestmark = pytest.mark.skipif(not (PLANT.is_file() and CTRL.is_file()), reason="FMUs not built (fmus/build.py)")

STEP = 0.01


@pytest.fixture(scope="module")
def ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return pack_rov_ssp(PLANT, CTRL, tmp_path_factory.mktemp("ssp") / "rov_system.ssp", load_scenario(), step=STEP)


@pytest.fixture(scope="module")
def ours_jacobi():
    sc = load_scenario().with_overrides(exchange="jacobi", step=STEP)
    r = simulate(sc, PLANT, CTRL)
    assert r.completed
    return r


@pytest.fixture(scope="module")
def engines(ssp: Path) -> dict[str, dict[str, np.ndarray]]:
    return {e: run_engine(e, ssp, stop=150.0) for e in ("libcosim", "ecos", "fmpy")}


def _aligned(ours, theirs: dict[str, np.ndarray], name: str) -> tuple[np.ndarray, np.ndarray]:
    # engines report after each step (t = h, 2h, ...); our row n is t_n, row 0 the initial values
    n = len(theirs["time"])
    np.testing.assert_allclose(theirs["time"], ours.time[1:n + 1], rtol=0, atol=1e-9)
    return ours[name][1:n + 1].astype(float), theirs[name]


def test_every_engine_runs_the_whole_horizon(engines) -> None:
    for e, cols in engines.items():
        assert len(cols["time"]) == 15000, e
        assert cols["time"][-1] == pytest.approx(150.0), e
        # ecos goes on with zeros after a failed instantiate: the plant must really have moved
        assert abs(cols["plant.x"][-1] - 1.0) < 1e-2 and abs(cols["plant.y"][-1] - 1.0) < 1e-2, e


def test_libcosim_equals_our_jacobi_master(engines, ours_jacobi) -> None:
    lc = engines["libcosim"]
    worst = {}
    for name in DEFAULT_RECORD:
        a, b = _aligned(ours_jacobi, lc, name)
        scale = max(1.0, float(np.max(np.abs(b))))
        worst[name] = float(np.max(np.abs(a - b)))
        assert worst[name] <= 1e-9 * scale, (name, worst[name], scale)
    # positions agree far below the tolerance (measured ~1e-13 m)
    assert worst["plant.x"] < 1e-11 and worst["plant.phi"] < 1e-11


def test_ecos_follows_the_same_trajectory(engines, ours_jacobi) -> None:
    for name in ("plant.x", "plant.y", "plant.phi", "controller.xi1", "controller.s3", "controller.T3"):
        a, b = _aligned(ours_jacobi, engines["ecos"], name)
        scale = max(1.0, float(np.max(np.abs(b))))
        # ecos accumulates time as t += h, which moves the 70 s fault instant by rounding only
        assert np.max(np.abs(a - b)) <= 1e-7 * scale, name


def test_fmpy_simulate_ssp_converges_to_the_same_trajectory(engines, ours_jacobi) -> None:
    fm = engines["fmpy"]
    t = fm["time"]
    for name in ("plant.x", "plant.y", "plant.phi"):
        a, b = _aligned(ours_jacobi, fm, name)
        # fmpy starts every connector at 0 (no initial propagation): a transient difference that
        # the closed loop removes; afterwards the runs agree
        assert np.max(np.abs(a - b)[t >= 40.0]) < 1e-6, name
        assert np.max(np.abs(a - b)[t < 1.0]) > 0, "fmpy's zero start was expected to show"


def test_every_engine_reaches_the_same_fdi_outcome(engines, ours_jacobi) -> None:
    t_det = ours_jacobi["controller.t_detect"][-1]
    t_iso = ours_jacobi["controller.t_isolate"][-1]
    assert 70.0 <= t_det <= 70.2 and ours_jacobi["controller.fault_thruster"][-1] == 2
    for e, cols in engines.items():
        assert cols["controller.fault_thruster"][-1] == 2, e
        assert cols["controller.fault_detected"][-1] == 1, e
        assert cols["controller.t_detect"][-1] == pytest.approx(t_det, abs=1e-6), e
        assert cols["controller.t_isolate"][-1] == pytest.approx(t_iso, abs=1e-6), e


def test_a_broken_archive_fails_in_the_child_not_here(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ssp"
    bad.write_bytes(b"not a zip")
    for e in ("libcosim", "ecos"):
        with pytest.raises(EngineError, match=e):
            run_engine(e, bad, stop=1.0, step=STEP, timeout=60)
