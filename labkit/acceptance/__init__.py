"""The capstone testbed's acceptance suite: the chapter's seven items (S2.14, exercise 14).

The student assembles ``interactive_control_lab/``, a small package on top of
labkit's session and viewer, and this suite checks it *from outside*, only
through the session's command API and its episode log. The package exports

* ``build(run, **options) -> testbed`` for ``run`` in :data:`RUNS`, with the
  options ``control_dt``, ``render_dt``, ``stiffness``, ``push_force`` and
  ``push_duration`` (any of them left out: the run's default). The testbed
  holds ``session`` (a :class:`labkit.sim.Session` with logging on),
  ``key(k)`` (the chapter's keys: space pause / resume, ``.`` single step,
  ``r`` reset, ``[`` / ``]`` stiffness down / up, ``p`` push; it returns the
  command's id), and the names ``stiffness`` (the parameter the brackets
  scale), ``target`` (the mocap body), ``tool`` (the end-effector site) and
  ``mode`` (a key of :data:`MODES`);
* ``tool_path(log, site) -> (T, 3)``: its state replay, the site's position
  at every logged row.

Each item is a *measurement* (it drives the testbed and returns plain data)
and a *judgement* (it raises :class:`AcceptanceFailure`, whose message starts
with the item's number and name). The grader (``labkit.grading.checks.ex14``)
runs the same two halves, the measurement in the student's kernel on drawn
parameters; :func:`run_suite` runs them on :data:`PUBLIC` from a notebook, and
``python -m pytest <labkit/acceptance/suite.py>`` does the same as a pytest suite
(``LABKIT_TESTBED`` names the package, ``interactive_control_lab`` by default).
"""

from labkit.acceptance.base import MODES, RUN_MODE, RUNS, AcceptanceFailure
from labkit.acceptance.suite import ITEMS, PUBLIC, Item, check_item, pytest_suite, run_suite

__all__ = [
    "ITEMS",
    "MODES",
    "PUBLIC",
    "RUNS",
    "RUN_MODE",
    "AcceptanceFailure",
    "Item",
    "check_item",
    "pytest_suite",
    "run_suite",
]
