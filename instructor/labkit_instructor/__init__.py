"""labkit's instructor part: what the grader knows and the student's package never holds.

* :mod:`labkit_instructor.checks`: the hidden half of each split exercise
  (``checks/exNN.py``): drawers of hidden inputs, judges with their
  references, rubrics. Each module adds them to the :class:`labkit.grading.Exercise`
  that the public half (``labkit.grading.checks.exNN``) built;
  :func:`labkit.grading.get_exercise` imports it when this package is installed.
* :mod:`labkit_instructor.expected`: the public inputs and the worked
  solution's results on them, which ``python -m labkit.grading generate``
  stores with each exercise for the students' self-checks.

A graded kernel never sees this package (the sandbox binds only the
``labkit`` package and its models).
"""

__version__ = "0.1.0"
