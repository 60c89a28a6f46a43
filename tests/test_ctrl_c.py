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

import ctypes
from typing import Callable

import numpy as np
import psutil
import pytest
from proc_support import cosim_cmd, ctrl_c, popen_interruptible, wait_for_line

from cosim.component import Component, Kind, StepFn, TransferFn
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


# ---------------------------------------------------------------------- the stepping loop itself
# A SIGINT is raised as KeyboardInterrupt at whichever call the interpreter is making when it
# arrives: also in the master's bookkeeping between two chunks (keeping the rows of the window
# just stepped). The runs below raise it there on purpose, deterministically, in-process.

H = 0.001


def _master_run(backend: str, every: int, stop: float, chunk: int, progress=None):
    from cosim.fmu import FMUComponent
    from cosim.master import Master
    from cosim.system import CONTROLLER, PLANT, ROV_CONNECTIONS
    with FMUComponent(BUILD / "ROVPlant.fmu", PLANT, validate=False) as p, \
            FMUComponent(BUILD / "ROVController.fmu", CONTROLLER, validate=False) as c:
        m = Master([p, c], ROV_CONNECTIONS, order=[CONTROLLER, PLANT], backend=backend)
        return m.run(stop, H, chunk=chunk, record_every=every, progress=progress)


def _assert_keeps_what_was_recorded(r, ref, every: int) -> None:
    """Rows at steps 0, k, 2k, ... and the last step reached, each the row of that step in an
    uninterrupted run: nothing lost, nothing mislabelled; the step count agrees with them."""
    steps = np.rint(r.time / H).astype(np.int64)
    assert r.interrupted and not r.completed
    assert steps.tolist() == sorted(set(range(0, r.steps_done + 1, every)) | {r.steps_done})
    at = np.searchsorted(np.rint(ref.time / H).astype(np.int64), steps)
    for key, ref_values in ref.columns.items():
        assert np.array_equal(r[key], ref_values[at]), key


@pytest.mark.parametrize("backend", ["python", "compiled"])
@pytest.mark.parametrize("every", [1, 3])
def test_ctrl_c_while_the_first_chunk_is_kept_keeps_all_its_rows(monkeypatch: pytest.MonkeyPatch,
                                                                 backend: str, every: int) -> None:
    # the failure seen under load: rows 0 and 2000 only (t = 0 and 2 s) of a run recording every 1 ms
    from cosim import master
    ref = _master_run(backend, 1, 2.5, 2000)
    take = master._Keeper.take
    calls = []

    def interrupted_take(self, n0, R, I):   # the signal lands as the keeper starts on steps 1..2000
        calls.append(n0)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return take(self, n0, R, I)
    monkeypatch.setattr(master._Keeper, "take", interrupted_take)
    r = _master_run(backend, every, 2.5, 2000)
    assert calls[0] == 0 and r.steps_done == 2000
    _assert_keeps_what_was_recorded(r, ref, every)
    assert len(r.time) == 2000 // every + 1 + (2000 % every != 0)


@pytest.mark.parametrize("backend", ["python", "compiled"])
@pytest.mark.parametrize("done", [1999, 2000, 2001])
def test_ctrl_c_in_a_progress_callback_at_a_chunk_boundary_keeps_every_row(backend: str, done: int) -> None:
    ref = _master_run(backend, 1, 2.5, 2000)

    def progress(n: int, total: int) -> None:
        if n >= done:
            raise KeyboardInterrupt
    # chunks of 1999, 2000 or 2001 steps: the callback comes right after that boundary
    r = _master_run(backend, 1, 2.5, done, progress)
    assert r.steps_done == done
    _assert_keeps_what_was_recorded(r, ref, 1)


class _Counter(Component):
    """A Python component with no inputs: ``x`` = its steps times 0.5, ``k`` = its steps (Integer);
    it counts the steps it really took, to compare with what the master says it did."""

    name = "counter"
    variable_names = ["x", "k"]

    def close(self) -> None:
        pass

    def __init__(self) -> None:
        self.taken = 0

    def has_variable(self, name: str) -> bool:
        return name in ("x", "k")

    def kind(self, name: str) -> Kind:
        return "Real" if name == "x" else "Integer"

    def causality(self, name: str) -> str:
        return "output"

    def setup(self, start_time, stop_time, parameters, tolerance=None) -> None:
        pass

    def exit_initialization(self) -> None:
        pass

    def set_value(self, name, value) -> None:
        raise AssertionError("no inputs")

    def get_value(self, name):
        return 0.5 * self.taken if name == "x" else self.taken

    def reader(self, names: list[str], kind: Kind = "Real") -> TransferFn:
        ctype = ctypes.c_double if kind == "Real" else ctypes.c_int32

        def read(addr: int) -> None:
            arr = (ctype * len(names)).from_address(addr)
            for j, v in enumerate(names):
                arr[j] = self.get_value(v)
        return read

    def writer(self, names: list[str]) -> TransferFn:
        raise AssertionError("no inputs")

    def stepper(self) -> StepFn:
        def step(t: float, h: float) -> None:
            self.taken += 1
        return step


