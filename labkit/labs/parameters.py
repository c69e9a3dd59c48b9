"""docs/parameters.md: every controller's and planner's declared parameters, one table each.

Run ``python -m labkit.labs.parameters > docs/parameters.md`` after changing
a declaration; ``tests/test_architecture.py`` fails while the page and the
code disagree.
"""

from __future__ import annotations

from labkit.controllers import DECLARED_PARAMS
from labkit.mpc import planners
from labkit.mpc.planners.tunable import markdown_table as settings_table
from labkit.params.declared import markdown_table

HEADER = """# Parameters

Generated from the declarations: `python -m labkit.labs.parameters > docs/parameters.md`
(`tests/test_architecture.py` fails while this page and the code disagree).

A lab's slider has the field's name, the *slider* range and the doc below, and
its value reaches the law unchanged (docs/architecture.md, rule 8); *accepted*
is what the law or planner takes from code."""


def parameters_page() -> str:
    """The page: one table per ``*Params`` class, then one per planner."""
    out = [HEADER, "", "## Controllers"]
    for cls in DECLARED_PARAMS:
        first = (cls.__doc__ or "").strip().splitlines()[0]
        out += ["", f"### `{cls.__module__}.{cls.__name__}`", "", first, "", markdown_table(cls)]
    out += ["", "## Planners"]
    for name in planners.names():
        cls = planners.PLANNERS[name]
        title = f"### `{name}` (`{cls.__module__}.{cls.__name__}`)"
        out += ["", title, "", settings_table(cls.declared)]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(parameters_page(), end="")
