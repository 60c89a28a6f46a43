"""The controller's design claims over many more cases than the FMU loop can afford, on the C
closed-loop harness (controller_c/sim_main.c: plant_c + controller_c linked directly, the same
Gauss-Seidel/Jacobi exchange as an FMI master, no FMI layer).

* the assumptions behind the thresholds hold: the true lumped uncertainty stays inside the
  observer's bound rho_obs, and the fault-free surface envelope stays well below the detection
  threshold (controller_c/README.md derives a factor of about 30; at least 5 is required here);
* the fault matrix under random plants and currents: every thruster, every fault kind, is isolated.
"""

from __future__ import annotations

import os
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
S_THRESHOLD = (4e-3, 4e-3, 4e-4)
RHO_OBS = (0.15, 0.15, 0.1)
FAULTS = [(1, 2000.0), (1, -2000.0), (1, 0.0), (2, 2000.0)]


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("harness") / "rov_sim"
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{ROOT / 'plant_c'}",
           f"-I{ROOT / 'controller_c'}", str(ROOT / "controller_c" / "sim_main.c"),
           str(ROOT / "controller_c" / "rov_controller.c"), str(ROOT / "plant_c" / "rov_plant.c"), "-lm",
           "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def _run(exe: Path, opts: dict[str, object]) -> dict[str, float]:
    args = [str(exe)] + [f"{k}={v}" for k, v in opts.items()]
    res = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, f"{' '.join(args)}: {res.stderr}"
    return {k: float(v) for k, v in (item.split("=") for item in res.stdout.split())}


def _many(exe: Path, cases: list[dict[str, object]]) -> list[dict[str, float]]:
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        return list(pool.map(lambda c: _run(exe, c), cases))


def test_fault_free_envelopes_respect_the_derived_bounds(harness: Path) -> None:
    cases = ([dict(seed=s, ft=0, tend=150.0, h=0.01, scheme="jacobi" if s % 2 else "gs") for s in range(30)] +
             [dict(seed=s, ft=0, tend=150.0, h=0.001, scheme="jacobi" if s % 2 else "gs") for s in range(6)])
    res = _many(harness, cases)
    detected = [c for c, r in zip(cases, res) if r["t_detect"] >= 0]
    assert not detected, f"false detections: {detected}"
    for i in range(3):
        d = max(r[f"d{i + 1}"] for r in res)
        env = max(r[f"s_env{i + 1}"] for r in res)
        print(f"axis {i + 1}: max |d| after arming {d:.3e} (bound {RHO_OBS[i]}), max |s| {env:.3e} "
              f"(threshold {S_THRESHOLD[i]}, margin {S_THRESHOLD[i] / env:.0f}x)")
        assert d <= RHO_OBS[i], f"axis {i + 1}: lumped uncertainty {d} exceeds rho_obs {RHO_OBS[i]}"
        assert env <= S_THRESHOLD[i] / 5.0, f"axis {i + 1}: envelope {env} too close to the threshold"
    assert max(max(r["pre_dx"], r["pre_dy"]) for r in res) <= 0.01
    assert max(r["pre_dphi_deg"] for r in res) <= 0.5


def test_fault_matrix_under_random_plants(harness: Path) -> None:
    # the fault at 30 s (sliding and detection are established by ~3 s), 10 s of recovery
    cases = [dict(seed=s, ft=k, ftype=ft, fval=v, ftau=5.0, ftime=30.0, tend=40.0,
                  scheme="jacobi" if (s + k) % 2 else "gs")
             for s in range(5) for k in range(1, 5) for ft, v in FAULTS]
    res = _many(harness, cases)
    wrong = [c for c, r in zip(cases, res) if int(r["thruster"]) != c["ft"]]
    assert not wrong, f"wrong isolation: {wrong}"
    for c, r in zip(cases, res):
        assert 30.0 < r["t_detect"] <= 30.2 + (0.3 if c["ftype"] == 2 else 0.0), c
        assert r["t_isolate"] - 30.0 <= (0.5 if c["ftype"] == 1 else 1.0), c
        assert max(r["post_dx"], r["post_dy"]) <= 0.2 and r["post_dphi_deg"] <= 5.0, (c, r)
        assert r["Tmax_cmd"] <= 3000.0
        assert r["conf"] >= 0.9, (c, r["conf"])
