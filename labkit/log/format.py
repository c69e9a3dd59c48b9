"""The episode log file (.npz): schema, saving, loading and validation.

Keys (``T`` logged steps; row ``i`` is the state *before* step ``i`` and the
inputs applied *during* step ``i``):

=====================  ===================  ===========================================
key                    shape                meaning
=====================  ===================  ===========================================
``time``               (T,)                 sim time at the start of the step
``qpos``, ``qvel``     (T, nq), (T, nv)     state before the step
``act``                (T, na)              actuator activations
``ctrl``               (T, nu)              controls applied during the step
``qfrc_applied``       (T, nv)              generalized disturbance forces
``xfrc_step``          (K,)                 sparse ``xfrc_applied``: row index,
``xfrc_body``          (K,)                 body id,
``xfrc_value``         (K, 6)               wrench (force, torque; world frame)
``mocap_pos``          (T, nmocap, 3)       mocap positions during the step
``mocap_quat``         (T, nmocap, 4)       mocap orientations
``ncon``               (T,)                 active contacts
``contact_depth``      (T,)                 deepest penetration (m, >= 0)
``q_<name>``           (T, ...)             per-step task quantities (errors, costs)
``ctrl_step``          (C,)                 rows where a control period started
``c_<name>``           (C, ...)             per-control-period quantities
``initial_state``      (S,)                 ``mj_getState(mjSTATE_INTEGRATION)`` at row 0
``final_state``        (S,)                 the same after the last step
``jump_step``          (J,)                 rows before which the state jumped (reset,
``jump_state``         (J, S)               custom call) and the state after the jump
``model_mjb``          (B,) uint8           the compiled model (optional)
``events``             JSON text            ``[{time, step, kind, name, value, id}]``
``meta``               JSON text            see below
=====================  ===================  ===========================================

``meta``: ``schema_version``, ``lab``, ``model`` (name for
:func:`labkit.models.load`), ``model_hash`` (sha256 of ``mj_saveModel``),
``labkit_version``, ``mujoco_version``, ``params`` (values at row 0),
``seed``, ``timestep``, ``state_spec``, sizes (``nq nv nu na nbody
nmocap``), ``split_step`` (whether the loop used ``mj_step1/2``),
``control_dt``, ``slow_dt``, ``ctrl_range`` (per actuator, ``null`` when
unlimited), ``created``.

A dense ``xfrc_applied (T, nbody, 6)`` key is accepted instead of the sparse
triple.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from labkit.errors import LogFormatError

SCHEMA_VERSION = 1

_REQUIRED = (
    "time",
    "qpos",
    "qvel",
    "ctrl",
    "qfrc_applied",
    "mocap_pos",
    "mocap_quat",
    "initial_state",
    "events",
    "meta",
)
_META_REQUIRED = ("schema_version", "model", "model_hash", "nq", "nv", "nu", "nbody", "nmocap")


def model_hash(model: mujoco.MjModel) -> str:
    """sha256 (hex) of the compiled model's binary (``mj_saveModel``)."""
    return hashlib.sha256(model_bytes(model)).hexdigest()


def model_bytes(model: mujoco.MjModel) -> bytes:
    """The compiled model as MJB bytes."""
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


