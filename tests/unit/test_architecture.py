"""The shape issue 19 gave the code, held: thin shells, no class above 400 lines, no module reaching into another
module's underscore names (an object's own ``self._x`` / ``cls._x`` only)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fc", "simlink", "sitl_common", "gcs_scripts", "mavlean", "bench")
SHELLS = {("fc/app.py", "FlightController"): 300, ("simlink/app.py", "LinkServer"): 300}
# Other libraries' names: pymavlink's message cache and receive stamps, written as its ``mavfile.post_message``
# writes them, and a signed packet's buffer; argparse's subparsers type (for a type hint).
FOREIGN = {("gcs_scripts/station/receive.py", n) for n in ("_instances", "_lz", "_posted", "_timestamp", "_lz_ms")} | {
    ("fc/mavlink/signing.py", "_msgbuf"), ("gcs_scripts/experiments/campaign/cli.py", "_SubParsersAction"),
    ("gcs_scripts/experiments/tune/cli.py", "_SubParsersAction"),
    # os._exit: the documented end of a forked child (no finalization of what it inherited)
    ("gcs_scripts/station/zygote.py", "_exit"), ("sitl_common/logwriter.py", "_exit"),
    ("gcs_scripts/experiments/paper.py", "_exit")}
NAMEDTUPLE = {"_replace", "_asdict", "_fields", "_make"}  # the namedtuple API: public despite the underscore


def _modules() -> list[tuple[str, ast.Module]]:
    files = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
    return [(p.relative_to(ROOT).as_posix(), ast.parse(p.read_text(encoding="utf-8"))) for p in files]


MODULES = _modules()


def test_no_class_above_400_lines_and_the_shells_within_300() -> None:
    sizes = {(path, node.name): node.end_lineno - node.lineno + 1  # type: ignore[operator]
             for path, tree in MODULES for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}
    assert set(SHELLS) <= set(sizes)
    too_big = {key: n for key, n in sizes.items() if n > SHELLS.get(key, 400)}
    assert too_big == {}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _own(tree: ast.Module) -> set[str]:
    """The underscore names a module defines: its functions, classes, class attributes and ``self._x``."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.isidentifier():
            names.add(node.value)  # __slots__ entries
    return {n for n in names if _private(n)}


@pytest.mark.parametrize(("path", "tree"), MODULES, ids=[p for p, _ in MODULES])
def test_no_module_uses_another_modules_underscore_names(path: str, tree: ast.Module) -> None:
    reached = []
    own = _own(tree) | NAMEDTUPLE | {name for where, name in FOREIGN if where == path}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            reached += [f"from {node.module} import {a.name}" for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in own:
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")):
                reached.append(f"line {node.lineno}: .{node.attr}")
    assert reached == []
