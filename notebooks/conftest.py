"""pytest set-up for the notebooks: nbmake runs them in fast mode.

The kernels nbmake starts inherit this process's environment, so setting
``LABKIT_FAST`` here shortens every run and sweep (DESIGN.md rule 6). Set
``LABKIT_FAST=0`` to time the full-length notebooks.
"""

import os

os.environ.setdefault("LABKIT_FAST", "1")
