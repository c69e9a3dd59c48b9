"""labkit: the lab kit of the course *S02 MuJoCo interactive control*.

The package holds everything the course notebooks run: models, the robot
layer, controllers, MPC planners, the interactive session and viewer,
logging and replay, metrics and grading.
"""

__version__ = "0.1.0"

from labkit.errors import LabkitError  # noqa: E402

__all__ = ["LabkitError", "__version__"]
