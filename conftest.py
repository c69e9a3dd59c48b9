"""pytest set-up shared by tests/, notebooks/, solutions/ and exercises/.

The notebook kernels that nbmake starts inherit this process's environment,
so the settings here reach them too:

* ``LABKIT_FAST=1`` shortens long runs and sweeps (docs/architecture.md, rule 6); set
  ``LABKIT_FAST=0`` to time the full-length runs.
* ``MENAGERIE_ROOT`` defaults to ``../shared/menagerie`` beside the checkout
  when that folder exists; tests that need it skip with the reason otherwise.

Under pytest-xdist (the README's ``-n 2 --dist loadgroup``) each test file
runs on one worker, so its module fixtures (a graded class, a JupyterLab
server) are built once; files marked ``xdist_group("browser")`` share one
worker, so only one chromium runs at a time.
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("LABKIT_FAST", "1")
# A lab a notebook opens simulates this long, then stops (labkit.fast.lab_wall_limit):
# as long as a book playback. Only notebook kernels get it; tests drive their own labs.
LAB_SECONDS = os.environ.get("LABKIT_LAB_SECONDS", "4")

# The Chinese twins share the English notebooks' code: nbmake runs each notebook once.
collect_ignore_glob = ["notebooks/zh/*", "solutions/zh/*", "exercises/zh/*"]

_MENAGERIE = Path(__file__).resolve().parent.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _MENAGERIE.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_MENAGERIE)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list) -> None:
    """Group each test file's tests on one xdist worker (unless a group is named)."""
    for item in items:
        if item.path.suffix == ".py" and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A notebook's kernel (started now, by nbmake) lets its labs run LAB_SECONDS."""
    if item.path.suffix == ".ipynb":
        os.environ["LABKIT_LAB_SECONDS"] = LAB_SECONDS


def pytest_runtest_teardown(item: pytest.Item) -> None:
    """Other tests run their labs for as long as they need."""
    if item.path.suffix == ".ipynb":
        os.environ.pop("LABKIT_LAB_SECONDS", None)
