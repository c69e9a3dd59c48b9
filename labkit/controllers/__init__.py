"""Controllers: pure functions of (arm, data, target, params) -> command + diagnostics.

Every controller reads ``data`` (after ``mj_forward`` / ``mj_step``), never
calls ``mj_step`` and never writes ``data`` (docs/architecture.md, rule 1). Each returns a
result dataclass whose ``command`` (one value per arm joint) and ``kind``
(:class:`labkit.robot.Command`) go straight into
``arm.apply(data, res.command, res.kind)`` on the simulation thread.

The shared pieces have their own public modules: :mod:`~labkit.controllers.task_space`
(task error, task-space inertia Λ, dynamically consistent nullspace, J̇q̇),
:mod:`~labkit.controllers.joint_space` (the gain check, torque limits, posture
target), :mod:`~labkit.controllers.dls` (damped least squares), and for QP IK
:mod:`~labkit.controllers.qp_tasks`,
:mod:`~labkit.controllers.qp_limits` and :mod:`~labkit.controllers.qp_solver`
(:class:`QPIK` strings them together; where mink is taught, notebooks call mink itself).
The site Jacobian (``rows``, ``full``) and the joint-velocity integrator are
:meth:`labkit.robot.Arm.jacobian` and :meth:`labkit.robot.Arm.integrated`, the
mocap lookup :func:`labkit.robot.mocap_id`. SE(3)/SO(3) maths is in
:mod:`labkit.spatial`. Standing control of a floating base (the quadruped) is in
:mod:`~labkit.controllers.stance`.
"""

from labkit.controllers.diffik import (
    MJCTRL_KN,
    DiffIKParams,
    DiffIKResult,
    diffik,
)
from labkit.controllers.dls import (
    DLSInfo,
    adaptive_damping,
    damped_pinv,
    damped_pinv_left,
    damped_pinv_right,
    dls_velocity,
    nullspace_projector,
)
from labkit.controllers.impedance import ImpedanceParams, ImpedanceResult, cartesian_impedance
from labkit.controllers.iterative_ik import (
    IKHistory,
    IKParams,
    IKResult,
    solve_ik,
)
from labkit.controllers.opspace import (
    MJCTRL_KP_NULL,
    OSCParams,
    OSCResult,
    opspace,
    repulsion_torque,
)
from labkit.controllers.pd import PDParams, PDResult, joint_pd
from labkit.controllers.qp_ik import QPIK, QPIKResult
from labkit.controllers.qp_limits import CollisionPair
from labkit.controllers.qp_solver import installed_solvers
from labkit.controllers.qp_tasks import FrameTask, PostureTask
from labkit.controllers.stance import (
    QUADRUPED_FEET,
    Legs,
    StanceParams,
    StanceResult,
    base_wrench,
    stance_control,
)
from labkit.controllers.task_space import (
    TaskInertia,
    dynamic_nullspace,
    jac_dot_qdot,
    task_space_inertia,
)

#: Every controller parameter class declared with :mod:`labkit.params.declared`
#: (docs/parameters.md is generated from these, and the tests read them).
DECLARED_PARAMS = (PDParams, ImpedanceParams, DiffIKParams, OSCParams, StanceParams)

__all__ = [
    "DECLARED_PARAMS",
    "QUADRUPED_FEET",
    "Legs",
    "StanceParams",
    "StanceResult",
    "base_wrench",
    "stance_control",
    "QPIK",
    "CollisionPair",
    "FrameTask",
    "PostureTask",
    "QPIKResult",
    "installed_solvers",
    "IKHistory",
    "IKParams",
    "IKResult",
    "ImpedanceParams",
    "ImpedanceResult",
    "PDParams",
    "PDResult",
    "cartesian_impedance",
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
]
