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
