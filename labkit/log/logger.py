"""The episode logger a :class:`labkit.sim.Session` taps into its loop.

Every row is copied into preallocated chunks (``np.copyto`` into owned
memory), so no row aliases ``MjData``: the chapter's logger appends views
and ends up with every frame equal to the last one; this one cannot. There
is no file I/O per step: :meth:`EpisodeLogger.save` writes once.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from labkit.log.format import SCHEMA_VERSION, EpisodeLog, model_bytes, model_hash, save_log

STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)


def get_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The full integration state (``mj_getState(mjSTATE_INTEGRATION)``)."""
    out = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, out, STATE_SPEC)
    return out


class _Chunks:
    """A growable array of fixed-shape rows, stored in preallocated chunks."""

    def __init__(self, shape: tuple[int, ...], dtype: Any = float, chunk: int = 4096) -> None:
        self.shape = tuple(shape)
        self.dtype = dtype
        self.chunk = chunk
        self._chunks: list[np.ndarray] = []
        self._n = 0  # rows in the last chunk
        self.rows = 0

    def _row(self) -> np.ndarray:
        if not self._chunks or self._n == self.chunk:
            self._chunks.append(np.empty((self.chunk, *self.shape), dtype=self.dtype))
            self._n = 0
        row = self._chunks[-1][self._n]
        self._n += 1
        self.rows += 1
        return row

    def append(self, value: Any) -> None:
        # A 0-d row is a view of one element; write through the chunk instead.
        if self.shape:
            np.copyto(self._row(), value)
        else:
            self._row()
            self._chunks[-1][self._n - 1] = value

    def fill(self, value: Any, n: int) -> None:
        for _ in range(n):
            self.append(value)

    def array(self) -> np.ndarray:
        if not self._chunks:
            return np.empty((0, *self.shape), dtype=self.dtype)
        parts = self._chunks[:-1] + [self._chunks[-1][: self._n]]
        return np.concatenate(parts, axis=0)


