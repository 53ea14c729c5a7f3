"""sitl_common.jit's cache freshness where the project's cache cannot be refreshed: a private cache named after
the sources."""

from __future__ import annotations

import os
from pathlib import Path

import numba
import pytest

from sitl_common import jit


def test_a_cache_it_cannot_refresh_is_replaced_by_one_named_after_the_sources(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A cache directory refresh_cache cannot write (here below a regular file): numba is pointed at a directory
    of the sources' digest under $XDG_CACHE_HOME (its configuration reloaded), and an edited source gets another."""
    repo = tmp_path / "repo"
    (repo / "fc").mkdir(parents=True)
    source = repo / "fc" / "kern.py"
    source.write_text("X = 1\n", encoding="utf-8")
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("", encoding="utf-8")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    try:
        seen = []
        for text in ("X = 1\n", "X = 2\n"):
            source.write_text(text, encoding="utf-8")
            assert jit.refresh_cache(repo, cache_dir=str(blocker / "cache")) is False
            stamp = jit.source_stamp(repo, jit.sources(repo))
            where = tmp_path / "xdg" / "quad_eso_sitl" / "numba" / stamp
            assert os.environ["NUMBA_CACHE_DIR"] == str(where)
            assert str(where) == numba.config.CACHE_DIR
            seen.append(where)
        assert seen[0] != seen[1]
    finally:
        monkeypatch.undo()
        numba.core.config.reload_config()
    assert os.environ.get("NUMBA_CACHE_DIR", "") == numba.config.CACHE_DIR