def _signal_points(code) -> tuple[set[int], set[int]]:
    """Offsets of ``code`` where CPython (3.11+) delivers a pending signal: at a function's start
    (its call event) and a loop's back jump, or once a call returns (the offsets of calls)."""
    import dis
    at, calls = set(), set()
    for ins in dis.get_instructions(code):
        if ins.opname == "JUMP_BACKWARD":   # (RESUME 0: the tracer's call event)
            at.add(ins.offset)
        elif ins.opname in ("CALL", "CALL_FUNCTION_EX"):
            calls.add(ins.offset)
    return at, calls


def _traced(at: int, functions: list, run: Callable[[], object]) -> tuple[object, int]:
    """``run()`` with a KeyboardInterrupt raised at signal point number ``at`` (-1: none) of the
    frames of ``functions``; returns its result and the number of signal points passed.

    A point is where a SIGINT can turn into KeyboardInterrupt: a function's start, a loop's back
    jump, and right after a call into C or into code not traced here (a traced callee has its
    own points; none is right after it returns, as none is in CPython)."""
    codes = [getattr(f, "__code__", f) for f in functions]   # functions or code objects
    points = {c: _signal_points(c) for c in codes}
    generated = "<cosim step loop>"     # the Python backend's generated loop, made by prepare()
    seen = [0]
    ticks = [0]                     # opcode events in traced frames: which frames ran in between
    last: dict[int, tuple[int, int]] = {}   # frame id -> (offset, tick) of its previous instruction

    def local(frame, event, arg):
        if event != "opcode":
            return local
        ticks[0] += 1
        starts, calls = points[frame.f_code]
        prev = last.get(id(frame))
        last[id(frame)] = (frame.f_lasti, ticks[0])
        after_call = prev is not None and prev[0] in calls and prev[1] == ticks[0] - 1
        if frame.f_lasti in starts or after_call:
            point()
        return local

    def point() -> None:
        seen[0] += 1
        if seen[0] - 1 == at:
            raise KeyboardInterrupt   # this also unsets the tracer: one interrupt per run

    def start(frame, event, arg):
        if frame.f_code.co_filename == generated and frame.f_code not in points:
            points[frame.f_code] = _signal_points(frame.f_code)
        if frame.f_code in points:
            last.pop(id(frame), None)
            point()                   # its RESUME: raised there, the call raises at once
            frame.f_trace_opcodes = True
            return local
        return None
    sys.settrace(start)
    try:
        return run(), seen[0]
    finally:
        sys.settrace(None)


def test_ctrl_c_at_any_point_of_a_run_keeps_every_row() -> None:
    # at each point where a SIGINT can land in Master.run, its loop, its keeper and the Python
    # backend, in turn, a KeyboardInterrupt (not in the component's own code)
    from cosim import master, stepping
    make_result = next(c for c in master.Master.run.__code__.co_consts if getattr(c, "co_name", "") == "result")
    functions = [master.Master.run, make_result, master.Master._loop, master._Keeper.add, master._Keeper.take,
                 master._Keeper.last, master._Keeper.finish, stepping.PythonBackend.advance,
                 stepping.PythonBackend._outcome, stepping.StepOutcome.__init__]

    def run(comp: _Counter) -> Callable[[], master.RunResult | None]:   # chunks of 8, 8, 4; a row every 3 steps
        def go() -> master.RunResult | None:
            try:
                return master.Master([comp], [], backend="python").run(0.02, H, chunk=8, record_every=3)
            except KeyboardInterrupt:   # before anything is recorded (checking the arguments)
                return None
        return go
    untouched, n = _traced(-1, functions, run(_Counter()))
    assert untouched is not None and untouched.completed and n > 50
    before = 0
    for at in range(n):
        comp = _Counter()
        r, _ = _traced(at, functions, run(comp))
        if r is None:
            assert comp.taken == 0
            before += 1
            continue
        steps = np.rint(r.time / H).astype(np.int64)
        # every step taken is kept, but one cut short before its outputs were read
        assert r.interrupted and comp.taken - 1 <= r.steps_done <= comp.taken, at
        assert steps.tolist() == sorted(set(range(0, r.steps_done + 1, 3)) | {r.steps_done}), at
        assert np.array_equal(r["counter.x"], 0.5 * steps) and np.array_equal(r["counter.k"], steps), at
    assert before < n // 4


def test_ctrl_c_at_any_point_of_the_compiled_backends_advance_keeps_every_row(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the same for the compiled backend's code around its C call, with the FMUs
    from cosim import stepping
    from cosim.fastloop import backend as fastloop
    lib = fastloop.load_library()
    stepped = [0]

    class CountingLibrary:   # the real loop, noting how far it got (its last argument: *n_next)
        def fl_advance(self, *args):
            try:
                return lib.fl_advance(*args)
            finally:
                stepped[0] = args[-1]._obj.value
    monkeypatch.setattr(fastloop, "load_library", CountingLibrary)
    functions = [fastloop.CompiledBackend.advance, fastloop.CompiledBackend._outcome, stepping.StepOutcome.__init__]
    ref = _master_run("compiled", 1, 0.012, 8)
    untouched, n = _traced(-1, functions, lambda: _master_run("compiled", 2, 0.012, 8))
    assert untouched.completed and n > 10 and stepped[0] == 12   # it ran in C
    for at in range(n):
        stepped[0] = 0
        r, _ = _traced(at, functions, lambda: _master_run("compiled", 2, 0.012, 8))   # chunks of 8 and 4
        assert r.steps_done == stepped[0], at                       # every step taken is kept
        _assert_keeps_what_was_recorded(r, ref, 2)
