"""pytest set-up for the exercise notebooks: nbmake runs them in fast mode.

The notebooks here are generated (``python -m labkit.grading generate``);
their cells that raise while unsolved carry the ``raises-exception`` tag, so
nbmake passes an unmodified exercise and still fails on any other error.
"""

import os

os.environ.setdefault("LABKIT_FAST", "1")
