"""bench/lines_exchange.py: what counts as a line of code, and today's table naming code that exists."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("lines_exchange", ROOT / "bench" / "lines_exchange.py")
assert _spec is not None and _spec.loader is not None
lines_exchange = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lines_exchange)

SOURCE = '''"""Module docstring,
two lines."""
import os  # a comment after code counts


class A:
    """Class docstring."""

    # a comment line
    def f(self, x):
        """Method docstring."""
        y = (x +
             1)
        return y

    @staticmethod
    def g():
        return 2


def h():
    s = """not a docstring:
    an assignment"""
    return s
'''


def test_blank_comment_and_docstring_lines_do_not_count_continuation_lines_do():
    lines = lines_exchange.code_lines(SOURCE)
    assert lines == {3, 6, 10, 12, 13, 14, 16, 17, 18, 21, 22, 23, 24}


def test_a_method_span_includes_its_decorator_and_a_missing_name_is_an_error():
    text_lines = lines_exchange.code_lines(SOURCE)
    assert text_lines & lines_exchange.spans(SOURCE, ["A.f"]) == {10, 12, 13, 14}
    assert text_lines & lines_exchange.spans(SOURCE, ["A.g", "h"]) == {16, 17, 18, 21, 22, 23, 24}
    with pytest.raises(SystemExit, match=r"no A\.nope"):
        lines_exchange.spans(SOURCE, ["A.nope"])


def test_todays_table_names_only_code_that_exists_in_head():
    assert lines_exchange.NOW.keys() == lines_exchange.BEFORE.keys()
    for job, units in lines_exchange.NOW.items():
        n = lines_exchange.count("HEAD", units)
        assert (n > 0) == bool(units), job
