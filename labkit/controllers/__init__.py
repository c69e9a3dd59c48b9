"""Controllers: pure functions of (arm, data, target, params) -> command + diagnostics.

Every controller reads ``data`` (after ``mj_forward`` / ``mj_step``), never
calls ``mj_step`` and never writes ``data`` (DESIGN rule 1). Each returns a
result dataclass whose ``command`` (one value per arm joint) and ``kind``
(:class:`labkit.robot.Command`) go straight into
``arm.apply(data, res.command, res.kind)`` on the simulation thread.

API summary
-----------
Joint PD (``pd``)
    ``joint_pd(arm, data, q_des, params=PDParams(), *, qd_des=None, tau_ff=None) -> PDResult``
Cartesian impedance (``impedance``)
    ``cartesian_impedance(arm, data, target_pos, target_quat=None,
    params=ImpedanceParams(), *, target_vel=None) -> ImpedanceResult``
Differential IK (``diffik``)
    ``diffik(arm, data, target_pos, target_quat=None, params=DiffIKParams()) -> DiffIKResult``
    (position targets by default; ``DiffIKParams(output="velocity")`` for q̇);
    ``DiffIKParams.mjctrl_diffik()`` / ``.mjctrl_nullspace()`` presets;
    linear algebra: ``damped_pinv``, ``damped_pinv_left``, ``damped_pinv_right``,
    ``nullspace_projector``, ``adaptive_damping``, ``dls_velocity(J, twist, ...)``;
    ``velocity_to_position_targets(arm, data, qdot, dt)``.
Iterative IK (``iterative_ik``)
    ``solve_ik(arm, data, target_pos, target_quat=None, method="lm",
    params=IKParams(), *, q0=None) -> IKResult`` with ``method`` in ``"gradient"``,
    ``"gauss_newton"``, ``"lm"``; ``IKResult.history`` holds per-iteration
    error norm, step norm, λ, largest step and acceptance; shortcuts
    ``ik_gradient``, ``ik_gauss_newton``, ``ik_levenberg_marquardt``.
Operational-space control (``opspace``)
    ``opspace(arm, data, target_pos, target_quat=None, params=OSCParams(), *,
    target_vel=None, target_acc=None, null_torque=None) -> OSCResult``
    (``form="bias"`` mjctrl, ``form="full"`` with task-space bias and J̇q̇);
    ``task_space_inertia``, ``dynamic_nullspace``, ``jac_dot_qdot``;
    ``repulsion_torque(arm, data, site, obstacle_pos, influence=0.3, gain=10)``
    for the elbow-avoidance exercise (pass it as ``null_torque``).
QP IK (``qp_ik``: labkit's own QP, mink's formulation; ``mink_ik``: through mink)
    ``QPIK(model, frame=FrameTask(...), posture=PostureTask(...), velocity_limits=...,
    joint_ranges=..., collision_pairs=[CollisionPair(...)], solver="daqp")``,
    ``MinkIK(...)`` with the same arguments; ``.solve(data, target_pos,
    target_quat, dt) -> QPIKResult`` (velocity, active constraints by name,
    QP sizes); one-shot ``qp_ik(...)`` / ``mink_ik(...)``; ``installed_solvers()``.
Standing control of a floating base (``stance``)
    ``Legs(model, feet=QUADRUPED_FEET)``; ``stance_control(legs, data, q_des,
    params=StanceParams()) -> StanceResult``: joint PD with gravity
    compensation through the feet (``h_l - J_l^T f``) and an optional trunk
    height / attitude layer (``base_wrench``).
"""

from labkit.controllers.diffik import (
    MJCTRL_KN,
    DiffIKParams,
    DiffIKResult,
    DLSInfo,
    adaptive_damping,
    damped_pinv,
    damped_pinv_left,
    damped_pinv_right,
    diffik,
    dls_velocity,
    nullspace_projector,
    velocity_to_position_targets,
)
from labkit.controllers.impedance import ImpedanceParams, ImpedanceResult, cartesian_impedance
from labkit.controllers.iterative_ik import (
    IKHistory,
    IKParams,
    IKResult,
    ik_gauss_newton,
    ik_gradient,
    ik_levenberg_marquardt,
    solve_ik,
)
from labkit.controllers.mink_ik import MinkIK, mink_ik
from labkit.controllers.opspace import (
    MJCTRL_KP_NULL,
    OSCParams,
    OSCResult,
    TaskInertia,
    dynamic_nullspace,
    jac_dot_qdot,
    opspace,
    repulsion_torque,
    task_space_inertia,
)
from labkit.controllers.pd import PDParams, PDResult, joint_pd
from labkit.controllers.qp_ik import (
    QPIK,
    CollisionPair,
    FrameTask,
    PostureTask,
    QPIKResult,
    installed_solvers,
    qp_ik,
)
from labkit.controllers.stance import (
    QUADRUPED_FEET,
    Legs,
    StanceParams,
    StanceResult,
    base_wrench,
    stance_control,
)

__all__ = [
    "QUADRUPED_FEET",
    "Legs",
    "StanceParams",
    "StanceResult",
    "base_wrench",
    "stance_control",
    "QPIK",
    "CollisionPair",
    "FrameTask",
    "MinkIK",
    "PostureTask",
    "QPIKResult",
    "installed_solvers",
    "mink_ik",
    "qp_ik",
    "IKHistory",
    "IKParams",
    "IKResult",
    "ImpedanceParams",
    "ImpedanceResult",
    "PDParams",
    "PDResult",
    "cartesian_impedance",
    "ik_gauss_newton",
    "ik_gradient",
    "ik_levenberg_marquardt",
    "joint_pd",
    "solve_ik",
    "MJCTRL_KN",
    "MJCTRL_KP_NULL",
    "DLSInfo",
    "DiffIKParams",
    "DiffIKResult",
    "OSCParams",
    "OSCResult",
    "TaskInertia",
    "adaptive_damping",
    "damped_pinv",
    "damped_pinv_left",
    "damped_pinv_right",
    "diffik",
    "dls_velocity",
    "dynamic_nullspace",
    "jac_dot_qdot",
    "nullspace_projector",
    "opspace",
    "repulsion_torque",
    "task_space_inertia",
    "velocity_to_position_targets",
]
