"""``python3 dev.py test``: its two tiers and the one closing line that sums them (what CI reads)."""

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


def _run(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], outputs: list[tuple[int, str]],
         rest: list[str]) -> tuple[int, list[list[str]], str]:
    """``dev.test(rest)`` with each tier's pytest answering the next of ``outputs`` and the kernels' warm-up (two
    processes loading every kernel, exercised by every real run) recorded instead of run: it comes once, first."""
    dev = _dev()
    calls: list[list[str]] = []
    order: list[str] = []

    def fake_tier(args: list[str]) -> tuple[int, str]:
        calls.append(args)
        order.append("tier")
        return outputs[len(calls) - 1]

    def fake_warm_up() -> int:
        order.append("warm-up")
        return 0

    monkeypatch.setattr(dev, "run_tier", fake_tier)
    monkeypatch.setattr(dev, "warm_up", fake_warm_up)
    code = dev.test(rest)
    assert order == ["warm-up"] + ["tier"] * len(calls)
    return code, calls, capsys.readouterr().out


def test_both_tiers_run_and_the_closing_line_sums_them(monkeypatch, capsys) -> None:
    outputs = [(0, "....\n640 passed, 3 skipped, 5 deselected in 250.10s (0:04:10)\n"),
               (0, "=== 5 passed, 648 deselected, 1 warning in 75.79s (0:01:15) ===\n")]
    code, calls, out = _run(monkeypatch, capsys, outputs, ["-q"])
    assert code == 0
    assert calls[0][:2] == ["-m", "not serial"] and "-n" in calls[0] and calls[0][-1] == "-q"
    assert calls[1] == ["-m", "serial", "-q"]
    last = out.strip().splitlines()[-1]
    assert last.startswith("=") and " 645 passed, 3 skipped, 1 warning in " in last  # deselected: not a result


def test_a_failing_tier_fails_the_run_and_a_tier_with_nothing_collected_does_not(monkeypatch, capsys) -> None:
    code, _, out = _run(monkeypatch, capsys, [(1, "1 failed, 9 passed in 3.00s\n"), (5, "no tests ran in 0.1s\n")],
                        [])
    assert code == 1 and "1 failed, 9 passed in " in out.splitlines()[-1]
    code, _, _ = _run(monkeypatch, capsys, [(5, "no tests ran in 0.1s\n"), (0, "2 passed in 1.0s\n")], [])
    assert code == 0


def test_exitfirst_stops_after_a_failing_tier_and_an_own_n_is_kept(monkeypatch, capsys) -> None:
    code, calls, _ = _run(monkeypatch, capsys, [(1, "1 failed in 1.0s\n")], ["-x", "-n", "3"])
    assert code == 1 and len(calls) == 1
    assert calls[0].count("-n") == 1 and calls[0][-2:] == ["-n", "3"]
