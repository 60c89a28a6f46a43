"""Closed-loop behaviour of build/ROVController.fmu with the real build/ROVPlant.fmu (issue 3, section 3).

Both FMUs are loaded through fmpy (FMU2Slave: instantiate, parameters, initialization) and then
stepped by a small loop of raw fmi2GetReal/fmi2SetReal/fmi2DoStep calls, in either exchange scheme:

* Gauss-Seidel: at t the controller gets the plant's z_p(t), steps, and the plant steps with the
  command just computed (no delay);
* Jacobi (what libcosim, ecos and fmpy's simulate_ssp do): both get the other's outputs at t, then
  both step, so the plant applies the command computed from z_p(t - h) (one step of delay).

Every case is one run in a process pool, computed once per module; the tests assert on the
recorded trajectories.  Thresholds are the issue's: 1 cm / 0.5 deg regulation over 40-70 s,
detection within 0.2 s of the fault and never before, isolation within 0.5 s, post-fault excursion
at most 0.2 m / 5 deg, back within 1 cm / 0.5 deg by 100 s, |T| <= T_max.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import zipfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"
T_FAULT = 70.0
PHI_REF = math.radians(30.0)
T_MAX = 3000.0
NOMINAL = {"p1": 3000.0, "p2": 807.0, "p3": 1345.0, "p4": 10.8, "p5": 923.0,
           "p6": 1000.0, "p7": 738.0, "p8": 336.0, "p9": 50.0}
DEFAULT_STEP = 0.01  # the controller's DefaultExperiment stepSize (checked below)

PLANT_OUT = ("x", "y", "phi", "x_dot", "y_dot", "phi_dot", "T1_actual", "T2_actual", "T3_actual", "T4_actual")
CTRL_IN = ("x", "y", "phi")
CTRL_OUT = ("T1", "T2", "T3", "T4", "xi1", "xi2", "xi3", "s1", "s2", "s3", "t_detect", "t_isolate",
            "fault_estimate", "isolation_confidence")
PLANT_IN = ("T1", "T2", "T3", "T4")


def alternating(sign: int) -> dict[str, float]:
    """The paper's 10 % mismatch: p1 +10 %, p2 -10 %, p3 +10 %, ... (sign=-1: the mirror image)."""
    return {name: v * (1.0 + 0.1 * sign * (1 if i % 2 == 0 else -1))
            for i, (name, v) in enumerate(NOMINAL.items())}


def random_plant(seed: int) -> dict[str, float]:
    """Parameters uniformly within +-10 % of nominal, current up to 0.2 m/s from any direction."""
    rng = np.random.default_rng(seed)
    par = {name: v * rng.uniform(0.9, 1.1) for name, v in NOMINAL.items()}
    speed = 0.2 * math.sqrt(rng.uniform())
    direction = rng.uniform(0.0, 2.0 * math.pi)
    par["Vcx"] = speed * math.cos(direction)
    par["Vcy"] = speed * math.sin(direction)
    return par


@dataclass(frozen=True)
class Case:
    name: str
    h: float = DEFAULT_STEP
    scheme: str = "gs"
    t_end: float = 110.0
    plant: tuple[tuple[str, float | int], ...] = ()
    ctrl: tuple[tuple[str, float | int | bool], ...] = ()
    #: (time, (x_ref, y_ref, phi_ref)): the set point moves at that time
    ref_move: tuple[float, tuple[float, float, float]] | None = None


@dataclass
class Run:
    case: Case
    t: np.ndarray
    plant: dict[str, np.ndarray]
    ctrl: dict[str, np.ndarray]
    fault_thruster: int
    fault_detected: bool
    errors: list[str] = field(default_factory=list)

    def window(self, t0: float, t1: float = math.inf) -> np.ndarray:
        return (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)

    def deviation(self, mask: np.ndarray) -> tuple[float, float, float]:
        """max |x-1| [m], max |y-1| [m], max |phi-30 deg| [deg] over the mask."""
        p = self.plant
        return (float(np.max(np.abs(p["x"][mask] - 1.0))), float(np.max(np.abs(p["y"][mask] - 1.0))),
                float(np.degrees(np.max(np.abs(p["phi"][mask] - PHI_REF)))))


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------

