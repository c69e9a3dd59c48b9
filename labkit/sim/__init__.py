"""The simulation session and its parts (see docs/architecture.md).

:class:`Session` owns ``MjData`` and runs a multi-rate loop on sim time. Its
parts, each usable and testable alone:

========================  =====================================================
:mod:`~.commands`         :class:`CommandQueue`: ids, ``wait_applied``; the commands
:mod:`~.loop`             :class:`SimulationLoop`: apply commands, step, publish
:mod:`~.stepper`          :class:`Stepper`: the step order
:mod:`~.pacing`           :class:`Pacer`: wall-clock pacing, real-time factor
:mod:`~.snapshot`         :class:`Snapshot`, :class:`SnapshotPublisher`
:mod:`~.rate`             :class:`Rate`: when a periodic task runs
:mod:`~.disturbances`     :class:`Pushes`: force pulses on bodies and joints
:mod:`~.protocols`        :class:`ViewedSession`, :class:`LoggedSession`
========================  =====================================================
"""

from __future__ import annotations

from labkit.sim.commands import Command, CommandQueue
from labkit.sim.disturbances import Pulse, Pushes, body_pulse, joint_pulse
from labkit.sim.loop import SimulationLoop
from labkit.sim.pacing import CATCH_UP_RATE, CATCH_UP_S, PACE_BATCH_S, PACE_LEAD_S, Pacer
from labkit.sim.policy import controller_policy
from labkit.sim.protocols import LoggedSession, ViewedSession
from labkit.sim.rate import Rate
from labkit.sim.session import Session, stop_all
from labkit.sim.snapshot import Snapshot, SnapshotPublisher, contact_arrays, take_snapshot
from labkit.sim.stepper import Hook, Policy, Stepper

__all__ = [
    "CATCH_UP_RATE",
    "CATCH_UP_S",
    "PACE_BATCH_S",
    "PACE_LEAD_S",
    "Command",
    "CommandQueue",
    "Hook",
    "LoggedSession",
    "Pacer",
    "Policy",
    "Pulse",
    "Pushes",
    "Rate",
    "Session",
    "SimulationLoop",
    "Snapshot",
    "SnapshotPublisher",
    "Stepper",
    "ViewedSession",
    "body_pulse",
    "contact_arrays",
    "controller_policy",
    "joint_pulse",
    "stop_all",
    "take_snapshot",
]
