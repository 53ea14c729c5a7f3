"""dev.py bench's docs/performance.md update: a bench's section replaced in place, others kept, a new one added."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("dev", ROOT / "dev.py")
dev = importlib.util.module_from_spec(spec)
spec.loader.exec_module(dev)

DOC = """# Performance

Intro.

## bench/bench_a.py

old a figure

## bench/bench_b.py

b figure
"""


def test_section_is_replaced_in_place_and_the_others_kept():
    out = dev.replace_section(DOC, "bench/bench_a.py", "new a figure\n")
    assert out == DOC.replace("old a figure", "new a figure")


def test_last_section_is_replaced_up_to_the_end():
    out = dev.replace_section(DOC, "bench/bench_b.py", "new b")
    assert out == DOC.replace("b figure", "new b")


def test_missing_section_is_appended():
    out = dev.replace_section(DOC, "bench/bench_c.py", "c")
    assert out.startswith(DOC.rstrip()) and out.endswith("\n\n## bench/bench_c.py\n\nc\n")


def test_shipped_performance_doc_has_a_section_for_the_main_benches():
    text = (ROOT / "docs" / "performance.md").read_text()
    for name in ("bench_inprocess", "bench_stack", "bench_campaign"):
        assert f"## bench/{name}.py\n" in text


def test_bench_runs_each_bench_and_puts_its_output_in_its_section_a_failing_one_changes_nothing(
        tmp_path, monkeypatch, capsys):
    """``python3 dev.py bench a b`` in a project of two benches: a's output (stamped with when, where and how)
    replaces its section; b fails: the exit code is its own and its section keeps the old figure."""
    import sys

    (tmp_path / "bench").mkdir()
    (tmp_path / "bench" / "bench_a.py").write_text("print('a: 42x')\n")
    (tmp_path / "bench" / "bench_b.py").write_text("import sys\nprint('half done')\nsys.exit(3)\n")
    (tmp_path / "docs").mkdir()
    doc = tmp_path / "docs" / "performance.md"
    doc.write_text(DOC)
    monkeypatch.setattr(dev, "ROOT", tmp_path)
    monkeypatch.setattr(dev, "PERFORMANCE", doc)
    monkeypatch.setattr(dev, "PY", Path(sys.executable))
    assert dev.bench(["a", "b"]) == 3
    text = doc.read_text()
    a = text.split("## bench/bench_a.py\n")[1].split("## ")[0]
    assert a.startswith("\nMeasured ") and "`python bench/bench_a.py`" in a and "```\na: 42x\n```" in a
    assert "old a figure" not in text and "## bench/bench_b.py\n\nb figure\n" in text
    assert "a: 42x" in capsys.readouterr().out
    assert dev.bench(["nosuch"]) == 2
