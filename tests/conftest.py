"""Shared test set-up: fast mode, the Menagerie folder, common fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The root conftest.py sets LABKIT_FAST and the MENAGERIE_ROOT default.
REPO = Path(__file__).resolve().parents[1]
_DEFAULT_MENAGERIE = REPO.parent / "shared" / "menagerie"
MENAGERIE_ROOT = Path(os.environ.get("MENAGERIE_ROOT", _DEFAULT_MENAGERIE))


def menagerie_available(robot: str) -> bool:
    """True when ``MENAGERIE_ROOT`` holds the named robot folder."""
    return (MENAGERIE_ROOT / robot).is_dir()


needs_menagerie_panda = pytest.mark.skipif(
    not menagerie_available("franka_emika_panda"),
    reason=f"Menagerie Panda not found under MENAGERIE_ROOT={MENAGERIE_ROOT}",
)
needs_menagerie_iiwa = pytest.mark.skipif(
    not menagerie_available("kuka_iiwa_14"),
    reason=f"Menagerie iiwa14 not found under MENAGERIE_ROOT={MENAGERIE_ROOT}",
)
