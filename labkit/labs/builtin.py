"""The course's labs, one builder each (registered on import).

Every builder returns a :class:`~labkit.labs.base.LabSpec`: a model, a pure
controller wrapped as the session's policy (it reads ``data`` and returns
``ctrl``; the session writes it), the parameters a student tunes, and what
the viewer shows. Quantities published to the viewer and the log are cheap
copies of what the controller already computed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.errors import InvalidInputError
from labkit.labs.base import LabSpec, PlotSpec, register
from labkit.params import Param, ParamSet, bool_param, choice_param, float_param, int_param
from labkit.robot import Arm

TOOL = "attachment_site"


def _side_push(body: str) -> dict:
    """The arm labs' Push button: 40 N sideways (+y) on ``body`` for 0.1 s."""
    return {"body": body, "magnitude": 40.0, "direction": (0.0, 1.0, 0.0), "duration": 0.1}


def _mocap(model: mujoco.MjModel, body: str) -> int:
    return int(model.body_mocapid[model.body(body).id])


def _q_reader(*names: str) -> Callable[[Any], list[float] | None]:
    def read(snap: Any) -> list[float] | None:
        q = snap.quantities
        if not q or names[0] not in q:
            return None
        return [float(q[n]) for n in names]

    return read


class _Cached:
    """Rebuild a params object only when the lab's parameter values change.

    The :class:`ParamSet` tells us about every change (an observer sets a
    flag), so the per-step cost is one attribute read instead of copying and
    sorting every value.
    """

    def __init__(self, params: ParamSet, make: Callable[[dict[str, Any]], Any]) -> None:
        self.params, self.make = params, make
        self._stale = True
        self._value: Any = None
        params.observe(self._invalidate)

    def _invalidate(self, name: str, value: Any) -> None:
        self._stale = True

    def get(self) -> Any:
        """The object built from the current values (rebuilt after a change)."""
        if self._stale:
            # Clear first, then read: a change that lands in between sets the
            # flag again, so it is never lost.
            self._stale = False
            self._value = self.make(self.params.as_dict())
        return self._value


# ----------------------------------------------------------------- joint PD


