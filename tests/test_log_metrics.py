"""Tuning metrics against values computed by hand on synthetic signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.log import (
    EpisodeLog,
    contact_anomalies,
    episode_metrics,
    hf_energy,
    peak_error,
    recovery_time,
    rms_error,
    saturation_rate,
)


def test_rms_and_peak_error():
    e = np.array([[3.0, 4.0], [0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    # Norms 5, 0, 1, 2: RMS = sqrt((25 + 0 + 1 + 4) / 4).
    assert rms_error(e) == pytest.approx(math.sqrt(30 / 4))
    assert peak_error(e) == 5.0
    assert rms_error([1.0, -1.0, 1.0, -1.0]) == 1.0
    assert peak_error([0.5, -2.0, 1.0]) == 2.0


def test_saturation_rate():
    ctrl = np.array(
        [
            [0.96, 1.95, 100.0],
            [-0.96, 0.0, -100.0],
            [0.5, -1.91, 0.0],
            [0.95, 2.0, 0.0],
        ]
    )
    ranges = [(-1.0, 1.0), (-2.0, 2.0), None]  # the third actuator is unlimited
    # Column 0: 0.96 and -0.96 beyond 0.95 (0.95 itself is not): 2.
    # Column 1: 1.95 > 1.9, -1.91 < -1.9, 2.0 > 1.9: 3.  5 of 8 samples.
    assert saturation_rate(ctrl, ranges) == pytest.approx(5 / 8)
    # Asymmetric range [0, 10]: only the upper side can saturate.
    assert saturation_rate([[9.6], [0.0], [5.0], [10.0]], [(0.0, 10.0)]) == 0.5
    assert saturation_rate(ctrl[:, 2:], [None]) == 0.0


def test_hf_energy():
    u = np.array([0.0, 1.0, 1.0, 3.0])
    assert hf_energy(u) == pytest.approx(math.sqrt((1 + 0 + 4) / 3))
    u2 = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert hf_energy(u2) == pytest.approx(5.0)
    assert hf_energy(np.ones((10, 3))) == 0.0


def test_recovery_time():
    t = np.round(np.arange(10) * 0.1, 10)
    e = np.array([0.0, 0.0, 0.0, 1.0, 0.8, 0.5, 0.2, 0.05, 0.3, 0.01])
    # Push at 0.3; above 0.25 at rows 3, 4, 5 and 8; inside for good from row 9.
    assert recovery_time(t, e, 0.3, 0.25) == pytest.approx(0.6)
    # Threshold 0.35: last sample above is row 5, so recovered at row 6 (t = 0.6).
    assert recovery_time(t, e, 0.3, 0.35) == pytest.approx(0.3)
    assert recovery_time(t, e, 0.3, 2.0) == 0.0
    # Never settles.
    assert recovery_time(t, np.r_[e[:-1], 1.0], 0.3, 0.25) == math.inf
    # Default threshold: baseline 0 + 10 % of the peak 1.0 = 0.1 -> last above is row 8.
    assert recovery_time(t, e, 0.3) == pytest.approx(0.6)
    # A later push bounds the window.
    assert recovery_time(t, e, 0.3, 0.25, until=0.75) == pytest.approx(0.3)


def test_contact_anomalies():
    depth = [0.0, 0.01, 0.02, 0.0, 0.006, 0.0, 0.0]
    assert contact_anomalies(depth, tol=0.005) == 2
    assert contact_anomalies([0.01, 0.0], tol=0.005) == 1
    assert contact_anomalies([], tol=0.005) == 0


def test_episode_metrics_on_a_synthetic_log():
    T = 100
    t = np.arange(T) * 0.01
    err = np.where(t < 0.5, 0.0, np.exp(-(t - 0.5) / 0.05))
    ctrl = np.zeros((T, 1))
    ctrl[50:55] = 1.0  # saturated for 5 of 100 steps
    arrays = {
        "time": t,
        "qpos": np.zeros((T, 1)),
        "qvel": np.zeros((T, 1)),
        "ctrl": ctrl,
        "qfrc_applied": np.zeros((T, 1)),
        "mocap_pos": np.zeros((T, 0, 3)),
        "mocap_quat": np.zeros((T, 0, 4)),
        "q_track_err": err,
        "contact_depth": np.zeros(T),
    }
    meta = {"ctrl_range": [[-1.0, 1.0]], "timestep": 0.01, "nbody": 2}
    events = [{"time": 0.5, "kind": "push", "name": "b"}]
    m = episode_metrics(EpisodeLog(arrays, events, meta), threshold=0.1)
    assert m["error_key"] == "track_err"
    assert m["rms_error"] == pytest.approx(math.sqrt(np.mean(err**2)))
    assert m["peak_error"] == 1.0
    assert m["saturation_rate"] == pytest.approx(0.05)
    assert m["hf_energy"] == pytest.approx(math.sqrt(2 / 99))
    # exp(-(t - 0.5) / 0.05) <= 0.1 from t - 0.5 >= 0.05 ln 10 = 0.1151: the 0.12 sample.
    assert m["recovery_time"] == pytest.approx(0.12)
    assert m["pushes"] == 1 and m["contact_anomalies"] == 0
