"""Exercise 5: the from-scratch iLQG notebook against labkit's iLQG."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from labkit.mpc import planners
from labkit.mpc.analytic import CartPoleAnalytic, cartpole_task

NB = Path(__file__).resolve().parents[1] / "solutions" / "ex05_ilqg_from_scratch.ipynb"


@pytest.fixture(scope="module")
def notebook_ns():
    """Run the notebook's code cells up to (not including) the labkit comparison."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    cells = json.loads(NB.read_text())["cells"]
    ns: dict = {}
    for cell in cells:
        src = "".join(cell["source"])
        if cell["cell_type"] != "code" or "from labkit" in src or "plt." in src:
            continue
        exec(compile(src, str(NB), "exec"), ns)
    return ns


def test_notebook_is_stripped_and_marked():
    nb = json.loads(NB.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in code)
    src = "".join("".join(c["source"]) for c in code)
    assert src.count("# BEGIN SOLUTION") == src.count("# END SOLUTION") >= 3
    for name in ("Qxx", "Qux", "Quu", "Vx", "Vxx"):
        assert name in src


def test_from_scratch_swingup_converges_monotonically(notebook_ns):
    hist = notebook_ns["history"]
    xs = notebook_ns["xs"]
    assert np.all(np.diff(hist) <= 1e-9)  # never rises, accepted or not
    assert hist[-1] < 0.2 * hist[0]
    assert abs(xs[-1][1] - np.pi) < 0.1


def test_same_dynamics_same_optimum_as_labkit(notebook_ns):
    ns = notebook_ns
    dyn = CartPoleAnalytic()
    # Both sides really use the same dynamics and linearisation.
    x, u = np.array([0.1, 0.5, -0.2, 0.3]), np.array([2.0])
    np.testing.assert_allclose(dyn.step(x, u), ns["dynamics"](x, u), rtol=1e-12)
    A, B = dyn.derivatives(x, u)
    A2, B2 = ns["linearize"](x, u)
    np.testing.assert_allclose(A, A2, atol=1e-8)
    np.testing.assert_allclose(B, B2, atol=1e-8)

    lab = planners.make("ilqg", cartpole_task(), dynamics=dyn, init_noise=0.0)
    assert lab.steps == ns["N"]
    costs = []
    for _ in range(100):
        it = lab.iterate(np.zeros(4))
        costs.append(it.stats.cost * lab.steps)  # labkit reports the mean
        assert it.stats.cost <= it.stats.nominal_cost
        if not it.stats.extra["accepted"]:
            break
    costs = np.array(costs)
    scratch = ns["history"]
    assert costs[-1] == pytest.approx(scratch[-1], rel=1e-3)
    it_lab = int(np.argmax(costs <= costs[-1] * 1.01)) + 1
    it_scratch = int(np.argmax(scratch <= scratch[-1] * 1.01))
    assert it_lab <= 3 * it_scratch + 5 and it_scratch <= 3 * it_lab + 5