_UINT_P = ctypes.POINTER(ctypes.c_uint)
_DBL_P = ctypes.POINTER(ctypes.c_double)
_GET_SET_REAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, _UINT_P, ctypes.c_size_t, _DBL_P)
_DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def fmu_file(model: str) -> Path:
    p = BUILD / f"{model}.fmu"
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: build it with `.venv/bin/python fmus/build.py --out build`")
    return p


_UNPACK_ROOT: list[Path] = []  # set in the test process and in every pool worker (initializer)


def _set_unpack_root(root: str) -> None:
    _UNPACK_ROOT[:] = [Path(root)]


@lru_cache(maxsize=None)
def _unpacked(model: str) -> tuple[str, object]:
    """Each FMU is unpacked once per module run (into pytest's temporary directory)."""
    d = _UNPACK_ROOT[0] / model
    if not d.exists():
        with zipfile.ZipFile(fmu_file(model)) as zf:
            zf.extractall(d)
    return str(d), read_model_description(str(d / "modelDescription.xml"))


class _Slave:
    """An instantiated, initialised FMU with raw-call accessors for the hot loop."""

    def __init__(self, model: str, instance: str, h: float, params: dict[str, float | int | bool],
                 messages: list[str]) -> None:
        unzip, md = _unpacked(model)
        self.vars = {v.name: v for v in md.modelVariables}
        self.messages = messages

        def logger(component: object, name: bytes, status: int, category: bytes, message: bytes) -> None:
            if status >= 2:  # warning and worse
                messages.append(f"{model}: [{status}] {message.decode(errors='replace')}")

        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=model, instanceName=instance)
        self.fmu.instantiate(loggingOn=False, callbacks=None)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in params.items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type == "Integer":
                self.fmu.setInteger([v.valueReference], [int(value)])
            else:
                self.fmu.setBoolean([v.valueReference], [bool(value)])
        self.fmu.exitInitializationMode()
        dll = self.fmu.dll
        self._get = _GET_SET_REAL(("fmi2GetReal", dll))
        self._set = _GET_SET_REAL(("fmi2SetReal", dll))
        self._step = _DO_STEP(("fmi2DoStep", dll))
        self.c = ctypes.c_void_p(self.fmu.component)
        self.h = h

    def refs(self, names: tuple[str, ...]) -> ctypes.Array:
        return (ctypes.c_uint * len(names))(*[self.vars[n].valueReference for n in names])

    def get(self, vr: ctypes.Array, buf: ctypes.Array) -> None:
        if self._get(self.c, vr, len(vr), buf) > 1:
            raise RuntimeError(f"fmi2GetReal failed: {self.messages}")

    def set(self, vr: ctypes.Array, buf: ctypes.Array) -> None:
        if self._set(self.c, vr, len(vr), buf) > 1:
            raise RuntimeError(f"fmi2SetReal failed: {self.messages}")

    def step(self, t: float) -> None:
        if self._step(self.c, t, self.h, 1) > 1:
            raise RuntimeError(f"fmi2DoStep(t={t}) failed: {self.messages}")

    def get_int(self, name: str) -> int:
        return int(self.fmu.getInteger([self.vars[name].valueReference])[0])

    def get_bool(self, name: str) -> bool:
        return bool(self.fmu.getBoolean([self.vars[name].valueReference])[0])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def simulate(case: Case) -> Run:
    """Run one closed loop; the time grid is n*h from an integer counter."""
    messages: list[str] = []
    plant = _Slave("ROVPlant", "plant", case.h, dict(case.plant), messages)
    ctrl = _Slave("ROVController", "controller", case.h, dict(case.ctrl), messages)
    n = int(round(case.t_end / case.h))
    vr_py, vr_ci, vr_co, vr_pi = (plant.refs(PLANT_OUT), ctrl.refs(CTRL_IN), ctrl.refs(CTRL_OUT),
                                  plant.refs(PLANT_IN))
    y = (ctypes.c_double * len(PLANT_OUT))()
    u = (ctypes.c_double * len(CTRL_OUT))()
    T = (ctypes.c_double * 4)()
    rec_p = np.empty((n, len(PLANT_OUT)))
    rec_c = np.empty((n, len(CTRL_OUT)))
    y_np = np.ctypeslib.as_array(y)
    u_np = np.ctypeslib.as_array(u)
    jacobi = case.scheme == "jacobi"
    vr_ref = ctrl.refs(("x_ref", "y_ref", "phi_ref"))
    k_move = int(round(case.ref_move[0] / case.h)) if case.ref_move else -1
    try:
        for k in range(n):
            t = k * case.h
            if k == k_move:
                ctrl.set(vr_ref, (ctypes.c_double * 3)(*case.ref_move[1]))
            plant.get(vr_py, y)
            if jacobi:
                ctrl.get(vr_co, u)  # the command computed at the previous point (or at init)
                T[:] = u[0:4]
                ctrl.set(vr_ci, y)  # x, y, phi are the first three plant outputs
                plant.set(vr_pi, T)
                ctrl.step(t)
                plant.step(t)
                ctrl.get(vr_co, u)  # record what the controller computed from z_p(t)
            else:
                ctrl.set(vr_ci, y)
                ctrl.step(t)
                ctrl.get(vr_co, u)
                T[:] = u[0:4]
                plant.set(vr_pi, T)
                plant.step(t)
            rec_p[k] = y_np
            rec_c[k] = u_np
        thruster, detected = ctrl.get_int("fault_thruster"), ctrl.get_bool("fault_detected")
    finally:
        plant.close()
        ctrl.close()
    return Run(case=case, t=np.arange(n) * case.h,
               plant={nm: rec_p[:, i] for i, nm in enumerate(PLANT_OUT)},
               ctrl={nm: rec_c[:, i] for i, nm in enumerate(CTRL_OUT)},
               fault_thruster=thruster, fault_detected=detected, errors=messages)


