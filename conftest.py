"""pytest set-up shared by tests/, notebooks/, solutions/ and exercises/.

The notebook kernels that nbmake starts inherit this process's environment,
so the settings here reach them too:

* ``LABKIT_FAST=1`` shortens long runs and sweeps (DESIGN.md rule 6); set
  ``LABKIT_FAST=0`` to time the full-length runs.
* ``MENAGERIE_ROOT`` defaults to ``../shared/menagerie`` beside the checkout
  when that folder exists; tests that need it skip with the reason otherwise.
"""

import os
from pathlib import Path

os.environ.setdefault("LABKIT_FAST", "1")

_MENAGERIE = Path(__file__).resolve().parent.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and _MENAGERIE.is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_MENAGERIE)
