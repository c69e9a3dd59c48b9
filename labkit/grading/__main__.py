"""``python -m labkit.grading generate [--check]`` / ``python -m labkit.grading grade PATH``."""

import sys

from labkit.grading.cli import main

sys.exit(main())
