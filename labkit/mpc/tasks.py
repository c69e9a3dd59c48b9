"""Built-in tasks, by name: ``make("cartpole-swingup")``.

* ``cartpole-balance`` (cartpole, from upright): vertical cos(theta) - 1
  (smooth-abs p=0.01, w=10), centred x - goal (smooth-abs p=0.1, w=10),
  velocity theta-dot (quadratic, w=0.1), control (quadratic, w=0.1), 1 s;
* ``cartpole-swingup``: the same terms plus ``swing`` (wrapped angle,
  quadratic, w=1: gives local methods a slope at hanging), from hanging;
* ``acrobot-swingup`` (from hanging, MJPC's task): goal - tip in z and x
  (quadratic, w=50), joint velocity (quadratic, w=1), control (quadratic,
  w=0.05), 2 s, Euler;
* ``particle``: position to the mocap goal, velocity, control (all quadratic:
  a convex task);
* ``panda-reach``: hand site to the mocap ``target``, joint velocity,
  posture, torque.

Residuals are vectorised NumPy over rollout states; positions of sites come
from ``framepos`` sensors that the task adds to the model through ``MjSpec``
(so ``mujoco.rollout`` returns them and ``mjd_transitionFD`` differentiates
them). Each task names a ``trace`` sensor whose path the GUI draws.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from labkit import models
from labkit.errors import UnknownNameError
from labkit.mpc.task import ResidualTerm, Task


def _compile(model_name: str, sensors: dict[str, str], **spec_kw) -> mujoco.MjModel:
    """Load a model's spec, add one ``framepos`` sensor per ``{sensor: site}``, compile."""
    s = models.spec(model_name, **spec_kw)
    for sensor, site in sensors.items():
        s.add_sensor(
            name=sensor,
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site,
        )
    return s.compile()


def _cartpole_terms() -> list[ResidualTerm]:
    # MJPC's cartpole task: theta = 0 is upright.
    return [
        ResidualTerm(
            "vertical", lambda s, p: np.cos(s.qpos[..., 1]) - 1.0, "smooth_abs", 10.0, 0.01
        ),
        ResidualTerm(
            "centred", lambda s, p: s.qpos[..., 0] - p["goal"][0], "smooth_abs", 10.0, 0.1
        ),
        ResidualTerm("velocity", lambda s, p: s.qvel[..., 1], "quadratic", 0.1),
        ResidualTerm("control", lambda s, p: s.ctrl[..., 0], "quadratic", 0.1, uses_ctrl=True),
    ]


def cartpole_balance() -> Task:
    """Keep the pole upright over the cart at the goal.

    MJPC's shipped start (keyframe ``home``, qpos (1, 0)) is upright too, but
    with the cart 1 m off the goal; here the cart starts at the goal (move
    ``goal`` for MJPC's start). Differences: ``docs/decisions.md``, D-mpc2.
    """
    return Task(
        name="cartpole-balance",
        model=_compile("cartpole", {"trace": "tip"}),
        terms=_cartpole_terms(),
        parameters={"goal": [0.0]},
        horizon=1.0,
        start="upright",
        trace="trace",
        doc="cart-pole balance from upright (MJPC's cartpole terms and weights)",
    )


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(angle), np.cos(angle))


def cartpole_swingup() -> Task:
    """Swing the pole up from hanging and balance it.

    MJPC's four terms plus ``swing``: the wrapped angle, quadratic, weight 1.
    Why: ``cos(theta) - 1`` has zero slope at hanging (``sin(pi) = 0``), so
    near the start every local method (iLQG, gradient) sees a flat cost and
    stays put; the wrapped angle has slope there and a kink at ``pi`` that
    pushes the pole off the bottom. Setting its weight to 0 recovers the
    balance task's cost exactly.
    """
    task = cartpole_balance()
    task.name = "cartpole-swingup"
    task.start = "hanging"
    task.terms.append(ResidualTerm("swing", lambda s, p: _wrap(s.qpos[..., 1]), "quadratic", 1.0))
    task.doc = "cart-pole swing-up from hanging, then balance"
    # Tuned so that each planner swings up and holds within 0.1 rad by 5 s (tests).
    sampling = {"n_samples": 32, "exploration": 0.2, "knots": 4, "spline": "cubic"}
    task.settings = {
        "sampling": sampling,
        "mppi": {**sampling, "temperature": 0.05},
        "cem": {**sampling, "exploration": 0.4},
    }
    return task


def _acrobot_model() -> mujoco.MjModel:
    """The acrobot with a ``tip_pos`` sensor, compiled with MJPC's Euler integrator.

    ``models/acrobot.xml`` keeps RK4 (the session tests need one RK4 model);
    MJPC's acrobot uses MuJoCo's default Euler, which is also what
    ``mjd_transitionFD`` supports, so the task switches it in the spec.
    """
    s = models.spec("acrobot")
    s.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    s.add_sensor(
        name="tip_pos",
        type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="tip",
    )
    return s.compile()


