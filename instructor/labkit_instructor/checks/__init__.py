"""The hidden half of each split exercise: ``labkit_instructor.checks.exNN``.

Each module imports its exercise's public half and adds, with
``@EX.draw(probe)``, ``@EX.judge("part")`` and ``EX.rubric("qN", text)``,
what only the grader may know.
"""
