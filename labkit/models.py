"""The course's models: built-in MJCF files and Menagerie robots.

``load(name)`` is the one way labkit code gets an ``MjModel``:

* a built-in name (see :func:`names`) compiles a file from the ``models/``
  folder that ships inside the package;
* ``menagerie:<robot>[/<entry>]`` compiles a MuJoCo Menagerie robot through
  the ``mujoco_menagerie`` package, which honours ``MENAGERIE_ROOT``.

Gravity compensation is applied to the *spec* before compiling. Setting
``model.body_gravcomp`` on an already compiled model does nothing when the
model was compiled without it (``model.ngravcomp`` stays 0), a trap the
chapter falls into (docs/architecture.md, section 7).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco

from labkit.errors import ModelError, UnknownNameError

MENAGERIE_PREFIX = "menagerie:"


def models_dir() -> Path:
    """Return the folder holding the built-in MJCF files.

    A wheel carries them as ``labkit/_models``; an editable install reads the
    repository's ``models/`` folder directly.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "_models", here.parent / "models"):
        if candidate.is_dir():
            return candidate
    raise ModelError(
        f"labkit's model folder is missing (looked in {here / '_models'} and "
        f"{here.parent / 'models'}); reinstall labkit with `pip install .`"
    )


@dataclass(frozen=True)
class BuiltinModel:
    """A built-in model: its file and whether the arm wants gravity compensation."""

    file: str
    doc: str
    gravcomp: bool = False


#: Every built-in model, by the name ``load`` takes.
BUILTIN: dict[str, BuiltinModel] = {
    "cartpole": BuiltinModel("cartpole.xml", "cart-pole, MJPC conventions (theta = 0 upright)"),
    "acrobot": BuiltinModel("acrobot.xml", "two-link acrobot, elbow driven"),
    "particle": BuiltinModel("particle.xml", "planar point mass with a mocap goal"),
    # Torque Panda: no gravcomp, its controllers add qfrc_bias themselves (mjctrl's
    # opspace does); compensating twice would push the arm up.
    "panda": BuiltinModel("panda.xml", "Franka Panda (primitive geoms), 7 torque motors"),
    "panda_scene": BuiltinModel(
        "panda_scene.xml", "torque Panda on a floor with mocap `target` and `obstacle`"
    ),
    # Position servos sag under gravity (steady error q = g(q) / kp); compensate it.
    "panda_position": BuiltinModel(
        "panda_position.xml", "Franka Panda, 7 position servos (Menagerie gains)", gravcomp=True
    ),
    "panda_position_scene": BuiltinModel(
        "panda_position_scene.xml",
        "position-servo Panda on a floor with mocap `target` and `obstacle`",
        gravcomp=True,
    ),
    # Free-floating base: no gravcomp (the standing controller balances gravity
    # through the feet; gravcomp would hold the trunk up by magic).
    "quadruped": BuiltinModel(
        "quadruped.xml", "12-joint quadruped from Unitree Go2 figures, 12 torque motors, no floor"
    ),
    "quadruped_scene": BuiltinModel(
        "quadruped_scene.xml", "the quadruped standing on a floor (keyframe `home`)"
    ),
}


def names() -> list[str]:
    """Return the built-in model names, sorted."""
    return sorted(BUILTIN)


def path(name: str) -> Path:
    """Return the MJCF file of a built-in model."""
    return models_dir() / _builtin(name).file


def spec(name: str, *, gravcomp: bool | None = None) -> mujoco.MjSpec:
    """Parse a model into an editable ``MjSpec``.

    Parameters
    ----------
    name
        A built-in name or ``menagerie:<robot>[/<entry>]``.
    gravcomp
        Apply full gravity compensation to every body (``gravcomp = 1``).
        ``None`` uses the built-in model's own choice (off for Menagerie).
    """
    if isinstance(name, str) and name.startswith(MENAGERIE_PREFIX):
        s = _menagerie_spec(name[len(MENAGERIE_PREFIX) :])
        want = bool(gravcomp)
    else:
        entry = _builtin(name)
        file = models_dir() / entry.file
        try:
            s = mujoco.MjSpec.from_file(str(file))
        except Exception as exc:  # mujoco raises ValueError with the parser message
            raise ModelError(f"could not parse {file}: {exc}") from exc
        want = entry.gravcomp if gravcomp is None else bool(gravcomp)
    if want:
        for body in s.bodies:
            if body.name != "world" and not body.mocap:
                body.gravcomp = 1.0
    return s


def load(name: str, *, gravcomp: bool | None = None) -> mujoco.MjModel:
    """Compile a model by name and validate it.

    Parameters
    ----------
    name
        A built-in name (see :func:`names`) or ``menagerie:<robot>[/<entry>]``,
        e.g. ``menagerie:franka_emika_panda`` or
        ``menagerie:kuka_iiwa_14/iiwa14``.
    gravcomp
        See :func:`spec`.

    Returns
    -------
    mujoco.MjModel
        The compiled model.

    Raises
    ------
    UnknownNameError
        The name is not a built-in model or Menagerie robot; the message lists
        the valid names.
    ModelError
        The file does not parse or compile.
    """
    s = spec(name, gravcomp=gravcomp)
    try:
        model = s.compile()
    except Exception as exc:
        raise ModelError(f"model {name!r} failed to compile: {exc}") from exc
    _validate(name, model)
    return model


def _builtin(name: str) -> BuiltinModel:
    if not isinstance(name, str) or name not in BUILTIN:
        valid = ", ".join(names())
        raise UnknownNameError(
            f"unknown model {name!r}; built-in models are: {valid}; "
            f"Menagerie robots load as '{MENAGERIE_PREFIX}<robot>[/<entry>]'"
        )
    return BUILTIN[name]


def _menagerie_spec(ref: str) -> mujoco.MjSpec:
    import mujoco_menagerie as mm

    robot, _, entry = ref.partition("/")
    try:
        info = mm.get(robot)
    except mm.UnknownRobotError as exc:
        raise UnknownNameError(
            f"unknown Menagerie robot {robot!r}; see mujoco_menagerie.names() "
            f"(for example 'franka_emika_panda', 'kuka_iiwa_14')"
        ) from exc
    try:
        return info.spec(entry or None)
    except mm.UnknownEntryPointError as exc:
        raise UnknownNameError(
            f"Menagerie robot {robot!r} has no entry {entry!r}; "
            f"its entries are: {', '.join(info.entry_names)}"
        ) from exc
    except mm.MenagerieError as exc:
        root = os.environ.get("MENAGERIE_ROOT")
        hint = (
            f"MENAGERIE_ROOT={root} does not hold {robot!r}"
            if root
            else "set MENAGERIE_ROOT to a folder holding Menagerie robots"
        )
        raise ModelError(f"could not load Menagerie robot {robot!r}: {exc} ({hint})") from exc


def _validate(name: str, model: mujoco.MjModel) -> None:
    if model.opt.timestep <= 0:
        raise ModelError(f"model {name!r} has a non-positive timestep {model.opt.timestep}")
