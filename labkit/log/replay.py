"""State replay (show what happened) and control replay (prove it reproduces).

*State replay* writes each logged ``qpos``/``qvel``/``time``/mocap pose into
its own ``MjData`` and calls ``mj_forward``: it reproduces the picture, not
the physics. *Control replay* resets to the logged initial full state and
re-applies the logged ``ctrl``, ``qfrc_applied``, ``xfrc_applied`` and mocap
poses step by step in the session's step order; every input that changed
physics was logged (rule 4 of docs/architecture.md), so the replayed states must equal the
logged ones bit for bit. The first step and field where they do not is where
an input went unrecorded.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from labkit.errors import LabkitError, ReplayMismatchError
from labkit.log.format import EpisodeLog, load_log, model_hash


def _as_log(log: EpisodeLog | str | Path) -> EpisodeLog:
    return log if isinstance(log, EpisodeLog) else load_log(log)


def model_for_log(
    log: EpisodeLog | str | Path,
    model: mujoco.MjModel | None = None,
    *,
    allow_mismatch: bool = False,
) -> mujoco.MjModel:
    """Find the model a log was recorded on and check its hash.

    Order: ``model`` if given (``"embedded"``: the copy stored in the log);
    else :func:`labkit.models.load` of ``meta["model"]``, then the embedded
    copy. For a log of a custom model (``meta["model_source"] == "custom"``,
    the session got an ``MjModel`` without a labkit name) the embedded copy
    comes first.

    Raises
    ------
    ReplayMismatchError
        The model's hash differs from the log's (pass ``allow_mismatch=True``
        to replay anyway), or its sizes do not fit the log at all.
    LabkitError
        No model can be found.
    """
    log = _as_log(log)
    meta = log.meta
    source = "the model passed in"
    embedded = "the model embedded in the log"
    if isinstance(model, str) and model == "embedded":
        if "model_mjb" not in log:
            raise LabkitError("this log embeds no model (it was saved with embed_model=False)")
        model, source = _from_mjb(log["model_mjb"]), embedded
    elif model is None:
        if meta.get("model_source") == "custom" and "model_mjb" in log:
            model, source = _from_mjb(log["model_mjb"]), embedded
        else:
            model, source = _load_by_name(meta.get("model")), f"model {meta.get('model')!r}"
        if model is None and "model_mjb" in log:
            model, source = _from_mjb(log["model_mjb"]), embedded
        if model is None:
            raise LabkitError(
                f"cannot find the model {meta.get('model')!r} of this log: it is not a labkit "
                f"model name and the log embeds no model; pass the model explicitly"
            )
    sizes = {k: getattr(model, k) for k in ("nq", "nv", "nu", "nbody", "nmocap")}
    wrong = {k: (v, meta[k]) for k, v in sizes.items() if v != meta[k]}
    if wrong:
        text = ", ".join(f"{k}={have} (log: {want})" for k, (have, want) in wrong.items())
        raise ReplayMismatchError(f"{source} does not fit the log: {text}")
    h = model_hash(model)
    if h != meta["model_hash"] and not allow_mismatch:
        raise ReplayMismatchError(
            f"{source} differs from the one the log was recorded on (hash {h[:12]} vs "
            f"{str(meta['model_hash'])[:12]}); the model file or mujoco version changed. "
            f"Pass allow_mismatch=True (--allow-model-mismatch) to replay on it anyway"
            + (", or model='embedded' to replay on the recorded copy" if "model_mjb" in log else "")
        )
    return model


def _load_by_name(name: Any) -> mujoco.MjModel | None:
    if not isinstance(name, str) or not name:
        return None
    from labkit.errors import ModelError, UnknownNameError
    from labkit.models import load

    try:
        return load(name)
    except (UnknownNameError, ModelError):
        return None


def _from_mjb(buf: np.ndarray) -> mujoco.MjModel:
    fd, tmp = tempfile.mkstemp(suffix=".mjb")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(np.asarray(buf, dtype=np.uint8).tobytes())
        return mujoco.MjModel.from_binary_path(tmp)
    finally:
        os.unlink(tmp)


class StateReplay:
    """Step through a log's states on a private ``MjData`` (a timeline).

    Parameters
    ----------
    log
        An :class:`EpisodeLog` or a path.
    model, allow_mismatch
        See :func:`model_for_log`.

    Examples
    --------
    >>> rp = StateReplay("episode.npz")               # doctest: +SKIP
    >>> data = rp.seek(rp.index_at(1.5))              # doctest: +SKIP
    >>> for i, data in rp.frames(speed=2.0): ...      # doctest: +SKIP
    """

    def __init__(
        self,
        log: EpisodeLog | str | Path,
        model: mujoco.MjModel | None = None,
        *,
        allow_mismatch: bool = False,
    ) -> None:
        self.log = _as_log(log)
        self.model = model_for_log(self.log, model, allow_mismatch=allow_mismatch)
        self.data = mujoco.MjData(self.model)
        self.index = -1
        self.clock = self.log.clock  # sim time made monotonic across resets

    def __len__(self) -> int:
        return self.log.T

    @property
    def duration(self) -> float:
        """Sim seconds covered by the log (on the episode clock)."""
        return float(self.clock[-1] - self.clock[0]) if len(self.clock) else 0.0

    def index_at(self, t: float) -> int:
        """The last row whose episode-clock time is <= ``t`` (clamped to the log).

        The episode clock (:attr:`clock`) equals the logged sim time until the
        first reset, and keeps counting forward after it.
        """
        i = int(np.searchsorted(self.clock, t + 1e-9 * self.model.opt.timestep, side="right"))
        return min(max(i - 1, 0), max(self.log.T - 1, 0))

    def seek(self, i: int) -> mujoco.MjData:
        """Show row ``i``: write its state and mocap poses, ``mj_forward``; return data."""
        if not -self.log.T <= i < self.log.T:
            raise IndexError(f"row {i} outside the log's {self.log.T} rows")
        i %= self.log.T
        d, lg = self.data, self.log
        d.time = float(lg.time[i])
        d.qpos[:] = lg.qpos[i]
        d.qvel[:] = lg.qvel[i]
        d.ctrl[:] = lg.ctrl[i]
        if self.model.nmocap:
            d.mocap_pos[:] = lg.mocap_pos[i]
            d.mocap_quat[:] = lg.mocap_quat[i]
        if "act" in lg and self.model.na:
            d.act[:] = lg["act"][i]
        mujoco.mj_forward(self.model, d)
        self.index = i
        return d

    def frames(
        self,
        *,
        speed: float = 1.0,
        realtime: bool = True,
        fps: float = 60.0,
        start: int = 0,
        stop: int | None = None,
    ) -> Iterator[tuple[int, mujoco.MjData]]:
        """Yield ``(row, data)`` at about ``fps`` frames per wall second.

        With ``realtime`` the generator sleeps so that ``speed`` sim seconds
        pass per wall second; without it, it yields as fast as the consumer
        takes frames (still one frame per ``speed / fps`` sim seconds).
        """
        stop = self.log.T if stop is None else min(stop, self.log.T)
        if start >= stop:
            return
        t = self.clock
        frame_dt = speed / fps
        wall0, sim0 = time.perf_counter(), float(t[start])
        i = start
        while i < stop:
            yield i, self.seek(i)
            target = t[i] + frame_dt - 1e-9 * frame_dt
            j = int(np.searchsorted(t, target, side="left"))
            i = max(i + 1, j)
            if realtime and i < stop:
                ahead = (float(t[i]) - sim0) / speed - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)


@dataclass
class ReplayResult:
    """The outcome of a control replay.

    Attributes
    ----------
    exact
        True when every replayed state equals the logged one bit for bit.
    steps
        Steps replayed.
    first_step, first_field, first_time, first_diff
        Where the replay first departed: the row whose state differs (the
        step before it is the first one whose inputs did not reproduce it),
        the field (``qpos``, ``qvel``, ``act``, ``time`` or ``final_state``),
        its sim time and the max absolute difference there.
    max_diff
        Max absolute difference per field over the whole replay.
    qpos, qvel
        The replayed trajectories (T, nq), (T, nv).
    """

    exact: bool
    steps: int
    first_step: int | None = None
    first_field: str | None = None
    first_time: float | None = None
    first_diff: float = 0.0
    max_diff: dict[str, float] = field(default_factory=dict)
    qpos: np.ndarray | None = None
    qvel: np.ndarray | None = None

    def message(self) -> str:
        """One line for people."""
        if self.exact:
            return f"control replay is bit-exact over {self.steps} steps (max |diff| = 0)"
        return (
            f"control replay departs at step {self.first_step} (t = {self.first_time:.6g} s) "
            f"in {self.first_field} by {self.first_diff:.3g}; max |diff| "
            + ", ".join(f"{k} {v:.3g}" for k, v in self.max_diff.items())
            + ". An input was not logged (a push, a mocap move, a model change?)"
        )

    def __str__(self) -> str:
        return self.message()


def control_replay(
    log: EpisodeLog | str | Path,
    model: mujoco.MjModel | None = None,
    *,
    allow_mismatch: bool = False,
    progress: bool = False,
) -> ReplayResult:
    """Re-simulate a log from its initial state and logged inputs; compare states.

    Parameters
    ----------
    log
        An :class:`EpisodeLog` or a path.
    model, allow_mismatch
        See :func:`model_for_log` (a changed model raises
        :class:`~labkit.errors.ReplayMismatchError` unless allowed).
    progress
        Show a tqdm bar.

    Returns
    -------
    ReplayResult
    """
    lg = _as_log(log)
    m = model_for_log(lg, model, allow_mismatch=allow_mismatch)
    d = mujoco.MjData(m)
    meta = lg.meta
    spec = int(meta.get("state_spec", int(mujoco.mjtState.mjSTATE_INTEGRATION)))
    mujoco.mj_setState(m, d, lg["initial_state"], spec)
    split = bool(meta.get("split_step", True))
    T = lg.T
    qpos_l, qvel_l, time_l = lg.qpos, lg.qvel, lg.time
    act_l = lg["act"] if "act" in lg and m.na else None
    ctrl, qfrc = lg.ctrl, lg.qfrc_applied
    mpos, mquat = lg.mocap_pos, lg.mocap_quat
    # Sparse xfrc rows grouped by step.
    xsteps = lg.arrays.get("xfrc_step")
    dense = lg.arrays.get("xfrc_applied")
    by_step: dict[int, list[int]] = {}
    if dense is None and xsteps is not None:
        for k, s in enumerate(xsteps):
            by_step.setdefault(int(s), []).append(k)
    jumps = lg.jumps()
    out_q = np.empty_like(qpos_l)
    out_v = np.empty_like(qvel_l)
    res = ReplayResult(exact=True, steps=T)
    maxd = {"qpos": 0.0, "qvel": 0.0}
    if act_l is not None:
        maxd["act"] = 0.0
    maxd["time"] = 0.0

    def compare(row: int) -> None:
        fields = [("time", np.array([d.time]), time_l[row : row + 1])]
        fields += [("qpos", d.qpos, qpos_l[row]), ("qvel", d.qvel, qvel_l[row])]
        if act_l is not None:
            fields.append(("act", d.act, act_l[row]))
        for name, have, want in fields:
            diff = np.abs(np.asarray(have) - want)
            # NaN on either side counts as a departure.
            bad = bool(np.any(have != want))
            dmax = float(np.nanmax(diff)) if diff.size else 0.0
            if np.any(np.isnan(diff)):
                dmax = float("inf")
            maxd[name] = max(maxd[name], dmax)
            if bad and res.first_step is None:
                res.exact = False
                res.first_step, res.first_field = row, name
                res.first_time, res.first_diff = float(time_l[row]), dmax

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=T, desc="control replay", unit="step")
    for i in range(T):
        for st in jumps.get(i, ()):
            mujoco.mj_setState(m, d, st, spec)
        compare(i)
        out_q[i], out_v[i] = d.qpos, d.qvel
        if m.nmocap:
            d.mocap_pos[:] = mpos[i]
            d.mocap_quat[:] = mquat[i]
        d.qfrc_applied[:] = qfrc[i]
        if dense is not None:
            d.xfrc_applied[:] = dense[i]
        else:
            d.xfrc_applied[:] = 0.0
            for k in by_step.get(i, ()):
                d.xfrc_applied[lg["xfrc_body"][k]] = lg["xfrc_value"][k]
        if split:
            mujoco.mj_step1(m, d)
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step2(m, d)
        else:
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step(m, d)
        if bar is not None and i % 200 == 199:
            bar.update(200)
    if bar is not None:
        bar.update(T - bar.n)
        bar.close()
    for st in jumps.get(T, ()):
        mujoco.mj_setState(m, d, st, spec)
    if "final_state" in lg:
        final = np.empty_like(lg["final_state"])
        mujoco.mj_getState(m, d, final, spec)
        # Compare only the physical state part (time, qpos, qvel, act) of the final state.
        n_phys = 1 + m.nq + m.nv + m.na
        diff = np.abs(final[:n_phys] - lg["final_state"][:n_phys])
        dmax = float(diff.max()) if diff.size else 0.0
        maxd["final_state"] = dmax
        if np.any(final[:n_phys] != lg["final_state"][:n_phys]) and res.first_step is None:
            res.exact = False
            res.first_step, res.first_field = T, "final_state"
            res.first_time, res.first_diff = float(d.time), dmax
    res.max_diff = maxd
    res.qpos, res.qvel = out_q, out_v
    return res