# ---------------------------------------------------------------------------------------------
# The cases of issue 3, section 3
# ---------------------------------------------------------------------------------------------

def _items(d: dict) -> tuple:
    return tuple(sorted(d.items()))


STUCK_T2 = {"fault_thruster": 2, "fault_type": 1, "fault_time": T_FAULT, "fault_value": 2000.0}
PAPER = {f"paper-{scheme}-h{h:g}-{'+' if sign > 0 else '-'}": Case(
    name=f"paper {scheme} h={h:g} pert {'+' if sign > 0 else '-'}", h=h, scheme=scheme, t_end=110.0,
    plant=_items({**alternating(sign), **STUCK_T2}))
    for scheme in ("gs", "jacobi") for h in (DEFAULT_STEP, 0.001) for sign in (1, -1)
    if sign > 0 or h == DEFAULT_STEP}  # the mirrored mismatch at the default step only (time budget)

FAULT_KINDS = {"stuck+2000": (1, 2000.0), "stuck-2000": (1, -2000.0), "dead": (1, 0.0),
               "incipient->2000": (2, 2000.0)}
# Sliding is established (and detection armed) by ~3 s, so the matrix injects at 30 s and stops
# 2 s later: enough for isolation within 0.5 s, and it keeps the matrix cheap.
MATRIX_FAULT_TIME = 30.0
MATRIX = {f"fault-T{k}-{kind}": Case(
    name=f"T{k} {kind}", t_end=MATRIX_FAULT_TIME + 2.0, scheme="jacobi" if k % 2 else "gs",
    plant=_items({**alternating(1 if k <= 2 else -1), "fault_thruster": k, "fault_type": ft,
                  "fault_time": MATRIX_FAULT_TIME, "fault_value": val, "fault_tau": 5.0}))
    for k in range(1, 5) for kind, (ft, val) in FAULT_KINDS.items()}

