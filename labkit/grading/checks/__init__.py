"""The checks of each exercise, one module per exercise: ``labkit.grading.checks.exNN``.

Each module builds one :class:`labkit.grading.Exercise` and registers its
probes, checks and written questions when imported;
:func:`labkit.grading.get_exercise` imports it on demand.
"""
