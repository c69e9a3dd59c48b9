"""Episode logging, replay and metrics (S2.7; docs/architecture.md, section 4).

==================  ==========================================================
:mod:`.logger`      :class:`EpisodeLogger`, tapped into a session's step
:mod:`.format`      the ``.npz`` file: keys, saving, loading, validation
:mod:`.replay`      :class:`StateReplay` (a timeline) and :func:`control_replay`
                    (re-simulate the inputs; bit-exact or the first divergence)
:mod:`.metrics`     S2.7's tuning metrics (RMS and peak error, saturation ...)
:mod:`.quadruped_metrics`  push recovery of a floating base: fallen / success, recovery
                    time, peak tilt, roll overshoot (:func:`push_recovery`)
:mod:`.report`      what ``labkit report`` prints and draws; comparisons
==================  ==========================================================

Per-step task quantities are the keys ``q_<name>`` (from the session's
``quantities`` hook), per-control-period ones ``c_<name>``.
"""

from labkit.log.format import SCHEMA_VERSION, EpisodeLog, load_log, model_hash, save_log
from labkit.log.logger import EpisodeLogger, get_state
from labkit.log.metrics import (
    contact_anomalies,
    episode_metrics,
    hf_energy,
    peak_error,
    recovery_time,
    rms_error,
    saturation_rate,
)
from labkit.log.quadruped_metrics import PushRecovery, push_recovery
from labkit.log.replay import ReplayResult, StateReplay, control_replay, model_for_log
from labkit.log.report import compare, metrics_table, plot_compare, plot_episode

__all__ = [
    "SCHEMA_VERSION",
    "EpisodeLog",
    "EpisodeLogger",
    "PushRecovery",
    "ReplayResult",
    "StateReplay",
    "compare",
    "contact_anomalies",
    "control_replay",
    "episode_metrics",
    "get_state",
    "hf_energy",
    "load_log",
    "metrics_table",
    "model_for_log",
    "model_hash",
    "peak_error",
    "plot_compare",
    "plot_episode",
    "push_recovery",
    "recovery_time",
    "rms_error",
    "save_log",
    "saturation_rate",
]
