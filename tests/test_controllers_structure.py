"""labkit.controllers is code students read: no private imports.

Sizes (files, functions) are guidance that warns: ``tests/test_architecture.py``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import labkit

ROOT = Path(labkit.__file__).parent
FILES = sorted((ROOT / "controllers").glob("*.py")) + [ROOT / "spatial.py"]


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def _private_imports(tree: ast.Module) -> list[str]:
    """Names ``_x`` (or modules ``_m``) imported from labkit."""
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("labkit"):
            if any(part.startswith("_") for part in node.module.split(".")):
                bad.append(node.module)
            bad += [a.name for a in node.names if a.name.startswith("_")]
    return bad


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_no_private_name_crosses_a_file(path):
    """Nothing imports ``_name`` or a ``_module`` from another labkit file."""
    assert _private_imports(_tree(path)) == []


def test_the_private_import_check_sees_one():
    tree = ast.parse(
        "from labkit.controllers.opspace import _bias, opspace\n"
        "from labkit.controllers._common import gains\n"
        "from numpy import _core\n"
    )
    assert _private_imports(tree) == ["_bias", "labkit.controllers._common"]
