"""Episode logging, replay and metrics (S2.7).

API summary
-----------
``EpisodeLogger``
    Tapped into a :class:`labkit.sim.Session` (``Session(log=True)`` or
    ``session.attach_logger(EpisodeLogger())``); ``session.save_log(path)``.
``load_log(path) -> EpisodeLog``, ``save_log(log, path)``, ``model_hash(model)``
    The .npz format (keys documented in :mod:`labkit.log.format`); loading
    validates schema and shapes and raises ``LogFormatError`` naming the
    problem.
``StateReplay(log)``
    A timeline: ``seek(i)``, ``index_at(t)``, ``frames(speed=1.0)``.
``control_replay(log, model=None, allow_mismatch=False) -> ReplayResult``
    Re-simulates from the logged initial state and inputs; ``.exact``,
    ``.first_step``, ``.first_field``, ``.first_diff``, ``.message()``.
    A model whose hash differs raises ``ReplayMismatchError``.
``episode_metrics(log)``, ``rms_error``, ``peak_error``, ``saturation_rate``,
``recovery_time``, ``hf_energy``, ``contact_anomalies``
    S2.7's tuning metrics.
``push_recovery(time, height, tilt, push_time, ...) -> PushRecovery``, ``log_push_recovery(log)``
    Push recovery of a floating base (:mod:`labkit.log.quadruped_metrics`):
    fallen / success, recovery time, peak tilt, roll overshoot.
``metrics_table``, ``plot_episode``, ``compare``, ``plot_compare``
    What ``labkit report`` prints and draws; two episodes side by side.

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
from labkit.log.quadruped_metrics import PushRecovery, log_push_recovery, push_recovery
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
    "log_push_recovery",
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