RANDOM = {f"random-{seed}": Case(name=f"fault-free seed {seed}", t_end=150.0,
                                 scheme="jacobi" if seed % 2 else "gs", plant=_items(random_plant(seed)))
          for seed in range(20)}

RECONFIG = {f"reconfig-{on}": Case(name=f"paper, reconfiguration {'on' if on else 'off'}", t_end=100.0,
                                   plant=_items({**alternating(1), **STUCK_T2}),
                                   ctrl=_items({"reconfig_enabled": bool(on)}))
            for on in (0, 1)}

# A set-point move restarts the reaching phase: detection must disarm, not fire, and re-arm.
MOVE = {"setpoint-move": Case(name="set point moves at 40 s, T3 stuck at -2000 N at 70 s", t_end=75.0,
                              scheme="jacobi",
                              plant=_items({**alternating(-1), "fault_thruster": 3, "fault_type": 1,
                                            "fault_time": T_FAULT, "fault_value": -2000.0}),
                              ref_move=(40.0, (2.0, 0.5, math.radians(60.0))))}

ALL_CASES = {**PAPER, **MATRIX, **RANDOM, **RECONFIG, **MOVE}


@pytest.fixture(scope="module", autouse=True)
def unpack_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ctrl-loop")
    for model in ("ROVPlant", "ROVController"):  # fail early and clearly if not built
        with zipfile.ZipFile(fmu_file(model)) as zf:
            zf.extractall(root / model)
    _set_unpack_root(str(root))
    return root


@pytest.fixture(scope="module")
def runs(unpack_root: Path) -> dict[str, Run]:
    keys = sorted(ALL_CASES, key=lambda k: -ALL_CASES[k].t_end / ALL_CASES[k].h)  # longest first
    with ProcessPoolExecutor(max_workers=min(4, os.cpu_count() or 2), initializer=_set_unpack_root,
                             initargs=(str(unpack_root),)) as pool:
        results = dict(zip(keys, pool.map(simulate, [ALL_CASES[k] for k in keys])))
    for k, r in results.items():
        assert not r.errors, f"{k}: the FMUs logged warnings/errors: {r.errors}"
    return results


def _report(lines: list[str]) -> None:
    for line in lines:
        log.info(line)
    print("\n" + "\n".join(lines))


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------

def test_default_step_is_declared() -> None:
    _, md = _unpacked("ROVController")
    assert float(md.defaultExperiment.stepSize) == pytest.approx(DEFAULT_STEP)


