"""Interactive labs: a model, a controller or planner, a session, a viewer.

API summary
-----------
``labkit.labs.names() -> list[str]``; ``labkit.labs.LABS`` (name -> entry with
``.doc``, one line).
``lab = labkit.labs.open(name, *, serve=True, host=None, port=None, seed=0,
log=False, speed=1.0, render_hz=60.0, control_dt=None, slow_dt=None, **options)``
    Builds the lab and, with ``serve=True``, starts its session (background
    thread) and viewer server (127.0.0.1 and a free port unless ``host`` /
    ``LABKIT_HOST`` / ``port`` say otherwise). Re-opening a lab of the same
    name stops the old one first, so re-running a notebook cell leaks
    nothing. Options: ``mpc`` takes ``task=`` and ``planner=``; its parameters
    include the planner settings ``n_samples``, ``exploration``,
    ``temperature``, ``knots``, ``spline``, ``mu_init``, ``line_search`` and
    ``horizon`` (see :func:`labkit.labs.builtin.mpc_lab`). ``control_dt`` /
    ``slow_dt`` override the lab's control and slow (planner) periods in sim
    seconds (finite, at least the model's timestep; ``InvalidInputError``
    otherwise, and a lab already open keeps running).
``lab.show(height=520, mode=None)``
    Returns a notebook display (never blocks): an IFrame on local Jupyter,
    the jupyter-server-proxy URL ``<prefix>proxy/PORT/`` behind
    JupyterHub/Binder, or a static recorded playback (``mode="static"``;
    record first with ``lab.viewer.start_recording()`` /
    ``stop_recording()``, or ``lab.viewer.record(seconds)``).
``lab.session`` (:class:`labkit.sim.Session`: ``pause()``, ``resume()``,
``step_once()``, ``reset()``, ``push()``, ``set_param()``, ``set_mocap()``,
``snapshot()``, ``wait_applied(id)``, ``episode()``), ``lab.params``
(:class:`labkit.params.ParamSet`),
``lab.viewer`` (:class:`labkit.viewer.Viewer`), ``lab.plots``, ``lab.url``,
``lab.agent`` (the :class:`labkit.mpc.Agent` of the ``mpc`` lab, ``None``
otherwise),
``lab.run(seconds)`` (headless, deterministic; only when not serving),
``lab.save_log(path)`` (needs ``log=True``), ``lab.widgets()`` (an ipywidgets
panel of the parameters, through ``session.set_param``),
``lab.export_html(path, seconds=5)`` (records a standalone playback page;
blocks ``seconds``), ``lab.stop()``.
``labkit.labs.stop_all()`` stops every open lab.
``lab_main(args)`` is ``labkit lab ...`` (see :mod:`labkit.cli`).

Labs: ``joint-pd``, ``opspace``, ``diffik``, ``diffik-nullspace`` and, when
their controllers/planners are installed, ``impedance-push``, ``mink-ik``,
``mpc`` (``labkit lab --list`` prints the current list).
"""

from __future__ import annotations

from labkit.labs.base import LABS, Lab, LabSpec, PlotSpec, entry, names, open, register, stop_all
from labkit.labs.cli import lab_main

__all__ = [
    "LABS",
    "Lab",
    "LabSpec",
    "PlotSpec",
    "entry",
    "lab_main",
    "names",
    "open",
    "register",
    "stop_all",
]
