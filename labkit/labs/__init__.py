"""Interactive labs: a model, a controller or planner, a session, a viewer.

``lab = labkit.labs.open(name, **options)`` builds a lab and (by default)
starts its session and viewer server; ``lab.show()`` embeds the viewer in a
notebook; ``labkit.labs.stop_all()`` stops every open lab. See
:func:`labkit.labs.lab.open` for the options and :class:`labkit.labs.lab.Lab`
for what a lab holds; ``labkit lab --list`` prints the labs.

One module per lab family, each registering its builders on import:

=====================  ================================================
:mod:`.joint_space`    ``joint-pd``
:mod:`.task_space`     ``opspace``, ``impedance-push``
:mod:`.ik`             ``diffik``, ``diffik-nullspace``, ``mink-ik``
:mod:`.mpc`            ``mpc`` (``task=``, ``planner=``)
=====================  ================================================

A builder returns a :class:`~labkit.labs.spec.LabSpec`: a
:class:`~labkit.labs.spec.SessionSpec` (what the session needs) and a
:class:`~labkit.labs.spec.ViewSpec` (what the viewer shows).
"""

from __future__ import annotations

from labkit.labs import ik, joint_space, mpc, quadruped, task_space  # noqa: F401  (register the labs)
from labkit.labs.cli import lab_main
from labkit.labs.lab import Lab, open, stop_all
from labkit.labs.registry import LABS, LabEntry, entry, names, register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec

__all__ = [
    "LABS",
    "Lab",
    "LabEntry",
    "LabSpec",
    "PlotSpec",
    "SessionSpec",
    "ViewSpec",
    "entry",
    "lab_main",
    "names",
    "open",
    "register",
    "stop_all",
]
