"""gcs_scripts.station.zygote: which requests a zygote serves by their environment (no process started)."""

from __future__ import annotations

from gcs_scripts.station.zygote import Zygote


def test_a_zygote_serves_only_environments_its_imports_would_have_read_alike() -> None:
    z = Zygote()
    z.env = {"PATH": "/bin", "PYTHONUNBUFFERED": "1", "NUMBA_CACHE_DIR": "/tmp/a"}
    assert z.serves({"PATH": "/usr/bin", "NUMBA_CACHE_DIR": "/tmp/a"})  # other variables do not matter
    assert z.serves({"NUMBA_CACHE_DIR": "/tmp/a", "PYTHONHASHSEED": "6640"})  # dask sets it in its importer
    assert not z.serves({"NUMBA_CACHE_DIR": "/tmp/b"})
    assert not z.serves({"NUMBA_CACHE_DIR": "/tmp/a", "NUMBA_DISABLE_JIT": "1"})
    assert not z.serves({"NUMBA_CACHE_DIR": "/tmp/a", "PYTHONOPTIMIZE": "1"})
    z.failed = "the zygote exited with -9"
    assert not z.serves({"NUMBA_CACHE_DIR": "/tmp/a"})  # a failed zygote serves nothing
