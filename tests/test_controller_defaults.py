"""The controller has its defaults twice: rov_ctrl_default_params() in controller_c (what the C
unit tests and any program linking the core run, so what controller_c/README.md's design figures
were measured with) and the start values of fmus/ROVController/variables.toml (what the FMU runs).
They must be the same numbers, or the documented figures do not describe the FMU."""

from __future__ import annotations

import ctypes
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# rov_ctrl_params in declaration order (controller_c/rov_controller.h), FMU names for arrays
_DOUBLES = ["p1", "p2", "p3", "p4", "p5", "p6", "p7", "p8", "p9", "Vcx", "Vcy", "d_a", "T_max",
            "lambda1", "lambda2", "lambda3", "rho1", "rho2", "rho3", "width1", "width2", "width3",
            "force_noise_xy", "force_noise_yaw", "rho_obs1", "rho_obs2", "rho_obs3", "rho_alarm",
            "q_dist1", "q_dist2", "q_dist3", "sigma_design1", "sigma_design2", "sigma_design3",
            "sigma_floor1", "sigma_floor2", "sigma_floor3", "sigma_vel1", "sigma_vel2", "sigma_vel3",
            "noise_memory", "h_obs_max", "h_comm_max",
            "ref_v_max", "ref_a_max", "ref_r_max", "ref_alpha_max", "t_arm", "detect_kappa",
            "detect_kappa_sigma", "detect_h", "base_tau", "t_rearm", "iso_window_min", "iso_window_max",
            "iso_memory", "iso_z", "iso_confidence_min", "iso_explained_min", "T_redundant"]
_INTS = ["redundant_thruster", "fdi_enabled", "reconfig_enabled", "reserved"]


class Params(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in _DOUBLES] + [(n, ctypes.c_int) for n in _INTS]


@pytest.fixture(scope="module")
def core_defaults(tmp_path_factory: pytest.TempPathFactory) -> dict[str, float]:
    so = tmp_path_factory.mktemp("ctrl_defaults") / "librov_controller.so"
    cmd = ["gcc", "-std=c99", "-O1", "-shared", "-fPIC", "-Wall", "-Wextra", "-Werror",
           str(ROOT / "controller_c" / "rov_controller.c"), "-lm", "-o", str(so)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    lib = ctypes.CDLL(str(so))
    lib.rov_ctrl_check_params.restype = ctypes.c_int
    par = Params()
    lib.rov_ctrl_default_params(ctypes.byref(par))
    msg = ctypes.create_string_buffer(256)
    assert lib.rov_ctrl_check_params(ctypes.byref(par), msg, ctypes.c_size_t(256)) == 0, msg.value
    return {n: getattr(par, n) for n in _DOUBLES + _INTS}


def test_the_struct_mirror_has_the_c_size(core_defaults: dict[str, float]) -> None:
    # the doubles and 4 ints: no padding, as the header promises (FMU-state bytes all defined)
    assert ctypes.sizeof(Params) == len(_DOUBLES) * 8 + 4 * 4
    assert core_defaults["reserved"] == 0


def test_fmu_start_values_are_the_core_defaults(core_defaults: dict[str, float]) -> None:
    with (ROOT / "fmus" / "ROVController" / "variables.toml").open("rb") as f:
        spec = tomllib.load(f)
    starts = {v["name"]: v["start"] for v in spec["variable"] if v["causality"] == "parameter"}
    assert set(starts) == set(core_defaults) - {"reserved"}, "an FMU parameter without a core field or v.v."
    differ = {n: (starts[n], core_defaults[n]) for n in starts if float(starts[n]) != float(core_defaults[n])}
    assert not differ, f"FMU start value vs rov_ctrl_default_params: {differ}"


def test_controller_nominal_model_is_the_plant_default(core_defaults: dict[str, float]) -> None:
    """DESIGN.md section 3: the plant's default parameters are the nominal ones the controller is
    designed with (the scenarios perturb the plant from there), d_a = (0.8 + 0.5) sin(pi/4) included."""
    with (ROOT / "fmus" / "ROVPlant" / "variables.toml").open("rb") as f:
        plant = {v["name"]: v.get("start") for v in tomllib.load(f)["variable"]}
    shared = [f"p{i}" for i in range(1, 10)] + ["Vcx", "Vcy", "d_a", "T_max"]
    differ = {n: (plant[n], core_defaults[n]) for n in shared if float(plant[n]) != core_defaults[n]}
    assert not differ, f"plant start value vs controller nominal: {differ}"