@register(
    "joint-pd", "joint PD with bias compensation, a slow joint-target wave, pushes (S2.5-S2.6)"
)
def joint_pd_lab() -> LabSpec:
    """Joint PD on the torque Panda: ``tau = Kp (q_d - q) - Kd qdot + h(q, qdot)``."""
    model = models.load("panda_scene")
    arm = Arm(model, site=TOOL)
    home = model.key("home").qpos[arm.qpos_adr].copy()
    params = ParamSet(
        [
            float_param("kp", 100.0, 1.0, 1000.0, log=True, unit="N m/rad", doc="joint stiffness"),
            float_param("zeta", 1.0, 0.0, 2.0, doc="Kd = zeta 2 sqrt(Kp) (I_eff = 1)"),
            bool_param("bias_comp", True, doc="add qfrc_bias (gravity + Coriolis)"),
            float_param("amp", 0.3, 0.0, 0.8, unit="rad", doc="target wave on joints 1 and 4"),
            float_param("freq", 0.2, 0.05, 2.0, unit="Hz", doc="target wave frequency"),
        ]
    )
    state = {"q_des": home.copy()}
    out = {"err_j1": 0.0, "err_j4": 0.0, "tau_j1": 0.0, "tau_j4": 0.0, "err_norm": 0.0}

    def slow(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        # The slow layer (100 Hz) only moves the target (S2.5's multi-rate loop).
        w = params["amp"] * math.sin(2 * math.pi * params["freq"] * d.time)
        q_des = home.copy()
        q_des[0] += w
        q_des[3] += 0.5 * w
        state["q_des"] = q_des

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        kp = float(params["kp"])
        kd = float(params["zeta"]) * 2.0 * math.sqrt(kp)
        e = state["q_des"] - arm.q(d)
        tau = kp * e - kd * arm.qdot(d)
        if params["bias_comp"]:
            tau = tau + arm.bias(d)
        out.update(
            err_j1=float(e[0]),
            err_j4=float(e[3]),
            tau_j1=float(tau[0]),
            tau_j4=float(tau[3]),
            err_norm=float(np.linalg.norm(e)),
        )
        return arm.ctrl_for(tau, "torque", d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        slow=slow,
        slow_dt=0.01,
        quantities=lambda m, d: dict(out),
        keyframe="home",
        target=None,
        push=_side_push("link7"),
        gain_param="kp",
        plots=[
            PlotSpec("joint error [rad]", ["joint1", "joint4"], _q_reader("err_j1", "err_j4")),
            PlotSpec("torque [N m]", ["joint1", "joint4"], _q_reader("tau_j1", "tau_j4")),
        ],
    )


# ----------------------------------------------------------- task-space labs


def _pose_quantities(arm: Arm, mocap: int, out: dict[str, float]) -> Callable:
    """Position / orientation error of the tool against the mocap target, per step."""

    from labkit.robot import orientation_error

    sid = arm.site_id
    quat = np.empty(4)

    def quantities(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        # |x| as sqrt(x . x): np.linalg.norm's arithmetic without its overhead.
        dp = d.mocap_pos[mocap] - d.site_xpos[sid]
        out["pos_err_mm"] = 1e3 * math.sqrt(float(dp @ dp))
        mujoco.mju_mat2Quat(quat, d.site_xmat[sid])
        eo = orientation_error(quat, d.mocap_quat[mocap])
        out["ori_err_deg"] = math.degrees(math.sqrt(float(eo @ eo)))
        return dict(out)

    return quantities


_ERR_PLOT = PlotSpec(
    "tracking error", ["pos [mm]", "ori [deg]"], _q_reader("pos_err_mm", "ori_err_deg")
)


@register("opspace", "operational-space control of the torque Panda to a draggable target (S2.11)")
def opspace_lab() -> LabSpec:
    """mjctrl's ``opspace.py`` on the Panda: ``tau = J^T Lambda a + N tau_0 + h``."""
    from labkit.controllers import OSCParams, opspace

    model = models.load("panda_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
    params = ParamSet(
        [
            float_param("pos_stiffness", 100.0, 5.0, 2000.0, log=True, unit="N/m"),
            float_param("ori_stiffness", 50.0, 2.0, 1000.0, log=True, unit="N m/rad"),
            float_param("damping_ratio", 1.0, 0.0, 2.0, doc="zeta; Kd = zeta 2 sqrt(Kp)"),
            float_param("null_scale", 1.0, 0.0, 5.0, doc="scale on mjctrl's posture stiffness"),
            choice_param("form", "bias", ["bias", "full"], doc="full adds mu + p and Jdot qdot"),
        ]
    )

    def make(v: dict[str, Any]) -> OSCParams:
        from labkit.controllers import MJCTRL_KP_NULL

        return OSCParams(
            pos_stiffness=v["pos_stiffness"],
            ori_stiffness=v["ori_stiffness"],
            damping_ratio=v["damping_ratio"],
            null_stiffness=tuple(v["null_scale"] * k for k in MJCTRL_KP_NULL),
            form=v["form"],
        )

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0, "tau_norm": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = opspace(arm, d, d.mocap_pos[mocap], d.mocap_quat[mocap], cached.get())
        out["tau_norm"] = math.sqrt(float(res.command @ res.command))
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        target="target",
        sites=[TOOL],
        push=_side_push("link7"),
        gain_param="pos_stiffness",
        plots=[_ERR_PLOT, PlotSpec("torque norm [N m]", ["|tau|"], _q_reader("tau_norm"))],
    )


def _diffik_spec(nullspace: bool) -> LabSpec:
    from labkit.controllers import DiffIKParams, diffik

    model = models.load("panda_position_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
    preset = DiffIKParams.mjctrl_nullspace() if nullspace else DiffIKParams()
    decls = [
        float_param("damping", 1e-4, 1e-8, 1.0, log=True, doc="lambda^2 of the damped inverse"),
        float_param("integration_dt", 0.1, 0.01, 1.0, log=True, unit="s", doc="twist = K e / dt"),
        float_param("gain", 0.95, 0.05, 1.0, doc="Kpos = Kori"),
        float_param("max_joint_speed", 0.785, 0.05, 3.0, unit="rad/s", doc="uniform rescale"),
    ]
    if nullspace:
        decls.append(float_param("null_scale", 1.0, 0.0, 5.0, doc="scale on mjctrl's Kn"))
    params = ParamSet(decls)
    kn = np.asarray(preset.nullspace_gain) if nullspace else None

    def make(v: dict[str, Any]) -> DiffIKParams:
        kw: dict[str, Any] = dict(
            damping=v["damping"],
            integration_dt=v["integration_dt"],
            pos_gain=v["gain"],
            ori_gain=v["gain"],
            max_joint_speed=v["max_joint_speed"],
        )
        if nullspace:
            kw["nullspace_gain"] = tuple(v["null_scale"] * kn)
        return _replace(preset, **kw)

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = diffik(arm, d, d.mocap_pos[mocap], d.mocap_quat[mocap], cached.get())
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_position_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        target="target",
        sites=[TOOL],
        push=_side_push("link7"),
        plots=[_ERR_PLOT],
    )


def _replace(obj: Any, **kw: Any) -> Any:
    from dataclasses import fields, replace

    names = {f.name for f in fields(obj)}
    return replace(obj, **{k: v for k, v in kw.items() if k in names})


@register("diffik", "differential IK (damped least squares) on position servos (S2.2, S2.10)")
def diffik_lab() -> LabSpec:
    """mjctrl's ``diffik.py`` idea on the position-servo Panda."""
    return _diffik_spec(nullspace=False)


@register("diffik-nullspace", "differential IK with a nullspace posture task (mjctrl, S2.2)")
def diffik_nullspace_lab() -> LabSpec:
    """mjctrl's ``diffik_nullspace.py`` on the position-servo Panda."""
    return _diffik_spec(nullspace=True)


# ------------------------------------------------------------ impedance + pushes


@register(
    "impedance-push",
    "Cartesian impedance (torque Panda): push it, watch it recover; the target starts "
    "(and resets) at the tool, so it holds still until you drag or push (S2.6)",
)
def impedance_push_lab() -> LabSpec:
    """``tau = J^T (K e - D J qdot) + h``: a spring-damper at the tool, pushed from outside.

    The mocap target is put at the tool's pose at the start and after every
    reset (:attr:`LabSpec.on_reset`): the scene's default target sits about
    90 mm from the home tool pose, which made the lab open with a transient
    that hid the push response. Drag the target for a step response.
    """
    from labkit.controllers.impedance import ImpedanceParams, cartesian_impedance

    model = models.load("panda_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
    params = ParamSet(
        [
            float_param("pos_stiffness", 300.0, 10.0, 3000.0, log=True, unit="N/m"),
            float_param("ori_stiffness", 30.0, 1.0, 300.0, log=True, unit="N m/rad"),
            float_param("damping_ratio", 1.0, 0.0, 2.0, doc="zeta of D = 2 zeta sqrt(K Lambda)"),
            bool_param("bias_comp", True, doc="add the bias forces h(q, qdot)"),
            float_param("push_force", 40.0, 5.0, 200.0, unit="N", doc="force of the Push button"),
        ]
    )

    def make(v: dict[str, Any]) -> ImpedanceParams:
        return ImpedanceParams(
            pos_stiffness=v["pos_stiffness"],
            ori_stiffness=v["ori_stiffness"],
            damping_ratio=v["damping_ratio"],
            bias_compensation=v["bias_comp"],
        )

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0, "force_N": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = cartesian_impedance(arm, d, d.mocap_pos[mocap], d.mocap_quat[mocap], cached.get())
        out["force_N"] = float(np.linalg.norm(res.force[:3]))
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    tool_quat = np.empty(4)

    def target_at_tool(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        # Runs after mj_forward of the reset state (the session's on_reset hook).
        mujoco.mju_mat2Quat(tool_quat, d.site_xmat[arm.site_id])
        d.mocap_pos[mocap] = d.site_xpos[arm.site_id]
        d.mocap_quat[mocap] = tool_quat
        mujoco.mj_forward(m, d)

    spec = LabSpec(
        model=model,
        model_name="panda_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        on_reset=target_at_tool,
        target="target",
        sites=[TOOL],
        push={"body": "hand", "magnitude": 40.0, "direction": (0.0, 1.0, 0.0), "duration": 0.15},
        gain_param="pos_stiffness",
        plots=[_ERR_PLOT, PlotSpec("task force [N]", ["|F|"], _q_reader("force_N"))],
    )

    def follow_push_force(name: str, value: Any) -> None:
        if name == "push_force" and spec.push is not None:
            spec.push["magnitude"] = float(value)

    params.observe(follow_push_force)
    return spec


# ------------------------------------------------------------------- mink QP IK


@register("mink-ik", "QP IK with mink (joint and velocity limits) on position servos (S2.3, S2.12)")
def mink_ik_lab() -> LabSpec:
    """mink's ``solve_ik`` every 10 ms; its displacement becomes servo targets."""
    from labkit.controllers.mink_ik import MinkIK
    from labkit.controllers.qp_ik import FrameTask, PostureTask, installed_solvers

    model = models.load("panda_position_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
    solvers = [s for s in installed_solvers() if s in ("daqp", "osqp", "quadprog", "proxqp")]
    params = ParamSet(
        [
            float_param("gain", 0.5, 0.05, 1.0, doc="fraction of the pose error removed per solve"),
            float_param("posture_cost", 1e-2, 1e-4, 1.0, log=True, doc="posture task weight"),
            float_param("velocity_limit", 1.5, 0.1, 3.0, unit="rad/s", doc="per-joint |qdot|"),
            bool_param("joint_limits", True, doc="ConfigurationLimit rows"),
            choice_param("solver", solvers[0] if solvers else "daqp", solvers or ["daqp"]),
        ]
    )
    dt = 0.01
    period = {"dt": dt}  # the session's control period (labs.open may override it)

    def make(v: dict[str, Any]) -> MinkIK:
        return MinkIK(
            model,
            frame=FrameTask(site=TOOL, gain=v["gain"]),
            posture=PostureTask(cost=v["posture_cost"]),
            joint_limits=v["joint_limits"],
            velocity_limits=v["velocity_limit"],
            solver=v["solver"],
        )

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0, "active": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = cached.get().solve(d, d.mocap_pos[mocap], d.mocap_quat[mocap], period["dt"])
        out["active"] = float(len(res.active))
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_position_scene",
        params=params,
        policy=policy,
        control_dt=dt,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        target="target",
        sites=[TOOL],
        push=_side_push("hand"),
        plots=[_ERR_PLOT, PlotSpec("active limit rows", ["rows"], _q_reader("active"))],
        bind=lambda lab: period.update(dt=lab.session.control_rate.period),
    )


# ----------------------------------------------------------------------------- MPC


def _mpc_trace_hook(agent: Any, max_samples: int = 24) -> Callable:
    def hook(viewer: Any, snap: Any) -> None:
        if viewer.traces is None or not viewer.traces.visible:
            return
        last = agent.last  # one attribute read: the planner swaps it whole
        if last is None:
            return
        best, samples = last.best_trace, last.traces
        viewer.traces.update(best, None if samples is None else list(samples[:max_samples]))

    return hook


#: Planner settings the ``mpc`` lab puts on sliders, with their ranges. Each
#: maps 1:1 onto the setting of the same name in ``planner.settings``.
_PLANNER_SLIDERS: dict[str, dict[str, Any]] = {
    "n_samples": dict(low=4, high=1024, doc="rollouts per iteration"),
    "exploration": dict(
        low=0.01, high=1.0, log=True, doc="sampling noise std, fraction of half the ctrl range"
    ),
    "temperature": dict(
        low=1e-3, high=10.0, log=True, doc="MPPI's lambda: small = greedy, large = average"
    ),
    "knots": dict(low=2, high=16, doc="spline knots over the horizon"),
    "spline": dict(doc="interpolation between the knots"),
    "mu_init": dict(
        low=1e-6, high=1e3, log=True, doc="iLQG regularisation Quu + mu I (restarts mu here)"
    ),
    "line_search": dict(doc="iLQG: backtrack (1 rollout) or parallel (MJPC's batch)"),
}


def _setting_value(agent: Any, task: Any, key: str) -> Any:
    """What ``key`` is now: the current planner's value, else the task's or class default."""
    from labkit.mpc import planners

    current = agent.settings
    if key in current:
        return current[key]
    for name in planners.names():
        rec = task.settings.get(name, {})
        if rec.get(key) is not None:
            return rec[key]
    for name in planners.names():
        value = planners.PLANNERS[name].defaults.get(key)
        if value is not None:
            return value
    return None


def _planner_slider(agent: Any, task: Any, key: str) -> Param | None:
    """The :class:`Param` of one planner setting (``None`` when no planner has it)."""
    from labkit.mpc import planners
    from labkit.mpc.trajectory import SPLINES

    readers = [n for n in planners.names() if key in planners.PLANNERS[n].defaults]
    value = _setting_value(agent, task, key)
    if not readers or value is None:
        return None
    ignored = [n for n in planners.names() if n not in readers]
    opts = dict(_PLANNER_SLIDERS[key])
    doc = f"{opts.pop('doc')}; read by {', '.join(readers)}"
    if ignored:
        doc += f" (ignored by {', '.join(ignored)})"
    if key == "spline":
        return choice_param(key, value, SPLINES, doc=doc)
    if key == "line_search":
        return choice_param(key, value, planners.PLANNERS["ilqg"].LINE_SEARCHES, doc=doc)
    # A task may recommend a value outside the slider's usual range: widen the
    # range rather than show a value the planner does not use.
    low, high = opts.pop("low"), opts.pop("high")
    if isinstance(low, int):
        v = int(value)
        return int_param(key, v, min(low, v), max(high, v), doc=doc, **opts)
    v = float(value)
    if opts.get("log") and v <= 0:
        v = float(low)
    return float_param(key, v, min(low, v), max(high, v), doc=doc, **opts)


@register(
    "mpc",
    "MJPC-style MPC: pick --task and --planner; plan / action toggles, cost plots (S2.1, S2.8-9)",
    options=("task", "planner"),
)
def mpc_lab(task: str = "cartpole-swingup", planner: str = "ilqg") -> LabSpec:
    """A receding-horizon agent: ``plan`` in the slow period, ``action`` every step.

    Parameters (all reach the agent through the session's command buffer:
    applied in the simulation thread between steps, logged as events):

    ``planner``, ``plan``, ``action``, ``horizon``
        Planner choice, MJPC's Plan / Action toggles, horizon in seconds.
    ``n_samples``, ``exploration``, ``temperature``, ``knots``, ``spline``
        Sampling-planner settings (``temperature``: MPPI only; ``knots`` and
        ``spline`` also the gradient planner). Changing ``exploration`` under
        CEM restarts its adapted std.
    ``mu_init``, ``line_search``
        iLQG's regularisation (a change also restarts the current ``mu`` at
        that value) and line search.
    ``w_<term>``, ``p_<parameter>``
        Cost weights and scalar task parameters.

    A planner setting the current planner does not have is harmless: the
    value is kept (and logged) but the planner ignores it. Switching planner
    keeps the nominal plan and the horizon, gives the new planner its own
    (task-recommended) settings, and then moves the sliders to the values the
    new planner uses, each as a logged parameter change after the switch.
    """
    from labkit.mpc import Agent, planners, tasks

    t = tasks.make(task)  # unknown name -> UnknownNameError listing the tasks
    if planner not in planners.names():
        from labkit.errors import UnknownNameError

        raise UnknownNameError(
            f"unknown planner {planner!r}; planners are: {', '.join(planners.names())}"
        )
    agent = Agent(t, planner)
    model = t.model
    horizon = float(agent.settings.get("horizon", 1.0))
    decls = [
        choice_param("planner", planner, planners.names(), doc="switch keeps the nominal plan"),
        bool_param("plan", True, doc="run the planner (MJPC's Plan toggle)"),
        bool_param("action", True, doc="apply its controls (MJPC's Action toggle)"),
        float_param("horizon", horizon, 0.1, 3.0, unit="s"),
    ]
    sliders = [p for p in (_planner_slider(agent, t, k) for k in _PLANNER_SLIDERS) if p]
    decls.extend(sliders)
    setting_names = ("horizon", *(p.name for p in sliders))
    for term in t.terms:
        w = float(term.weight)
        decls.append(
            float_param(f"w_{term.name}", max(w, 1e-3), 1e-3, max(100.0, 10 * w), log=True)
        )
    # Scalar task parameters that no mocap body drives get a slider (MJPC's
    # residual parameters, e.g. the cart-pole's goal position).
    free = {
        n: float(np.asarray(v).ravel()[0])
        for n, v in t.parameters.items()
        if np.size(v) == 1 and n not in t.mocap
    }
    for n, v in free.items():
        span = 1.5 * max(1.0, abs(v))
        decls.append(float_param(f"p_{n}", v, v - span, v + span, doc="task parameter"))
    params = ParamSet(decls)
    zero = np.zeros(model.nu)
    if model.nu and model.actuator_ctrllimited.any():
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        zero = np.clip(zero, lo, hi)
    out: dict[str, float] = {"planner_ms": 0.0}
    for name in [*t.term_names, "total"]:
        out[f"cost_{name}"] = 0.0

    switched = threading.Event()  # the planner changed: move the sliders after it

    def on_param(name: str, value: Any) -> None:
        # Runs in the thread that applies the change (the simulation thread).
        if name == "planner":
            agent.set_planner(str(value))
            switched.set()
        elif name == "horizon":
            agent.set(horizon=float(value))
        elif name in setting_names:
            if name not in agent.settings:
                return  # not a setting of the current planner: harmless, ignored
            agent.set(**{name: value})
            current = agent.planner
            if name == "mu_init" and hasattr(current, "mu"):
                current.mu = float(value)  # restart iLQG's schedule at the new value
            elif name == "exploration" and getattr(current, "std", None) is not None:
                current.std = None  # CEM: restart its adapted std from exploration
        elif name.startswith("w_"):
            t.set_weight(name[2:], float(value))
        elif name.startswith("p_"):
            t.set_parameter(name[2:], np.array([float(value)]))

    params.observe(on_param)

    def slow(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if params["plan"]:
            stats = agent.plan(m, d)
            out["planner_ms"] = 1e3 * float(stats.times.get("total", 0.0))

    class Policy:
        def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
            return agent.action(m, d) if params["action"] else zero

        def reset(self) -> None:  # the session calls this after a reset
            agent.reset()

    def quantities(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        for k, v in t.cost(m, d).items():
            out[f"cost_{k}"] = float(v)
        return dict(out)

    def bind(lab: Any) -> None:
        session = lab.session
        if abs(session.slow_rate.period - agent.plan_period) > 1e-12 and lab.spec.slow_dt:
            agent.set(plan_period=session.slow_rate.period)  # labs.open(..., slow_dt=...)

        def sync_sliders(_snapshot: Any) -> None:
            # A snapshot is published after the commands of a turn are applied
            # and logged, so these changes are logged after the planner switch.
            if not switched.is_set():
                return
            switched.clear()
            current = agent.settings
            for key in setting_names:
                if key not in current or current[key] == params[key]:
                    continue
                try:
                    session.set_param(key, current[key])
                except InvalidInputError:
                    pass  # outside the slider's range: leave the slider where it is

        session.subscribe(sync_sliders)

    act_names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"u{i}"
        for i in range(min(model.nu, 8))
    ]
    return LabSpec(
        model=model,
        model_name=f"mpc:{t.name}",
        params=params,
        policy=Policy(),
        control_dt=None,
        slow=slow,
        slow_dt=agent.plan_period,
        quantities=quantities,
        keyframe=getattr(t, "start", None),
        # Drag the mocap body a task parameter follows (panda-reach's target,
        # the particle's goal); tasks without one get no gizmo.
        target=next((body for body, _ in t.mocap.values()), None),
        traces=True,
        plots=[
            PlotSpec(
                "cost",
                ["total", *t.term_names],
                _q_reader("cost_total", *[f"cost_{n}" for n in t.term_names]),
            ),
            PlotSpec("actions", act_names, lambda s: list(s.ctrl[: len(act_names)])),
            PlotSpec("planner [ms/iteration]", ["planner"], _q_reader("planner_ms")),
        ],
        frame_hooks=[_mpc_trace_hook(agent)],
        on_stop=agent.close,
        bind=bind,
        extra={"agent": agent, "task": t},
    )
