"""The documentation works as written.

Every ``sh`` and ``python`` block of README.md and docs/*.md carries a marker on the line before it:
``<!-- docs-test: run -->`` (optionally ``run, max-output-lines=N``) or ``<!-- docs-test: skip: REASON
-->``. The runnable blocks of each file run in order, exactly as written, from the root of a fresh
copy of the checkout (the tracked files, the built FMUs, the project's .venv linked in): shell blocks
with ``bash -e``, Python blocks with ``.venv/bin/python``. The generated numbers of the docs must be
those ``scripts/docs_numbers.py`` renders now.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from fmi_support import copy_checkout

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGS = {"sh": "sh", "bash": "sh", "shell": "sh", "python": "python", "py": "python"}
MARK = re.compile(r"^<!-- docs-test: (?P<what>run(?:, max-output-lines=(?P<max>\d+))?|skip: (?P<why>.+?)) -->$")
FMUS = ("ROVPlant.fmu", "ROVController.fmu", "rov_system.ssp")
needs_fmus = pytest.mark.skipif(not all((ROOT / "build" / f).is_file() for f in FMUS), reason="FMUs not built")


@dataclass
class Block:
    doc: Path
    line: int           # 1-based line of the opening fence
    lang: str           # "sh" or "python"
    text: str
    marker: str | None  # the marker line before the fence, if any
    run: bool = False
    skip_reason: str = ""
    max_lines: int | None = None

    def where(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"


def blocks(doc: Path) -> list[Block]:
    out: list[Block] = []
    lines = doc.read_text(encoding="utf-8").splitlines()
    k = 0
    while k < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[k])
        if not m:
            k += 1
            continue
        end = next((j for j in range(k + 1, len(lines)) if lines[j].strip() == "```"), None)
        assert end is not None, f"{doc}:{k + 1}: unclosed code fence"
        lang = LANGS.get(m.group(1).lower())
        if lang:
            marker = lines[k - 1].strip() if k > 0 else None
            b = Block(doc, k + 1, lang, "\n".join(lines[k + 1:end]) + "\n", marker)
            mm = MARK.match(marker or "")
            if mm:
                b.run = mm.group("what").startswith("run")
                b.skip_reason = (mm.group("why") or "").strip()
                b.max_lines = int(mm.group("max")) if mm.group("max") else None
            out.append(b)
        k = end + 1
    return out


def test_every_shell_and_python_block_is_marked_runnable_or_skipped_with_a_reason() -> None:
    unmarked = [b.where() for doc in DOCS for b in blocks(doc) if not MARK.match(b.marker or "")]
    assert not unmarked, ("blocks without a '<!-- docs-test: run -->' or '<!-- docs-test: skip: REASON -->' "
                          f"line before them: {unmarked}")
    assert sum(b.run for doc in DOCS for b in blocks(doc)) >= 8   # the docs test runs something


def fresh_copy(dest: Path) -> Path:
    """The checkout as a clone has it (tracked and new, not ignored, files of the working tree), the
    FMUs bootstrap built, and the project's virtual environment linked in as .venv."""
    copy_checkout(dest, untracked=True)
    (dest / "build").mkdir(exist_ok=True)
    for f in FMUS:
        shutil.copy2(ROOT / "build" / f, dest / "build" / f)
    (dest / ".venv").symlink_to(ROOT / ".venv", target_is_directory=True)
    return dest


def run_block(b: Block, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    cmd = (["bash", "-e", "-c", b.text] if b.lang == "sh" else [str(cwd / ".venv" / "bin" / "python"), "-"])
    return subprocess.run(cmd, input=None if b.lang == "sh" else b.text, capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


@needs_fmus
@pytest.mark.parametrize("doc", [d for d in DOCS if any(b.run for b in blocks(d))], ids=lambda d: d.name)
def test_runnable_blocks_run_as_written_from_a_fresh_copy(doc: Path, tmp_path: Path) -> None:
    copy = fresh_copy(tmp_path / "repo")
    for b in blocks(doc):
        if not b.run:
            assert b.skip_reason, f"{b.where()}: skipped without a reason"
            continue
        p = run_block(b, copy)
        assert p.returncode == 0, f"{b.where()} failed (exit {p.returncode}):\n{b.text}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        if b.max_lines is not None:
            n = len((p.stdout + p.stderr).splitlines())
            assert n <= b.max_lines, f"{b.where()} printed {n} lines (at most {b.max_lines}):\n{p.stdout[:2000]}"


@needs_fmus
def test_the_generated_numbers_of_the_docs_are_current() -> None:
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs_numbers.py"), "--check"], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stdout[-6000:] + p.stderr


def test_the_docs_numbers_check_notices_a_stale_figure(tmp_path: Path) -> None:
    # the check can fail: a region whose text differs from what it renders is reported
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import docs_numbers
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    text = "a\n<!-- begin generated: x -->\nold 1.23\n<!-- end generated: x -->\nb\n"
    new = docs_numbers.rewrite(text, {"x": lambda: "new 4.56\n"}, "t.md")
    assert new == "a\n<!-- begin generated: x -->\nnew 4.56\n<!-- end generated: x -->\nb\n"
    with pytest.raises(SystemExit, match="unknown generated region 'y'"):
        docs_numbers.rewrite(text.replace(": x", ": y"), {"x": lambda: ""}, "t.md")