@dataclass
class EpisodeLog:
    """An episode in memory: arrays, events and metadata.

    Attributes
    ----------
    arrays
        Every array key of the file (``events`` and ``meta`` excluded).
    events
        Applied commands and warnings, in order.
    meta
        Metadata (see the module docstring).
    """

    arrays: dict[str, np.ndarray]
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.arrays[key]
        except KeyError:
            raise LogFormatError(
                f"the log has no key {key!r}; it has: {', '.join(sorted(self.arrays))}"
            ) from None

    def __contains__(self, key: str) -> bool:
        return key in self.arrays

    @property
    def T(self) -> int:
        """Number of logged steps."""
        return int(self.arrays["time"].shape[0])

    @property
    def time(self) -> np.ndarray:
        return self.arrays["time"]

    @property
    def clock(self) -> np.ndarray:
        """Episode time: the logged sim time, continued forward across resets.

        Equal to :attr:`time` until the first reset (where sim time jumps
        back); strictly increasing. Plots and metrics use it as the time axis.
        """
        t = self.arrays["time"]
        if len(t) == 0:
            return t.copy()
        dt = float(self.meta.get("timestep", 0.0)) or (
            float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        )
        steps = np.diff(t)
        return t[0] + np.concatenate([[0.0], np.cumsum(np.where(steps > 0, steps, dt))])

    def event_clock(self, event: dict[str, Any]) -> float:
        """An event's position on :attr:`clock` (its row when known, else its sim time)."""
        row = event.get("row")
        if isinstance(row, int) and 0 <= row < self.T:
            return float(self.clock[row])
        if isinstance(row, int) and row == self.T and self.T:
            return float(self.clock[-1] + float(self.meta.get("timestep", 0.0)))
        return float(event["time"])

    @property
    def qpos(self) -> np.ndarray:
        return self.arrays["qpos"]

    @property
    def qvel(self) -> np.ndarray:
        return self.arrays["qvel"]

    @property
    def ctrl(self) -> np.ndarray:
        return self.arrays["ctrl"]

    @property
    def qfrc_applied(self) -> np.ndarray:
        return self.arrays["qfrc_applied"]

    @property
    def mocap_pos(self) -> np.ndarray:
        return self.arrays["mocap_pos"]

    @property
    def mocap_quat(self) -> np.ndarray:
        return self.arrays["mocap_quat"]

    @property
    def xfrc_applied(self) -> np.ndarray:
        """Dense ``(T, nbody, 6)`` applied wrenches, rebuilt from the sparse rows."""
        if "xfrc_applied" in self.arrays:
            return self.arrays["xfrc_applied"]
        out = np.zeros((self.T, int(self.meta["nbody"]), 6))
        steps = self.arrays.get("xfrc_step", np.zeros(0, int))
        if steps.size:
            out[steps, self.arrays["xfrc_body"]] = self.arrays["xfrc_value"]
        return out

    def quantities(self) -> dict[str, np.ndarray]:
        """Per-step task quantities ``{name: (T, ...)}`` (the ``q_`` keys)."""
        return {k[2:]: v for k, v in self.arrays.items() if k.startswith("q_")}

    def control_quantities(self) -> dict[str, np.ndarray]:
        """Per-control-period quantities ``{name: (C, ...)}`` (the ``c_`` keys)."""
        return {k[2:]: v for k, v in self.arrays.items() if k.startswith("c_")}

    def jumps(self) -> dict[int, list[np.ndarray]]:
        """``{row: [state, ...]}``: state jumps applied before a row (in order)."""
        out: dict[int, list[np.ndarray]] = {}
        if "jump_step" in self.arrays:
            for s, st in zip(self.arrays["jump_step"], self.arrays["jump_state"], strict=True):
                out.setdefault(int(s), []).append(st)
        return out

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        """The events of one kind (``"push"``, ``"param"``, ...)."""
        return [e for e in self.events if e.get("kind") == kind]

    def save(self, path: str | Path) -> Path:
        """Write the log (compressed .npz); return the path."""
        return save_log(self, path)


