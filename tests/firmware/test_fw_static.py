"""Static checks that keep firmware/ MicroPython-clean: allowed imports only, no CPython-only syntax."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parent.parent.parent / "firmware"
ALLOWED = {"struct", "time", "math", "hashlib", "binascii", "json", "gc", "micropython", "select", "sys", "os",
           "machine", "pyb", "protocol"}
LOCAL = {p.stem for p in FIRMWARE.glob("*.py")} | {"hal", "boards"}
FILES = sorted(FIRMWARE.rglob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(FIRMWARE)) for p in FILES])
def test_micropython_subset(path: Path) -> None:
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [(node.module or "").split(".")[0]]
            assert node.level == 0, f"{path.name}:{node.lineno}: relative import"
        else:
            names = []
        for n in names:
            assert n in ALLOWED or n in LOCAL, f"{path.name}:{getattr(node, 'lineno', 0)}: import {n} is not MicroPython"
        assert not isinstance(node, ast.Match), f"{path.name}:{node.lineno}: match statement"
        assert not isinstance(node, ast.JoinedStr), f"{path.name}:{node.lineno}: f-string (use % formatting)"
        assert not isinstance(node, ast.AnnAssign), f"{path.name}:{node.lineno}: annotation"
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Slice):
            assert node.slice.step is None, f"{path.name}:{node.lineno}: slice with a step"
        if isinstance(node, ast.ClassDef):
            assert not node.keywords, f"{path.name}:{node.lineno}: metaclass/class keywords"
            assert not node.decorator_list, f"{path.name}:{node.lineno}: class decorator (dataclass?)"
