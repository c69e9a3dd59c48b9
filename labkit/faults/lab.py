"""The fault lab: a scenario, a controller with at most one fault, its episode and its check."""

from __future__ import annotations

import mujoco
import numpy as np

from labkit.errors import InvalidInputError
from labkit.faults.catalogue import (
    DURATION,
    FAULTS,
    FINGER_TIP,
    PLATE,
    PUSH_S,
    SITE,
    TARGET,
    Result,
    Scenario,
    check_name,
    names,
    scenario_rng,
)
from labkit.faults.controller import StageController, stage_parameters
from labkit.faults.evidence import Evidence
from labkit.i18n import t
from labkit.robot import Arm, site_pose
from labkit.sim import Session


def _home_site(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    mujoco.mj_forward(model, d)
    return site_pose(model, d, SITE)


def _scene(name: str, sc: Scenario, solref: tuple[float, float] | None) -> mujoco.MjModel:
    """The Panda scene with a plate under the stepped target (the episode's contact)."""
    from labkit.models import load, spec

    home, _ = _home_site(load(name))
    s = spec(name)
    goal = home + np.array(sc.step)
    top = goal[2] + sc.press - FINGER_TIP  # the fingertips reach the top at press above goal
    g = s.worldbody.add_geom()
    g.name = PLATE
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [0.12, 0.12, 0.01]
    g.pos = [goal[0], goal[1], top - 0.01]
    g.rgba = [0.55, 0.5, 0.45, 1.0]
    g.contype, g.conaffinity = 1, 0  # touches the arm (conaffinity 1), not the floor
    g.friction = [0.3, 0.005, 0.0001]
    if solref is not None:
        g.solref = list(solref)
        s.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE
    return s.compile()


class FaultLab(Evidence):
    """The correct controller with at most one fault, on a drawn scenario.

    Parameters
    ----------
    fault
        A name from :func:`names`, or ``"none"`` for the correct controller.
        (A hidden fault comes from :func:`mystery`.)
    seed
        Draws the scenario (and seeds the session).

    Raises
    ------
    UnknownNameError
        ``fault`` is not a fault name.
    InvalidInputError
        ``seed`` is not a non-negative integer.
    """

    def __init__(self, fault: str = "none", seed: int = 0) -> None:
        if fault is None:
            raise InvalidInputError(
                "FaultLab(fault) takes a fault's name; for a hidden fault use faults.mystery(seed)"
            )
        sc = Scenario.draw(scenario_rng(seed, 0))
        self._setup(check_name(fault), sc, int(seed))

    @classmethod
    def _with(cls, fault: str, scenario: Scenario, seed: int) -> FaultLab:
        lab = cls.__new__(cls)
        lab._setup(fault, scenario, seed)
        return lab

    def _setup(self, fault: str, sc: Scenario, seed: int) -> None:
        knobs = stage_parameters(fault)
        self.scenario = sc
        self.seed = seed
        self.attempts = 0
        self.solved_at: int | None = None
        self._own: Result | None = None
        self.model = _scene(knobs["model"], sc, knobs["solref"])
        self.arm = Arm(self.model, site=SITE)
        self.home_pos, self.home_quat = _home_site(self.model)
        self._mid = int(self.model.body_mocapid[self.model.body(TARGET).id])
        self._plate = self.model.geom(PLATE).id
        self._policy = StageController(self.model, self.arm, sc, knobs)
        self._control_dt = knobs["control_dt"]
        self.session = self._new_session()

    def _new_session(self) -> Session:
        """A fresh session (and log) on the lab's model and controller."""
        self._policy.reset()
        return Session(
            self.model,
            policy=self._policy,
            control_dt=self._control_dt,
            slow=self._move_target,
            slow_dt=0.01,
            log=True,
            lab="faults",
            seed=self.seed,
            on_reset=self._target_home,
        )

    def __repr__(self) -> str:
        return f"FaultLab(seed={self.seed}, {self.scenario.describe()})"

    def __reduce__(self):
        raise TypeError(
            "a FaultLab cannot be pickled; save result.log (log.save(path)) to keep the evidence"
        )

    # ------------------------------------------------------------------
    # the scenario
    def _target_home(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.mocap_pos[self._mid] = self.home_pos
        data.mocap_quat[self._mid] = self.home_quat

    def _move_target(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data.time >= self.scenario.t_step:  # the step target (chain 3's first disturbance)
            data.mocap_pos[self._mid] = self.home_pos + np.array(self.scenario.step)

    def run(self, duration: float | None = None) -> Result:
        """Run one episode from the home keyframe and return its evidence.

        Parameters
        ----------
        duration
            Seconds of sim time (default :data:`DURATION`; at least 0.3 s past
            the push's end so the push and its aftermath are in it).
        """
        sc = self.scenario
        duration = DURATION if duration is None else float(duration)
        least = round(sc.t_push + PUSH_S + 0.3, 2)
        if not np.isfinite(duration) or duration < least:
            raise InvalidInputError(
                f"duration must be at least {least} s so the episode holds the push and "
                f"its aftermath, got {duration}"
            )
        self.session.stop()
        s = self.session = self._new_session()  # every episode has a log of its own
        s.reset("home")
        s.run_for(sc.t_push)
        s.push("hand", np.array(sc.push), duration=PUSH_S)
        s.run_for(duration - sc.t_push)
        log = s.episode()
        trace = {k: np.array(v) for k, v in self._policy.trace.items()}
        return Result(log, trace, self.metrics(log))

    def reference(self, duration: float | None = None) -> Result:
        """The correct controller on this lab's scenario: what "working" looks like here."""
        return FaultLab._with("none", self.scenario, self.seed).run(duration)

    @staticmethod
    def _same(a: Result, b: Result) -> bool:
        """Whether two episodes left the same evidence, bit for bit."""
        fields = ("qpos", "qvel", "ctrl", "xfrc_applied", "mocap_pos")
        same_log = all(np.array_equal(getattr(a.log, f), getattr(b.log, f)) for f in fields)
        same_trace = all(
            np.array_equal(a.trace[k], b.trace[k]) for k in ("tool_pos", "tau", "error")
        )
        return same_log and same_trace

    def check(self, name: str) -> bool:
        """Tell whether ``name`` is this lab's fault; count the attempt; print a verdict.

        The verdict comes from evidence, not from a stored answer: the named
        fault is run on this lab's scenario and its episode compared with this
        lab's, bit for bit.

        Raises
        ------
        UnknownNameError
            ``name`` is not a fault name (nothing is counted as an attempt).
        """
        check_name(name)
        self.attempts += 1
        candidate = FaultLab._with(name, self.scenario, self.seed)
        if self._own is None:  # this lab's own episode, the evidence the verdict compares
            self._own = self.run()
        right = candidate.model.nu == self.model.nu and self._same(self._own, candidate.run())
        if right:
            if self.solved_at is None:
                self.solved_at = self.attempts
            f = FAULTS.get(name)
            where = (
                t("chain {chain}, stage '{stage}'", chain=f.chain, stage=f.stage)
                if f
                else t("no fault")
            )
            print(
                t(
                    "Right: {name} ({where}), on attempt {n}.",
                    name=name,
                    where=where,
                    n=self.attempts,
                )
            )
        else:
            print(
                t(
                    "Not {name} (attempt {n}): walk the chain again (which stage's evidence is "
                    "wrong first?).",
                    name=name,
                    n=self.attempts,
                )
            )
        return right

    def stop(self) -> None:
        """Stop the session (frees nothing else: the lab has no server)."""
        self.session.stop()


def mystery(seed: int) -> FaultLab:
    """A lab with a hidden fault: the fault and the scenario are both drawn from ``seed``.

    One name in ``["none", *names()]`` is drawn, each equally likely, so the
    correct controller can be the answer too.
    """
    sc, fault = draw_mystery(seed)
    return FaultLab._with(fault, sc, int(seed))


def draw_mystery(seed: int) -> tuple[Scenario, str]:
    """The scenario and the fault of ``mystery(seed)`` (the grader's answer key)."""
    rng = scenario_rng(seed, 1)
    sc = Scenario.draw(rng)
    pool = ["none", *names()]
    return sc, pool[int(rng.integers(len(pool)))]
