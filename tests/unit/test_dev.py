"""``python3 dev.py test``: the kernels' warm-up, one pytest run on xdist workers, and the closing line (what CI
reads)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _dev() -> ModuleType:
    spec = importlib.util.spec_from_file_location("dev", ROOT / "dev.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], output: tuple[int, str],
         rest: list[str], *, warm: int = 0) -> tuple[int, list[list[str]], str]:
    """``dev.test(rest)`` with pytest answering ``output`` and the kernels' warm-up (two processes loading every
    kernel, which every real run exercises) answering ``warm`` instead of running; returns the exit code, pytest's
    argument lists and what was printed."""
    dev = _dev()
    calls: list[list[str]] = []
    order: list[str] = []

    def fake_pytest(args: list[str]) -> tuple[int, str]:
        calls.append(args)
        order.append("pytest")
        return output

    def fake_warm_up() -> int:
        order.append("warm-up")
        return warm

    monkeypatch.setattr(dev, "run_pytest", fake_pytest)
    monkeypatch.setattr(dev, "warm_up", fake_warm_up)
    code = dev.test(rest)
    assert order == ["warm-up"] + ["pytest"] * len(calls)
    return code, calls, capsys.readouterr().out


def test_one_run_on_xdist_workers_and_the_closing_line_is_pytests_without_deselected(monkeypatch, capsys) -> None:
    code, calls, out = _run(monkeypatch, capsys, (0, "....\n640 passed, 3 skipped, 5 deselected, 1 warning in "
                                                     "250.10s (0:04:10)\n"), ["-q"])
    assert code == 0 and len(calls) == 1
    assert calls[0][:2] == ["--dist", "loadgroup"] and "-n" in calls[0] and calls[0][-1] == "-q"
    last = out.strip().splitlines()[-1]
    assert last.startswith("=") and " 640 passed, 3 skipped, 1 warning in " in last  # deselected: not a result


def test_a_failing_run_and_nothing_collected_keep_pytests_exit_code(monkeypatch, capsys) -> None:
    code, _, out = _run(monkeypatch, capsys, (1, "1 failed, 9 passed in 3.00s\n"), [])
    assert code == 1 and "1 failed, 9 passed in " in out.splitlines()[-1]
    code, _, out = _run(monkeypatch, capsys, (5, "no tests ran in 0.1s\n"), [])
    assert code == 5 and "no tests ran in " in out.splitlines()[-1]


def test_an_own_n_is_kept_and_a_failed_warm_up_runs_no_test(monkeypatch, capsys) -> None:
    code, calls, _ = _run(monkeypatch, capsys, (0, "1 passed in 1.0s\n"), ["-x", "-n", "3"])
    assert code == 0 and calls[0].count("-n") == 1 and calls[0][-3:] == ["-x", "-n", "3"]
    code, calls, _ = _run(monkeypatch, capsys, (0, "1 passed in 1.0s\n"), [], warm=1)
    assert code == 1 and calls == []