@pytest.mark.parametrize("key", sorted(PAPER))
def test_paper_scenario(runs: dict[str, Run], key: str) -> None:
    r = runs[key]
    lines = [f"{r.case.name}:"]
    # regulation before the fault
    dx, dy, dphi = r.deviation(r.window(40.0, T_FAULT))
    lines.append(f"  40-70 s: |x-1| <= {dx:.2e} m, |y-1| <= {dy:.2e} m, |phi-30deg| <= {dphi:.2e} deg")
    assert dx <= 0.01 and dy <= 0.01 and dphi <= 0.5
    # detection within 0.2 s after the fault, never before
    t_det = r.ctrl["t_detect"]
    assert np.all(t_det[r.t < T_FAULT] < 0), "detection before the fault"
    td, ti = float(t_det[-1]), float(r.ctrl["t_isolate"][-1])
    lines.append(f"  detected {td - T_FAULT:.3f} s after the fault, T{r.fault_thruster} isolated "
                 f"{ti - T_FAULT:.3f} s after it (confidence {r.ctrl['isolation_confidence'][-1]:.3f}, "
                 f"fault_estimate {r.ctrl['fault_estimate'][-1]:.1f} N)")
    assert r.fault_detected and T_FAULT < td <= T_FAULT + 0.2
    assert r.fault_thruster == 2 and T_FAULT < ti <= T_FAULT + 0.5
    assert r.ctrl["fault_estimate"][-1] == pytest.approx(2000.0, abs=20.0)
    # through the fault
    dx, dy, dphi = r.deviation(r.window(T_FAULT))
    lines.append(f"  after the fault: |x-1| <= {dx:.4f} m, |y-1| <= {dy:.4f} m, |phi-30deg| <= {dphi:.3f} deg")
    assert dx <= 0.2 and dy <= 0.2 and dphi <= 5.0
    dx, dy, dphi = r.deviation(r.window(100.0))
    lines.append(f"  from 100 s: |x-1| <= {dx:.2e} m, |y-1| <= {dy:.2e} m, |phi-30deg| <= {dphi:.2e} deg")
    assert dx <= 0.01 and dy <= 0.01 and dphi <= 0.5
    # thrust bound
    tmax = max(float(np.max(np.abs(r.ctrl[f"T{i}"]))) for i in range(1, 5))
    lines.append(f"  max |T_i| commanded = {tmax:.1f} N")
    assert tmax <= T_MAX
    # observation error bound (controller_c/README.md, "Observer"): at all times
    # |e_1,2| <= (T_max + |T_bar|) / (p1_min e omega) = 0.027 m/s, |e_3| <= 0.075 rad/s; fault-free
    # once sliding |e_i| <= D_i / omega^2 < 1e-4 (D = design bound of |d_dot|)
    e = [np.abs(r.plant[v] - r.ctrl[f"xi{i}"]) for i, v in enumerate(("x_dot", "y_dot", "phi_dot"), 1)]
    e_all = [float(np.max(ei)) for ei in e]
    pre = r.window(10.0, T_FAULT - 1e-6)
    e_pre = [float(np.max(ei[pre])) for ei in e]
    lines.append(f"  observation error: max |e| = {e_all[0]:.2e} m/s, {e_all[1]:.2e} m/s, {e_all[2]:.2e} rad/s; "
                 f"10-70 s: {e_pre[0]:.2e}, {e_pre[1]:.2e}, {e_pre[2]:.2e}")
    assert e_all[0] <= 0.03 and e_all[1] <= 0.03 and e_all[2] <= 0.08
    assert max(e_pre) <= 1e-4
    _report(lines)


def test_every_thruster_and_fault_kind_is_isolated(runs: dict[str, Run]) -> None:
    lines = [f"fault matrix (fault at {MATRIX_FAULT_TIME:g} s): thruster, kind, scheme, detection / "
             "isolation delay, confidence, fault_estimate vs actual"]
    wrong = []
    for key in sorted(MATRIX):
        r = runs[key]
        k = dict(r.case.plant)["fault_thruster"]
        td = float(r.ctrl["t_detect"][-1]) - MATRIX_FAULT_TIME
        ti = float(r.ctrl["t_isolate"][-1]) - MATRIX_FAULT_TIME
        lines.append(f"  {r.case.name:22} {r.case.scheme:6} detect {td:6.3f} s  isolate {ti:6.3f} s  "
                     f"T{r.fault_thruster}  conf {r.ctrl['isolation_confidence'][-1]:.3f}  "
                     f"estimate {r.ctrl['fault_estimate'][-1]:8.1f} N (actual "
                     f"{r.plant[f'T{k}_actual'][-1]:8.1f} N)")
        assert np.all(r.ctrl["t_detect"][r.t < MATRIX_FAULT_TIME] < 0), f"{key}: detection before the fault"
        if r.fault_thruster != k or not (0 < td and 0 < ti <= 2.0):
            wrong.append(key)
        # the estimate follows the actual thrust (also while an incipient fault is still growing)
        actual = float(r.plant[f"T{k}_actual"][-1])
        assert abs(float(r.ctrl["fault_estimate"][-1]) - actual) <= 0.05 * 2000.0, \
            f"{key}: fault_estimate {r.ctrl['fault_estimate'][-1]} vs actual {actual}"
    _report(lines)
    assert not wrong, f"wrong or missing isolation: {wrong}"