def acrobot_swingup() -> Task:
    """Swing the acrobot's tip up to the target above the shoulder and hold it there.

    MJPC's acrobot task (``mjpc/tasks/acrobot``): residuals goal - tip in z
    and x (quadratic, weight 50), joint velocities (quadratic, 1) and the
    elbow control (quadratic, 0.05); horizon 2 s; start hanging
    (``qpos = (3.142, 0)``); Euler integrator at 0.01 s. The goal is the
    mocap body ``target`` at (0, 0, 4), i.e. both links upright.

    Recommended settings: iLQG (the planner that also *holds* the unstable
    top, thanks to its feedback gains) and MJPC's sampling settings (10
    spline points, exploration 0.05).
    """
    model = _acrobot_model()
    tip = slice(0, 3)

    def distance(s, p):
        goal, pos = p["target"], s.sensor[..., tip]
        return np.stack([goal[2] - pos[..., 2], goal[0] - pos[..., 0]], axis=-1)

    task = Task(
        name="acrobot-swingup",
        model=model,
        terms=[
            ResidualTerm("distance", distance, "quadratic", 50.0, dim=2),
            ResidualTerm("velocity", lambda s, p: s.qvel, "quadratic", 1.0, dim=2),
            ResidualTerm("control", lambda s, p: s.ctrl[..., 0], "quadratic", 0.05, uses_ctrl=True),
        ],
        parameters={"target": [0.0, 0.0, 4.0]},
        horizon=2.0,
        start="hanging",
        mocap={"target": ("target", (0, 1, 2))},
        trace="tip_pos",
        doc="acrobot swing-up from hanging: tip to the target above the shoulder (MJPC)",
        settings={
            "sampling": {"knots": 10, "exploration": 0.05},
            "mppi": {"knots": 10, "exploration": 0.05},
            "cem": {"knots": 10, "exploration": 0.05},
            "gradient": {"knots": 10},
        },
    )
    return task


def particle() -> Task:
    """Drive the point mass to the mocap goal (quadratic terms: a convex task)."""
    return Task(
        name="particle",
        model=_compile("particle", {"trace": "tip"}),
        terms=[
            ResidualTerm(
                "position", lambda s, p: s.qpos[..., :2] - p["goal"], "quadratic", 5.0, dim=2
            ),
            ResidualTerm("velocity", lambda s, p: s.qvel[..., :2], "quadratic", 0.1, dim=2),
            ResidualTerm(
                "control", lambda s, p: s.ctrl[..., :2], "quadratic", 0.1, dim=2, uses_ctrl=True
            ),
        ],
        parameters={"goal": [0.2, 0.1]},
        horizon=1.0,
        start="home",
        mocap={"goal": ("goal", (0, 1))},
        trace="trace",
        doc="point mass reaching the mocap goal",
    )


def _panda_site(model: mujoco.MjModel) -> str:
    for name in ("attachment_site", "ee", "ee_site", "tcp", "grip_site", "end_effector"):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) >= 0:
            return name
    if model.nsite == 0:
        raise UnknownNameError("the panda model has no site to reach with")
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite - 1)


def panda_reach() -> Task:
    """Torque-controlled Panda bringing its hand site to the mocap ``target``.

    The model is the built-in ``panda_scene`` compiled with gravity
    compensation (``body.gravcomp = 1`` set in the spec before compiling).
    """
    name = next((n for n in ("panda-scene", "panda_scene", "panda") if n in models.BUILTIN), None)
    if name is None:
        raise UnknownNameError(
            "task 'panda-reach' needs the built-in 'panda' model, which this labkit lacks"
        )
    base = models.load(name)
    site = _panda_site(base)
    # Gravity compensation in the spec (the task's model is what the session
    # simulates): torques then mean "extra torque", and u = 0 holds the arm still,
    # which is the natural mean for sampling planners.
    model = _compile(name, {"hand_pos": site}, gravcomp=True)
    target_body = "target"
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, target_body) < 0:
        raise UnknownNameError(f"model {name!r} has no mocap body 'target'")
    arm = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE][:7]
    qadr = np.array([model.jnt_qposadr[j] for j in arm])
    dadr = np.array([model.jnt_dofadr[j] for j in arm])
    home = model.key_qpos[0][qadr].copy() if model.nkey else np.zeros(len(arm))
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, target_body)
    target0 = model.body_pos[bid].copy()
    ctrl_scale = np.maximum(np.abs(model.actuator_ctrlrange).max(axis=1), 1.0)
    start = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, 0) if model.nkey else None
    hand = slice(0, 3)
    return Task(
        name="panda-reach",
        model=model,
        terms=[
            ResidualTerm(
                "reach",
                lambda s, p: s.sensor[..., hand] - p["target"],
                "smooth_abs",
                10.0,
                0.05,
                dim=3,
            ),
            ResidualTerm(
                "velocity", lambda s, p: s.qvel[..., dadr], "quadratic", 0.05, dim=len(arm)
            ),
            ResidualTerm(
                "posture", lambda s, p: s.qpos[..., qadr] - home, "quadratic", 0.1, dim=len(arm)
            ),
            ResidualTerm(
                "control",
                lambda s, p: s.ctrl / ctrl_scale,
                "quadratic",
                0.01,
                dim=model.nu,
                uses_ctrl=True,
            ),
        ],
        parameters={"target": target0},
        horizon=0.3,
        start=start,
        mocap={"target": (target_body, (0, 1, 2))},
        trace="hand_pos",
        doc="torque Panda (gravity compensated) reaching the mocap target",
        settings={"sampling": {"n_samples": 16, "knots": 4}, "mppi": {"n_samples": 16, "knots": 4}},
    )


#: Built-in task constructors, by name.
TASKS: dict[str, Callable[[], Task]] = {
    "cartpole-balance": cartpole_balance,
    "cartpole-swingup": cartpole_swingup,
    "acrobot-swingup": acrobot_swingup,
    "particle": particle,
    "panda-reach": panda_reach,
}


def names() -> list[str]:
    """Built-in task names, sorted."""
    return sorted(TASKS)


def make(name: str) -> Task:
    """Build a fresh built-in task (each call compiles its own model).

    Raises
    ------
    UnknownNameError
        If no task has that name; the message lists them.
    """
    if name not in TASKS:
        raise UnknownNameError(f"unknown task {name!r}; built-in tasks are: {', '.join(names())}")
    return TASKS[name]()