def save_log(log: EpisodeLog, path: str | Path) -> Path:
    """Write ``log`` as a compressed .npz at ``path`` (``.npz`` is appended if missing)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(log.arrays)
    payload["events"] = np.array(json.dumps(log.events, default=_json_default))
    payload["meta"] = np.array(json.dumps(log.meta, default=_json_default))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:  # write then rename: a crash never leaves half a log
        np.savez_compressed(fh, **payload)
    tmp.replace(path)
    return path


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return repr(o)


def load_log(path: str | Path) -> EpisodeLog:
    """Read and validate an episode log.

    Raises
    ------
    LogFormatError
        The file is missing, truncated or corrupt, lacks a key, has a newer
        schema than this labkit reads, or has arrays whose shapes disagree.
        The message names the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"no episode log at {path}")
    if not zipfile.is_zipfile(path):  # a cut-off .npz loses its zip directory
        raise LogFormatError(
            f"{path} is truncated or corrupt (no zip directory: not a complete .npz); "
            f"re-record the episode"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
        raise LogFormatError(
            f"{path} is truncated or corrupt (not a readable .npz: {exc}); re-record the episode"
        ) from exc
    except (ValueError, OSError) as exc:
        raise LogFormatError(f"{path} is not a readable .npz episode log: {exc}") from exc
    missing = [k for k in _REQUIRED if k not in arrays]
    if "xfrc_applied" not in arrays and not all(
        k in arrays for k in ("xfrc_step", "xfrc_body", "xfrc_value")
    ):
        missing.append("xfrc_applied (or xfrc_step/xfrc_body/xfrc_value)")
    if missing:
        raise LogFormatError(f"{path} is missing key(s): {', '.join(missing)}")
    try:
        meta = json.loads(str(arrays.pop("meta")))
        events = json.loads(str(arrays.pop("events")))
    except json.JSONDecodeError as exc:
        raise LogFormatError(f"{path}: meta or events is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict) or not isinstance(events, list):
        raise LogFormatError(f"{path}: meta must be a JSON object and events a JSON list")
    log = EpisodeLog(arrays=arrays, events=events, meta=meta)
    validate(log, str(path))
    return log


def validate(log: EpisodeLog, where: str = "log") -> None:
    """Check schema version, metadata and array shapes; raise LogFormatError."""
    meta = log.meta
    missing = [k for k in _META_REQUIRED if k not in meta]
    if missing:
        raise LogFormatError(f"{where}: meta lacks {', '.join(missing)}")
    version = meta["schema_version"]
    if not isinstance(version, int) or version < 1:
        raise LogFormatError(f"{where}: bad schema_version {version!r}")
    if version > SCHEMA_VERSION:
        raise LogFormatError(
            f"{where} uses log schema {version}, newer than the {SCHEMA_VERSION} this labkit "
            f"reads; upgrade labkit"
        )
    a = log.arrays
    T = a["time"].shape[0] if a["time"].ndim == 1 else -1
    if T < 0:
        raise LogFormatError(f"{where}: time must be 1-D, got shape {a['time'].shape}")
    nq, nv, nu = meta["nq"], meta["nv"], meta["nu"]
    nbody, nmocap = meta["nbody"], meta["nmocap"]
    want = {
        "qpos": (T, nq),
        "qvel": (T, nv),
        "ctrl": (T, nu),
        "qfrc_applied": (T, nv),
        "mocap_pos": (T, nmocap, 3),
        "mocap_quat": (T, nmocap, 4),
    }
    if "act" in a:
        want["act"] = (T, meta.get("na", 0))
    if "xfrc_applied" in a:
        want["xfrc_applied"] = (T, nbody, 6)
    for key in ("ncon", "contact_depth"):
        if key in a:
            want[key] = (T,)
    for key, shape in want.items():
        if a[key].shape != shape:
            raise LogFormatError(
                f"{where}: {key} has shape {a[key].shape}, expected {shape} "
                f"(T={T}, from time, and the sizes in meta)"
            )
    for key, arr in a.items():
        if key.startswith("q_") and arr.shape[:1] != (T,):
            raise LogFormatError(f"{where}: {key} has {arr.shape[0]} rows, expected {T}")
    if "xfrc_step" in a:
        k = a["xfrc_step"].shape[0]
        if a["xfrc_body"].shape != (k,) or a["xfrc_value"].shape != (k, 6):
            raise LogFormatError(f"{where}: xfrc_step/xfrc_body/xfrc_value disagree in length")
        if k and (a["xfrc_step"].min() < 0 or a["xfrc_step"].max() >= T):
            raise LogFormatError(f"{where}: xfrc_step indexes rows outside [0, {T})")
        if k and (a["xfrc_body"].min() < 0 or a["xfrc_body"].max() >= nbody):
            raise LogFormatError(f"{where}: xfrc_body indexes bodies outside [0, {nbody})")
    S = a["initial_state"].shape
    if len(S) != 1:
        raise LogFormatError(f"{where}: initial_state must be 1-D, got {S}")
    if "final_state" in a and a["final_state"].shape != S:
        raise LogFormatError(f"{where}: final_state has shape {a['final_state'].shape}, not {S}")
    if "jump_step" in a:
        J = a["jump_step"].shape[0]
        if a.get("jump_state", np.zeros((0,))).shape != (J, S[0]):
            raise LogFormatError(f"{where}: jump_state must have shape {(J, S[0])}")
    if "ctrl_step" in a:
        C = a["ctrl_step"].shape[0]
        for key, arr in a.items():
            if key.startswith("c_") and arr.shape[:1] != (C,):
                raise LogFormatError(f"{where}: {key} has {arr.shape[0]} rows, expected {C}")
    for e in log.events:
        if not isinstance(e, dict) or "time" not in e or "kind" not in e:
            raise LogFormatError(f"{where}: every event needs 'time' and 'kind', got {e!r}")
