"""The compiled loop is built once per source/compiler into the cache, and fails clearly without a compiler."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.fastloop import build


def test_built_once_into_the_cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROV_COSIM_CACHE", str(tmp_path))
    lib = build.build()
    assert lib.parent == tmp_path and lib.name.startswith("fastloop-") and lib.stat().st_size > 0
    stamp = lib.stat().st_mtime_ns
    assert build.build() == lib and lib.stat().st_mtime_ns == stamp   # not rebuilt
    assert [p.name for p in tmp_path.iterdir()] == [lib.name]        # no temporary left behind


def test_a_changed_source_gets_its_own_library(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROV_COSIM_CACHE", str(tmp_path))
    first = build.library_file()
    src = tmp_path / "_fastloop.c"
    src.write_text(build.SOURCE.read_text() + "\n/* changed */\n")
    monkeypatch.setattr(build, "SOURCE", src)
    assert build.library_file() != first


def test_missing_compiler_is_a_build_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROV_COSIM_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(build.BuildError, match="cannot run the C compiler"):
        build.build()
