"""Child processes that a test interrupts as a terminal's Ctrl-C would.

A suite started as a background job of a non-interactive shell (``cmd &`` in a script, many CI
runners) inherits SIGINT as *ignored*, and an ignored signal stays ignored across exec: a child
that is sent SIGINT would then finish and exit 0 instead of 130. A user's Ctrl-C reaches a process
with the default disposition, so the children these tests interrupt get that disposition back
before they exec.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any, Callable, Sequence

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["default_sigint", "popen_interruptible", "cosim_cmd", "wait_for_line", "ctrl_c"]


def default_sigint() -> None:
    """preexec_fn: SIGINT back to its default (Python then installs its KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def cosim_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "cosim", *args]


def popen_interruptible(cmd: Sequence[str], cwd: Path = ROOT, new_group: bool = False,
                        **kw: Any) -> subprocess.Popen:
    """Popen with SIGINT at its default in the child; ``new_group`` puts it in its own process
    group so that :func:`ctrl_c` can signal the whole group, workers included, like a terminal."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    kw.setdefault("text", True)
    return subprocess.Popen(list(cmd), cwd=cwd, preexec_fn=default_sigint, process_group=0 if new_group else None,
                            **kw)


def ctrl_c(proc: subprocess.Popen, group: bool = False) -> None:
    """SIGINT to the child, or (``group``) to its process group, as a terminal sends it."""
    if group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)


def wait_for_line(stream: IO[str], pred: Callable[[str], bool], seen: list[str] | None = None,
                  timeout: float = 120.0) -> str:
    """Read lines of ``stream`` until ``pred`` holds for one (returned); every line read goes
    into ``seen``. Fails the test on end of stream or after ``timeout``."""
    t0 = time.monotonic()
    for line in stream:
        if seen is not None:
            seen.append(line)
        if pred(line):
            return line
        if time.monotonic() - t0 > timeout:
            break
    raise AssertionError("the line awaited never came:\n" + "".join(seen or []))
