"""What a self-check shows in a notebook: one line on a pass, the student's traceback on a failure.

The cells run in a real Jupyter kernel (ipykernel, as JupyterLab and nbmake
start it), and the test reads the messages the kernel sends to the notebook:
exactly what a student sees under the cell.
"""

from __future__ import annotations

import re

import pytest
from jupyterlab_driver import kernel_env

from labkit.grading import SelfCheckFailed, self_check

jupyter_client = pytest.importorskip("jupyter_client")

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class Kernel:
    """One ipykernel; :meth:`run` returns what a notebook would show under a cell."""

    def __init__(self) -> None:
        self.km = jupyter_client.KernelManager(kernel_name="python3")
        self.km.start_kernel(env=kernel_env())
        self.kc = self.km.client()
        self.kc.start_channels()
        self.kc.wait_for_ready(timeout=60)

    def run(self, code: str) -> tuple[list[dict], str]:
        """The cell's outputs (iopub messages' content with their type) and its status."""
        msg_id = self.kc.execute(code)
        outputs: list[dict] = []
        while True:
            msg = self.kc.get_iopub_msg(timeout=120)
            if msg["parent_header"].get("msg_id") != msg_id:
                continue
            kind = msg["msg_type"]
            if kind == "status" and msg["content"]["execution_state"] == "idle":
                break
            if kind in ("stream", "execute_result", "display_data", "error"):
                outputs.append({"type": kind, **msg["content"]})
        reply = self.kc.get_shell_msg(timeout=60)
        while reply["parent_header"].get("msg_id") != msg_id:
            reply = self.kc.get_shell_msg(timeout=60)
        return outputs, reply["content"]["status"]

    def close(self) -> None:
        self.kc.stop_channels()
        self.km.shutdown_kernel(now=True)


@pytest.fixture(scope="module")
def kernel():
    k = Kernel()
    outputs, status = k.run(
        "import numpy as np\nfrom labkit.grading import self_check\n"
        "from labkit.mpc.analytic import CartPoleAnalytic\n_dyn = CartPoleAnalytic()"
    )
    assert status == "ok", outputs
    yield k
    k.close()


def _text(outputs: list[dict]) -> str:
    parts = []
    for out in outputs:
        if out["type"] == "stream":
            parts.append(out["text"])
        elif out["type"] == "error":
            parts.append("\n".join(out["traceback"]) + "\n")
        else:
            parts.append(str(out.get("data")))
    return _ANSI.sub("", "".join(parts))


def test_a_pass_prints_one_line_and_no_echo(kernel) -> None:
    kernel.run("def linearize(x, u):\n    return _dyn.derivatives(np.asarray(x), np.asarray(u))")
    outputs, status = kernel.run('r = self_check("ex05.linearize")\nr')
    assert status == "ok"
    assert [o["type"] for o in outputs] == ["stream"], outputs  # no execute_result
    assert _text(outputs).splitlines() == [
        "PASS ex05.linearize on the public inputs (2 points when graded)"
    ]
    # the results are still there for code that wants them
    outputs, _ = kernel.run("print([x.status for x in r])")
    assert _text(outputs).strip() == "['pass']"


def test_several_checks_that_pass_print_one_line(capsys) -> None:
    from test_grading import SOLUTIONS, _namespace

    ns = _namespace(SOLUTIONS / "ex06_lm_damping.ipynb")
    capsys.readouterr()
    results = self_check("ex06.sweep", "ex06.trend", namespace=ns)
    assert [r.status for r in results] == ["pass", "pass"]
    points = sum(r.max_points for r in results)
    assert capsys.readouterr().out.splitlines() == [
        f"PASS ex06.sweep, ex06.trend on the public inputs ({points:g} points when graded)"
    ]


def test_a_failure_shows_the_students_traceback_then_the_verdict(kernel) -> None:
    kernel.run(
        "def helper(x):\n    return x[7]\n\ndef linearize(x, u):\n    return helper(list(x))"
    )
    outputs, status = kernel.run('self_check("ex05.linearize")')
    assert status == "error" and [o["type"] for o in outputs] == ["error"], outputs
    out = _text(outputs)
    lines = [line for line in out.splitlines() if line.strip()]
    # the student's two frames, innermost last, then the exception, then the verdict
    assert "IndexError" in out and "return helper(list(x))" in out and "return x[7]" in out
    assert out.index("return helper(list(x))") < out.index("return x[7]")
    assert lines[-1].startswith("ERROR ex05.linearize: IndexError (in helper, line 2)"), lines[-1]
    # none of labkit's own frames (self_check, the probe) and no "SelfCheckFailed" header
    assert "labkit/grading" not in out and "selfcheck.py" not in out and "probe.py" not in out
    assert "SelfCheckFailed" not in out and "self_check(" not in out.replace(
        'self_check("ex05.linearize")', ""
    )


def test_a_wrong_answer_shows_only_the_verdict(kernel) -> None:
    kernel.run(
        "def linearize(x, u):\n"
        "    A, B = _dyn.derivatives(np.asarray(x), np.asarray(u))\n"
        "    return A.T, B"
    )
    outputs, status = kernel.run('self_check("ex05.linearize")')
    out = _text(outputs)
    assert status == "error"
    assert len(out.strip().splitlines()) == 1, out
    assert out.startswith("FAIL ex05.linearize: A is transposed"), out
    assert "Traceback" not in out and "labkit" not in out


def test_a_stub_says_not_implemented_in_one_line(kernel) -> None:
    kernel.run("def linearize(x, u):\n    raise NotImplementedError('write linearize')")
    out = _text(kernel.run('self_check("ex05.linearize")')[0])
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("FAIL ex05.linearize: not implemented yet")


def test_outside_ipython_the_failure_still_raises_with_the_verdict() -> None:
    def linearize(x, u):
        return {}["missing"]

    with pytest.raises(SelfCheckFailed, match=r"^ERROR|^FAIL") as info:
        self_check("ex05.linearize", namespace={"linearize": linearize})
    rendered = info.value._render_traceback_()
    assert any("missing" in line for line in rendered)
    assert not any("selfcheck.py" in line or "probe.py" in line for line in rendered)
    assert rendered[-1] == str(info.value)