def test_abrupt_faults_are_isolated_within_half_a_second(runs: dict[str, Run]) -> None:
    for key in sorted(MATRIX):
        r = runs[key]
        if dict(r.case.plant)["fault_type"] == 1:
            assert float(r.ctrl["t_isolate"][-1]) - MATRIX_FAULT_TIME <= 0.5, key


def test_fault_free_random_runs_never_detect(runs: dict[str, Run]) -> None:
    lines = ["20 seeded fault-free runs (params +-10 %, current <= 0.2 m/s any direction), 150 s:"]
    for key in sorted(RANDOM, key=lambda k: int(k.split("-")[1])):
        r = runs[key]
        p = dict(r.case.plant)
        s_peak = [float(np.max(np.abs(r.ctrl[f"s{i}"][r.window(10.0)]))) for i in (1, 2, 3)]
        lines.append(f"  {key:10} Vc=({p['Vcx']:+.3f},{p['Vcy']:+.3f})  max|s| after 10 s = "
                     f"{s_peak[0]:.1e} {s_peak[1]:.1e} {s_peak[2]:.1e}  detected={r.fault_detected}")
        assert not r.fault_detected and np.all(r.ctrl["t_detect"] < 0), f"{key}: false detection"
        dx, dy, dphi = r.deviation(r.window(40.0))
        assert dx <= 0.01 and dy <= 0.01 and dphi <= 0.5, f"{key}: not regulated ({dx}, {dy}, {dphi})"
    _report(lines)


def test_reconfiguration_buys_tolerance(runs: dict[str, Run]) -> None:
    on, off = runs["reconfig-1"], runs["reconfig-0"]
    assert on.fault_thruster == 2 and off.fault_thruster == 2  # both isolate; only one reconfigures

    def figures(r: Run) -> tuple[float, float, float]:
        m = r.window(T_FAULT)
        pos = np.hypot(r.plant["x"][m] - 1.0, r.plant["y"][m] - 1.0)
        yaw = np.degrees(np.abs(r.plant["phi"][m] - PHI_REF))
        iae = float(np.sum(pos) * r.case.h)
        return float(np.max(pos)), float(np.max(yaw)), iae

    p_on, y_on, i_on = figures(on)
    p_off, y_off, i_off = figures(off)
    _report([f"post-fault (70-100 s) with reconfiguration: max position error {p_on:.4f} m, max yaw error "
             f"{y_on:.3f} deg, integral |pos err| {i_on:.4f} m s",
             f"                  without reconfiguration: max position error {p_off:.4f} m, max yaw error "
             f"{y_off:.3f} deg, integral |pos err| {i_off:.4f} m s"])
    assert p_off >= 5.0 * p_on and i_off >= 10.0 * i_on


def test_setpoint_move_disarms_and_rearms_detection(runs: dict[str, Run]) -> None:
    r = runs["setpoint-move"]
    assert np.all(r.ctrl["t_detect"][r.t < T_FAULT] < 0), "the set-point move was taken for a fault"
    td, ti = float(r.ctrl["t_detect"][-1]), float(r.ctrl["t_isolate"][-1])
    assert r.fault_thruster == 3 and T_FAULT < td <= T_FAULT + 0.2 and ti <= T_FAULT + 0.5
    m = r.window(68.0, T_FAULT)
    assert np.max(np.abs(r.plant["x"][m] - 2.0)) <= 0.01 and np.max(np.abs(r.plant["y"][m] - 0.5)) <= 0.01
    assert np.degrees(np.max(np.abs(r.plant["phi"][m] - math.radians(60.0)))) <= 0.5
