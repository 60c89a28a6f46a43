"""The campaign file: validation with one clear line, deterministic draws from (seed, index)."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.campaign import (NOMINAL, SHIPPED_CAMPAIGN, CampaignError, draw_run, load_campaign,
                            parse_campaign)

ROOT = Path(__file__).resolve().parents[1]


def shipped() -> dict:
    return tomllib.loads(SHIPPED_CAMPAIGN.read_text())


def test_shipped_campaign_is_valid_and_has_200_runs_with_fault_free_share() -> None:
    spec = load_campaign(SHIPPED_CAMPAIGN)
    assert spec.runs == 200
    draws = [draw_run(spec, i) for i in range(spec.runs)]
    free = [d for d in draws if d.fault_kind == "none"]
    assert len(free) == 40
    faulty = [d for d in draws if d.fault_kind != "none"]
    assert {d.fault_thruster for d in faulty} == {1, 2, 3, 4}
    assert {d.fault_kind for d in faulty} == {"stuck", "dead", "incipient"}
    assert any(d.fault_value > 0 for d in faulty) and any(d.fault_value < 0 for d in faulty)


def test_draws_depend_only_on_seed_and_index() -> None:
    spec = load_campaign(SHIPPED_CAMPAIGN)
    a = draw_run(spec, 17)
    # the same run drawn alone, after other runs, from a campaign with more runs: identical
    for i in range(5):
        draw_run(spec, i)
    data = shipped()
    data["campaign"]["runs"] = 1000
    assert draw_run(parse_campaign(data), 17) == a
    data["campaign"]["seed"] += 1
    assert draw_run(parse_campaign(data), 17) != a
    assert draw_run(spec, 18) != a


def test_draws_respect_the_ranges() -> None:
    spec = load_campaign(SHIPPED_CAMPAIGN)
    for i in range(200):
        d = draw_run(spec, i)
        for name, nominal in NOMINAL.items():
            assert 0.9 * nominal <= d.plant_parameters[name] <= 1.1 * nominal
        assert 0.0 <= d.current_speed <= 0.2
        assert math.isclose(math.hypot(d.Vcx, d.Vcy), d.current_speed, rel_tol=1e-12, abs_tol=1e-15)
        if d.fault_kind == "none":
            assert d.fault_thruster == 0 and d.fault_type == 0
        else:
            assert 40.0 <= d.fault_time <= 100.0
            if d.fault_kind == "dead":
                assert d.fault_value == 0.0 and d.fault_type == 1
            else:
                assert 500.0 <= abs(d.fault_value) <= 2500.0
            if d.fault_kind == "incipient":
                assert d.fault_type == 2 and 2.0 <= d.fault_tau <= 20.0


def test_parameter_perturbation_is_spread_over_the_whole_band() -> None:
    spec = load_campaign(SHIPPED_CAMPAIGN)
    f = np.array([draw_run(spec, i).plant_parameters["p1"] / NOMINAL["p1"] for i in range(200)])
    assert f.min() < 0.92 and f.max() > 1.08  # uniform on [0.9, 1.1], 200 draws


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["campaign"].update(sead=1), "campaign.sead: unknown key"),
    (lambda d: d.update(faults={}), "faults: unknown section"),
    (lambda d: d["campaign"].update(seed="x"), "campaign.seed: expected integer"),
    (lambda d: d["campaign"].pop("seed"), "campaign.seed: missing"),
    (lambda d: d["campaign"].update(runs=0), "campaign.runs: must be >= 1"),
    (lambda d: d["fault"].update(thrusters=[0, 5]), "fault.thrusters"),
    (lambda d: d["fault"].update(kinds={"stuck": 1, "flaky": 1}), "fault.kinds.flaky: unknown fault kind"),
    (lambda d: d["fault"].update(magnitude=[3000.0, 100.0]), "fault.magnitude: min 3000 is above max 100"),
    (lambda d: d["fault"].update(time=[40.0, 200.0]), "fault.time: latest fault time 200 s is not before"),
    (lambda d: d["fault"].update(sign="up"), "fault.sign"),
    (lambda d: d["parameters"].update(perturbation=1.5), "parameters.perturbation: must be in [0, 1)"),
    (lambda d: d["simulation"].update(horizon=150.005), "not a whole number of"),
    (lambda d: d["current"].update(controller_knows_current=1), "expected boolean"),
])
def test_invalid_campaign_gives_one_line_naming_the_key(edit, message) -> None:
    data = shipped()
    edit(data)
    with pytest.raises(CampaignError) as info:
        parse_campaign(data, "my.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("my.toml: ") and message in text


def test_cli_rejects_a_bad_campaign_file_with_exit_2_and_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SHIPPED_CAMPAIGN.read_text().replace("runs = 200", "runs = -3"))
    proc = subprocess.run([sys.executable, "-m", "cosim.campaign", str(bad), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "campaign.runs: must be >= 1" in lines[0], proc.stderr
    assert not (tmp_path / "out" / "runs.jsonl").exists()
