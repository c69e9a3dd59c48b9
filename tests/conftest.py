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


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium, headless, driven by Playwright: one per test file that asks.

    Skips with the reason when chromium or Playwright for Python is missing.
    """
    from labkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS

    if not Path(CHROMIUM).exists():
        pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is missing")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def automatic_language(monkeypatch: pytest.MonkeyPatch):
    """The course language decided automatically (no LABKIT_LANG, no set_language)."""
    import labkit.i18n as i18n

    monkeypatch.delenv("LABKIT_LANG", raising=False)
    monkeypatch.delenv("JPY_SESSION_NAME", raising=False)
    i18n.set_language(None)
    yield
    i18n.set_language(None)
