"""Ctrl-C at every phase a user can press it: while stepping, while the outputs are written, and
in the first second of a campaign. Each keeps what was recorded, says so in one message and exits
130; a CSV is either complete or ends with a line that says it is partial.

The children get SIGINT's default disposition back (tests/proc_support.py): these tests also pass
when the suite itself runs with SIGINT ignored (`trap '' INT`, a background job of a script).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from proc_support import cosim_cmd, ctrl_c, popen_interruptible, wait_for_line

from cosim.results import PARTIAL_MARK, read_csv

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"
pytestmark = [pytest.mark.skipif(os.name != "posix", reason="SIGINT delivery"),
              pytest.mark.skipif(not (BUILD / "ROVController.fmu").is_file(), reason="FMUs not built")]


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_ctrl_c_while_stepping_keeps_what_was_recorded(tmp_path: Path) -> None:
    out = tmp_path / "o"
    proc = popen_interruptible(cosim_cmd("run", "-v", "--step", "0.001", "--stop", "400", "--out", str(out),
                                         "--no-plots", "--no-validate", "--fmus", str(BUILD)))
    assert proc.stderr is not None
    wait_for_line(proc.stderr, lambda line: "initialized; stepping" in line)  # ~400k steps to go
    ctrl_c(proc)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted at t=" in err and "Traceback" not in err
    cols = read_csv(out / "results.csv")
    n = len(cols["time"])
    assert n >= 1 and np.all(np.isfinite(cols["plant.x"]))
    assert cols["time"][-1] == pytest.approx((n - 1) * 0.001)
    s = _summary(out)
    assert not s["completed"] and "interrupted" in s["stop_reason"] and s["steps"] == n - 1
    assert math.isclose(s["t_end_s"], cols["time"][-1])
    assert s["outputs"]["csv_complete"] and s["outputs"]["csv_rows"] == n
    assert (out / "report.md").is_file()


def test_ctrl_c_while_writing_the_csv_leaves_it_marked_partial(tmp_path: Path) -> None:
    # 200k rows take seconds to format: the signal lands while the CSV is being written
    out = tmp_path / "o"
    proc = popen_interruptible(cosim_cmd("run", "-v", "--step", "0.001", "--stop", "200", "--out", str(out),
                                         "--no-validate", "--fmus", str(BUILD)))
    assert proc.stderr is not None
    seen: list[str] = []
    wait_for_line(proc.stderr, lambda line: "writing outputs to" in line, seen)
    ctrl_c(proc)
    _, err = proc.communicate(timeout=120)
    err = "".join(seen) + err
    assert proc.returncode == 130, err
    assert "interrupted while writing the outputs" in err and "Traceback" not in err
    assert "Exception ignored" not in err
    s = _summary(out)
    assert s["completed"] and s["steps"] == 200_000     # the simulation itself finished
    o = s["outputs"]
    assert o["interrupted"]
    text = (out / "results.csv").read_text()
    lines = text.splitlines()
    if o["csv_complete"]:    # the signal came after the last chunk: complete, with no marker
        assert len(lines) == 1 + 200_001 and PARTIAL_MARK not in text
    else:
        assert lines[-1].startswith(PARTIAL_MARK) and f"holds {o['csv_rows']} of the 200001 rows" in lines[-1]
        assert len(lines) == 1 + o["csv_rows"] + 1
        cols = read_csv(out / "results.csv")      # whole rows only: the file still reads
        assert len(cols["time"]) == o["csv_rows"] < 200_001
        assert np.allclose(cols["time"], np.arange(o["csv_rows"]) * 1e-3, rtol=0, atol=1e-9)
        assert "holds" in (out / "report.md").read_text()
    assert not any((out / f).exists() for f in ("fig2_outputs.png", "fig5_sliding_surfaces.png"))
    assert "Outputs incomplete" in (out / "report.md").read_text()


def test_ctrl_c_while_drawing_keeps_a_complete_csv_and_the_summary(tmp_path: Path) -> None:
    out = tmp_path / "o"
    proc = popen_interruptible(cosim_cmd("run", "-v", "--out", str(out), "--no-validate", "--fmus", str(BUILD)))
    assert proc.stderr is not None
    seen: list[str] = []
    wait_for_line(proc.stderr, lambda line: "drawing the figures" in line, seen)   # the CSV is written
    csv = out / "results.csv"
    ctrl_c(proc)
    _, err = proc.communicate(timeout=120)
    err = "".join(seen) + err
    if proc.returncode == 0:
        pytest.skip("the run finished writing before the signal came (a very fast machine)")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "Exception ignored" not in err
    s = _summary(out)
    assert s["completed"] and s["outputs"]["interrupted"]
    assert (out / "report.md").is_file()
    if s["outputs"]["csv_complete"]:
        assert len(read_csv(csv)["time"]) == 15001 and PARTIAL_MARK not in csv.read_text()
    else:
        assert csv.read_text().splitlines()[-1].startswith(PARTIAL_MARK)
    # only the figures it finished are listed and shown
    for f in s["outputs"]["figures"]:
        assert (out / f).stat().st_size > 0 and f"]({f})" in (out / "report.md").read_text()


def _campaign_file(tmp_path: Path) -> Path:
    from fmi_support import private_fmu_copies
    plant, ctrl = private_fmu_copies(tmp_path)
    f = tmp_path / "c.toml"
    text = (ROOT / "cosim" / "data" / "campaign.toml").read_text()
    text = text.replace('# plant = "build/ROVPlant.fmu"', f'plant = "{plant}"')
    text = text.replace('# controller = "build/ROVController.fmu"', f'controller = "{ctrl}"')
    f.write_text(text)
    return f


def _children(p: psutil.Process) -> list[psutil.Process]:
    try:
        return p.children()
    except psutil.Error:
        return []


def test_ctrl_c_in_the_first_second_of_a_campaign_is_one_message(tmp_path: Path) -> None:
    # a terminal sends Ctrl-C to the whole process group: the pool's workers get it while they
    # are still starting (importing site, numpy, fmpy)
    out = tmp_path / "out"
    proc = popen_interruptible(cosim_cmd("campaign", str(_campaign_file(tmp_path)), "-v", "--out", str(out),
                                         "--workers", "2", "--no-progress", "--no-plots"), new_group=True)
    assert proc.stderr is not None
    seen: list[str] = []
    wait_for_line(proc.stderr, lambda line: "runs on local process pool" in line, seen)
    # the signal lands once both workers exist and are still importing (that takes them ~0.5 s)
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 60
    while sum("spawn_main" in " ".join(c.cmdline()) for c in _children(parent)) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, "no workers started"
        time.sleep(0.002)
    ctrl_c(proc, group=True)
    _, err = proc.communicate(timeout=120)
    err = "".join(seen) + err
    assert proc.returncode == 130, err
    for spew in ("Traceback", "Fatal Python error", "InvalidStateError", "BrokenProcessPool"):
        assert spew not in err, err
    assert "interrupted; finished runs are in" in err and "--resume continues" in err
    # the few lines are the -v log, the warning and the final message, not a worker's traceback
    assert len(err.strip().splitlines()) <= 8, err
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert all(r["status"] == "ok" for r in rows) and len(rows) < 200
    assert json.loads((out / "summary.json").read_text())["runs"] == len(rows)


def test_the_tests_children_do_not_inherit_an_ignored_sigint() -> None:
    # what makes the tests above independent of how the suite was started
    import signal
    import subprocess
    probe = "import signal; print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        plain = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout.strip()
        ours = popen_interruptible([sys.executable, "-c", probe]).communicate(timeout=60)[0].strip()
    finally:
        signal.signal(signal.SIGINT, old)
    assert plain == "False" and ours == "True"
