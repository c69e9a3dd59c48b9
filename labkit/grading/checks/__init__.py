"""Hidden checks, one module per exercise: ``labkit.grading.checks.exNN``.

Each module registers its checks with :func:`labkit.grading.register` when
imported; :func:`labkit.grading.checks_for` imports it on demand.
"""