class EpisodeLogger:
    """Record an episode from a running :class:`labkit.sim.Session`.

    Parameters
    ----------
    chunk
        Rows per preallocated chunk.
    contacts
        Also log the contact count and deepest penetration per step.
    embed_model
        Store the compiled model (MJB bytes) in the file, so a replay works
        even when the model cannot be loaded by name.
    meta
        Extra metadata merged into ``meta``.

    Notes
    -----
    Layers: per step (state, inputs, contacts, ``q_`` quantities), per control
    period (``ctrl_step`` and ``c_`` quantities), events (commands with
    their sim time) and state jumps (resets, custom calls).
    """

    def __init__(
        self,
        *,
        chunk: int = 4096,
        contacts: bool = True,
        embed_model: bool = True,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.chunk = int(chunk)
        self.contacts = contacts
        self.embed_model = embed_model
        self.extra_meta = dict(meta or {})
        self._model: mujoco.MjModel | None = None

    # -- recording (simulation thread) ---------------------------------
    def begin(self, session: Any) -> None:
        """Start (or restart) recording from the session's current state."""
        m, d = session.model, session.data
        self._model = m
        c = self.chunk
        # The per-step state and inputs are one packed row written by a single
        # mj_getState call (fields in mjtState bit order); to_log splits it.
        self._fields = [
            (name, int(bit), shape)
            for name, bit, shape in (
                ("time", mujoco.mjtState.mjSTATE_TIME, ()),
                ("qpos", mujoco.mjtState.mjSTATE_QPOS, (m.nq,)),
                ("qvel", mujoco.mjtState.mjSTATE_QVEL, (m.nv,)),
                ("act", mujoco.mjtState.mjSTATE_ACT, (m.na,)),
                ("ctrl", mujoco.mjtState.mjSTATE_CTRL, (m.nu,)),
                ("qfrc_applied", mujoco.mjtState.mjSTATE_QFRC_APPLIED, (m.nv,)),
                ("mocap_pos", mujoco.mjtState.mjSTATE_MOCAP_POS, (m.nmocap, 3)),
                ("mocap_quat", mujoco.mjtState.mjSTATE_MOCAP_QUAT, (m.nmocap, 4)),
            )
        ]
        self._row_spec = sum(bit for _, bit, _ in self._fields)
        self._shapes = {"row": (mujoco.mj_stateSize(m, self._row_spec),)}
        if self.contacts:
            self._shapes["ncon"] = ()
            self._shapes["contact_depth"] = ()
        self._done: dict[str, list[np.ndarray]] = {k: [] for k in self._shapes}
        self._cur: dict[str, np.ndarray] = {}
        self._r = c  # forces a fresh chunk on the first row
        self._xfrc_zero = bytes(d.xfrc_applied.nbytes)
        self._xfrc_step: list[int] = []
        self._xfrc_body: list[int] = []
        self._xfrc_value: list[np.ndarray] = []
        self._q: dict[str, _Chunks] = {}
        self._ctrl_step: list[int] = []
        self._c: dict[str, _Chunks] = {}
        self._jump_step: list[int] = []
        self._jump_state: list[np.ndarray] = []
        self.events: list[dict[str, Any]] = []
        self.rows = 0
        self.initial_state = get_state(m, d)
        self.initial_params = session.params.as_dict()
        self.model_hash = model_hash(m)

    def record(self, session: Any, quantities: dict[str, Any] | None = None) -> None:
        """Append one row: the state before the step and the inputs of the step."""
        d = session.data
        r = self._r
        if r == self.chunk:
            self._new_chunk()
            r = 0
        # One C call copies the row into owned memory: rows never alias MjData.
        mujoco.mj_getState(self._model, d, self._row_buf[r], self._row_spec)
        self._r = r + 1
        x = d.xfrc_applied
        # Sparse: most steps carry no push. Comparing raw bytes with zeros is
        # ~5x cheaper than x.any() (a -0.0 only costs the exact check below).
        if x.tobytes() != self._xfrc_zero:
            for b in np.flatnonzero(np.any(x != 0.0, axis=1)):
                self._xfrc_step.append(self.rows)
                self._xfrc_body.append(int(b))
                self._xfrc_value.append(x[b].copy())
        if self.contacts:
            n = d.ncon
            self._ncon_buf[r] = n
            self._depth_buf[r] = max(0.0, -float(d.contact.dist.min())) if n else 0.0
        if quantities:
            self._record_quantities(self._q, quantities, self.rows)
        self.rows += 1

    def _new_chunk(self) -> None:
        for k, arr in self._cur.items():
            self._done[k].append(arr)
        dtypes = {"ncon": np.int32}
        self._cur = {
            k: np.empty((self.chunk, *shape), dtype=dtypes.get(k, float))
            for k, shape in self._shapes.items()
        }
        # The hot loop writes through these (no dict look-ups per row).
        self._row_buf = self._cur["row"]
        self._ncon_buf = self._cur.get("ncon")
        self._depth_buf = self._cur.get("contact_depth")
        self._r = 0

    def _field(self, k: str) -> np.ndarray:
        parts = list(self._done[k])
        if k in self._cur:
            parts.append(self._cur[k][: self._r])
        if not parts:
            return np.empty((0, *self._shapes[k]))
        return np.concatenate(parts, axis=0)

    def record_control(self, session: Any, quantities: dict[str, Any]) -> None:
        """Append per-control-period quantities (planner cost, solve time, ...)."""
        row = len(self._ctrl_step)
        self._ctrl_step.append(self.rows)
        self._record_quantities(self._c, quantities, row)

    def _record_quantities(self, store: dict[str, _Chunks], q: dict[str, Any], row: int) -> None:
        for name, value in q.items():
            v = np.asarray(value, dtype=float)
            buf = store.get(name)
            if buf is None:
                buf = store[name] = _Chunks(v.shape, float, self.chunk)
                buf.fill(np.nan, row)  # appeared late: earlier rows unknown
            elif buf.rows < row:
                buf.fill(np.nan, row - buf.rows)
            buf.append(v)

    def event(self, event: dict[str, Any]) -> None:
        """Record an applied command (time, step, kind, name, value, id)."""
        ev = dict(event)
        ev["row"] = self.rows
        self.events.append(ev)

    def jump(self, session: Any) -> None:
        """Record that the state jumped (reset, custom call) before the next row."""
        self._jump_step.append(self.rows)
        self._jump_state.append(get_state(session.model, session.data))

    # -- output ----------------------------------------------------------
    def to_log(self, session: Any) -> EpisodeLog:
        """The episode so far as an :class:`EpisodeLog` (arrays are copies)."""
        m, d = session.model, session.data
        T = self.rows
        a: dict[str, np.ndarray] = {k: self._field(k) for k in self._shapes if k != "row"}
        packed, col = self._field("row"), 0
        for name, bit, shape in self._fields:
            width = mujoco.mj_stateSize(m, bit)
            a[name] = packed[:, col : col + width].reshape(T, *shape).copy()
            col += width
        a["xfrc_step"] = np.array(self._xfrc_step, dtype=np.int64)
        a["xfrc_body"] = np.array(self._xfrc_body, dtype=np.int64)
        a["xfrc_value"] = (
            np.array(self._xfrc_value, dtype=float).reshape(-1, 6)
            if self._xfrc_value
            else np.zeros((0, 6))
        )
        for name, buf in self._q.items():
            arr = buf.array()
            if arr.shape[0] < T:  # vanished late: pad the tail
                pad = np.full((T - arr.shape[0], *arr.shape[1:]), np.nan)
                arr = np.concatenate([arr, pad])
            a[f"q_{name}"] = arr
        a["ctrl_step"] = np.array(self._ctrl_step, dtype=np.int64)
        C = len(self._ctrl_step)
        for name, buf in self._c.items():
            arr = buf.array()
            if arr.shape[0] < C:
                arr = np.concatenate([arr, np.full((C - arr.shape[0], *arr.shape[1:]), np.nan)])
            a[f"c_{name}"] = arr
        a["initial_state"] = self.initial_state.copy()
        a["final_state"] = get_state(m, d)
        S = self.initial_state.shape[0]
        a["jump_step"] = np.array(self._jump_step, dtype=np.int64)
        a["jump_state"] = (
            np.array(self._jump_state, dtype=float) if self._jump_state else np.zeros((0, S))
        )
        if self.embed_model:
            a["model_mjb"] = np.frombuffer(model_bytes(m), dtype=np.uint8).copy()
        return EpisodeLog(arrays=a, events=list(self.events), meta=self._meta(session))

    def save(self, path: str | Path, session: Any) -> Path:
        """Write the episode to ``path`` (.npz)."""
        return save_log(self.to_log(session), path)

    def _meta(self, session: Any) -> dict[str, Any]:
        import labkit

        m = session.model
        ctrl_range = [
            [float(lo), float(hi)] if m.actuator_ctrllimited[i] else None
            for i, (lo, hi) in enumerate(m.actuator_ctrlrange)
        ]
        meta = {
            "schema_version": SCHEMA_VERSION,
            "lab": session.lab,
            "model": session.model_name,
            "model_hash": self.model_hash,
            # "labkit": model is a labkit.models.load() name; "custom": only the MJCF name.
            "model_source": "labkit" if getattr(session, "model_named", True) else "custom",
            "labkit_version": labkit.__version__,
            "mujoco_version": mujoco.__version__,
            "params": self.initial_params,
            "seed": session.seed,
            "timestep": float(m.opt.timestep),
            "state_spec": STATE_SPEC,
            "nq": m.nq,
            "nv": m.nv,
            "nu": m.nu,
            "na": m.na,
            "nbody": m.nbody,
            "nmocap": m.nmocap,
            "split_step": bool(session.stepper.split_step),
            "control_dt": session.stepper.control_rate.period,
            "slow_dt": session.stepper.slow_rate.period,
            "ctrl_range": ctrl_range,
            "body_names": [m.body(i).name for i in range(m.nbody)],
            "actuator_names": [m.actuator(i).name for i in range(m.nu)],
            "xfrc_storage": "sparse",
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        meta.update(self.extra_meta)
        return meta
