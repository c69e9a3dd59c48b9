"""Fault-injection lab for the four causal chains (notebook S2.13, exercise 15).

A correct Cartesian impedance controller drives the torque Panda through one
scripted episode: hold, a target step that presses the fingers onto a plate
(a contact), a push on the hand, recovery. One *fault* sits at one stage of
a causal chain; the student finds it by walking the chain with the evidence
the lab shows (plots, the log, the controller's trace, a Jacobian check, a
control replay, the 3-D viewer), then checks the diagnosis with
:meth:`FaultLab.check`, which counts the attempts.

API summary
-----------
``names() -> list[str]``; ``FAULTS`` (name -> :class:`Fault`: chain, stage,
symptom).
``lab = mystery(seed)``: a lab whose fault *and* scenario are drawn from
``seed``; ``FaultLab(fault, seed)``: a named fault (``"none"``: the correct
controller) on a scenario drawn from ``seed`` (another stream than the
mystery's, so a named lab never reproduces a mystery).
``lab.scenario`` (:class:`Scenario`: step, push, gains, plate);
``result = lab.run()`` -> :class:`Result` (``log``, ``trace``, ``metrics``);
``lab.reference()``: the correct controller on the same scenario;
evidence: :meth:`FaultLab.tool_poses`, :meth:`~FaultLab.trace_lag`,
:meth:`~FaultLab.jacobian_check`, :meth:`~FaultLab.torque_split`,
:meth:`~FaultLab.contact`, :meth:`~FaultLab.push_windows`,
:meth:`~FaultLab.replay_departure`, :meth:`~FaultLab.control_updates`,
:meth:`~FaultLab.plot`, :meth:`~FaultLab.watch` (the viewer, with the tool
and target frames); ``lab.check(name) -> bool`` and ``lab.attempts``.

The controller (one stage of chain 1 per line; a fault changes one)::

    target    p_d, q_d   = mocap pose of body ``target`` (world frame)
    error     e          = [p_d - p, log(q_d q^-1)]           (6,)
    Jacobian  J          = world-aligned site Jacobian of ``attachment_site``
    dynamics  tau        = J^T (K e - D J qdot) + N tau_0 + h(q, qdot)
    write     data.ctrl  = Arm.ctrl_for(tau, "torque")  (checks actuator kinds)
    integrate mj_step    (the plate's contact: solref within the time step)

What the lab hides: the fault's name. The lab keeps no name, flag, salt or
hash of it; :meth:`FaultLab.check` decides by running the named fault on the
same scenario and comparing the evidence bit for bit. The controller's
parameters (a frame, a site, a gain on the bias, a period, a contact's
stiffness) are there to be inspected: that is what walking the chain means.
"""

from labkit.faults.catalogue import (
    DURATION,
    FAULTS,
    KP,
    KR,
    LOW_RATE_DT,
    PLATE,
    PUSH_S,
    RANGES,
    SITE,
    SPEED_LIMIT,
    STALE_STEPS,
    STIFF_SOLREF,
    TARGET,
    Fault,
    Result,
    Scenario,
    euler_xyz,
    names,
)
from labkit.faults.controller import StageController, stage_parameters
from labkit.faults.lab import FaultLab, draw_mystery, mystery

__all__ = [
    "DURATION",
    "FAULTS",
    "KP",
    "KR",
    "LOW_RATE_DT",
    "PLATE",
    "PUSH_S",
    "RANGES",
    "SITE",
    "SPEED_LIMIT",
    "STALE_STEPS",
    "STIFF_SOLREF",
    "TARGET",
    "Fault",
    "FaultLab",
    "Result",
    "Scenario",
    "StageController",
    "draw_mystery",
    "euler_xyz",
    "mystery",
    "names",
    "stage_parameters",
]
