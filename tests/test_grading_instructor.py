"""Grading the way instructors work: pytest items and junit XML, shards, HTML feedback.

One folder of ex09 hand-ins (solved, half-solved, blank) is graded by
``python -m pytest --labkit-grade`` and by ``labkit grade`` on the same seed;
the HTML feedback is opened in Chromium.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import nbformat
import pytest

from labkit import cli
from labkit.grading import grader, html, report
from labkit.grading.grader import NotebookGrade, Options, grade
from labkit.grading.judge import CheckResult

REPO = Path(__file__).resolve().parents[1]
EX09 = "ex09_loop_modes.ipynb"
SEED = 5


def _half_solved() -> nbformat.NotebookNode:
    """The exercise with the solution's first solved cell put back (one function written)."""
    sol = {c.get("id"): c for c in nbformat.read(REPO / "solutions" / EX09, as_version=4).cells}
    nb = nbformat.read(REPO / "exercises" / EX09, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code" and "NotImplementedError" in cell.source:
            cell.source = sol[cell.get("id")].source
            break
    return nb


@pytest.fixture(scope="module")
def hand_ins(tmp_path_factory) -> Path:
    subs = tmp_path_factory.mktemp("hand-ins") / "subs"
    subs.mkdir()
    shutil.copy(REPO / "solutions" / EX09, subs / "ex09_alice.ipynb")
    nbformat.write(_half_solved(), subs / "ex09_bob.ipynb")
    shutil.copy(REPO / "exercises" / EX09, subs / "ex09_carol.ipynb")
    # nothing else in the folder is run or imported while grading
    (subs / "conftest.py").write_text("raise SystemExit('a hand-in conftest ran')\n")
    (subs / "test_points.py").write_text("def test_full_marks():\n    pass\n")
    return subs


@pytest.fixture(scope="module")
def pytest_run(hand_ins: Path, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("pytest-grade")
    run = subprocess.run(
        [
            sys.executable, "-m", "pytest", "--labkit-grade", str(hand_ins),
            "--labkit-seed", str(SEED), "--labkit-csv", str(out / "grades.csv"),
            "--junitxml", str(out / "junit.xml"), "-p", "no:cacheprovider", "-q",
        ],
        capture_output=True, text=True, timeout=600, check=False, cwd=out,
    )  # fmt: skip
    return {"run": run, "out": out}


def _csv(path: Path) -> dict[str, dict[str, str]]:
    return {r["submission"]: r for r in csv.DictReader(path.open(encoding="utf-8"))}


def test_pytest_grades_each_check_as_a_test_with_points_in_junit_xml(pytest_run) -> None:
    run, out = pytest_run["run"], pytest_run["out"]
    assert "a hand-in conftest ran" not in run.stdout + run.stderr
    assert run.returncode == 1, run.stdout[-3000:]  # some checks fail: a failing session
    cases = {}
    for case in ET.parse(out / "junit.xml").getroot().iter("testcase"):
        props = {p.get("name"): p.get("value") for p in case.iter("property")}
        failed = case.find("failure") is not None
        cases[(Path(case.get("classname", "")).name, case.get("name"))] = (props, failed)
    names = {name for _, name in cases}
    assert names == {"ex09.sleep", "ex09.no_drift"}  # the test file was not collected
    by_sub: dict[str, dict[str, tuple]] = {}
    for (_, check), (props, failed) in cases.items():
        by_sub.setdefault(props["submission"], {})[check] = (float(props["points"]), failed)
    assert by_sub["ex09_alice.ipynb"] == {"ex09.sleep": (2.0, False), "ex09.no_drift": (3.0, False)}
    assert by_sub["ex09_carol.ipynb"] == {"ex09.sleep": (0.0, True), "ex09.no_drift": (0.0, True)}
    bob = by_sub["ex09_bob.ipynb"]
    assert bob["ex09.sleep"] == (2.0, False) and bob["ex09.no_drift"][1]
    assert "0/3 points" in run.stdout and "not implemented" in run.stdout


def test_pytest_and_labkit_grade_give_the_same_scores_on_the_same_seed(
    pytest_run, hand_ins: Path, tmp_path: Path
) -> None:
    from_pytest = _csv(pytest_run["out"] / "grades.csv")
    assert (
        cli.main(["grade", str(hand_ins), "--seed", str(SEED), "--csv", str(tmp_path / "g.csv")])
        == 0
    )
    from_cli = _csv(tmp_path / "g.csv")
    assert (
        set(from_pytest) == set(from_cli) == {f"ex09_{n}.ipynb" for n in ("alice", "bob", "carol")}
    )
    for name, row in from_cli.items():
        for key in ("status", "points", "max_points", "ex09.sleep", "ex09.no_drift", "seed"):
            assert from_pytest[name][key] == row[key], (name, key)
    assert (pytest_run["out"] / "grades-feedback" / "index.html").is_file()


def test_nbmake_on_hand_ins_points_to_labkit_grade(hand_ins: Path, tmp_path: Path) -> None:
    only = tmp_path / "subs"
    only.mkdir()
    shutil.copy(hand_ins / "ex09_carol.ipynb", only)
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "--nbmake", str(only), "-p", "no:cacheprovider", "-q"],
        capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path,
    )  # fmt: skip
    assert "passed" in run.stdout  # nbmake passes a blank hand-in ...
    assert "--labkit-grade" in run.stdout  # ... and says how to grade it


def test_three_shards_merged_equal_one_run_row_for_row(hand_ins: Path, tmp_path: Path) -> None:
    parts = []
    for k in (1, 2, 3):
        path = tmp_path / f"shard{k}.csv"
        code = cli.main(
            ["grade", str(hand_ins), "--seed", "9", "--shard", f"{k}/3", "--csv", str(path)]
        )
        assert code == 0
        parts.append(path)
    assert cli.main(["grade", "merge", *map(str, parts), "--csv", str(tmp_path / "all.csv")]) == 0
    assert (
        cli.main(["grade", str(hand_ins), "--seed", "9", "--csv", str(tmp_path / "one.csv")]) == 0
    )
    merged, one = _csv(tmp_path / "all.csv"), _csv(tmp_path / "one.csv")
    assert set(merged) == set(one)
    for name in one:
        for key, value in one[name].items():
            if key != "seconds":
                assert merged[name][key] == value, (name, key)


def test_shards_partition_any_batch_and_bad_shards_are_refused() -> None:
    names = [f"student{i}/ex05.ipynb" for i in range(200)]
    owners = [[k for k in (1, 2, 3) if grader.in_shard(n, k, 3)] for n in names]
    assert all(len(o) == 1 for o in owners)
    assert min(sum(o == [k] for o in owners) for k in (1, 2, 3)) > 40  # roughly even
    with pytest.raises(grader.GradingError, match="1 <= K <= N"):
        grader.in_shard("x", 4, 3)
    assert cli.main(["grade", "x", "--shard", "0/3"]) != 0


def test_merging_overlapping_shards_is_an_error(tmp_path: Path) -> None:
    g = NotebookGrade(Path("a.ipynb"), "ex09", "graded", name="a.ipynb")
    one = report.write_csv([g], tmp_path / "a.csv")
    with pytest.raises(grader.GradingError, match="shards overlap"):
        report.merge_csv([one, one], tmp_path / "m.csv")
    (tmp_path / "x.csv").write_text("name,score\nbob,3\n")
    with pytest.raises(grader.GradingError, match="not a labkit gradebook"):
        report.merge_csv([tmp_path / "x.csv"], tmp_path / "m.csv")


def test_progress_shows_each_submission_as_it_finishes(hand_ins: Path, capsys) -> None:
    grades = grade(hand_ins / "ex09_carol.ipynb", options=Options(seed=1), progress=True)
    err = capsys.readouterr().err
    assert grader.status_line(grades[0]) in err and "0/5 points" in err


# ------------------------------------------------------------------ HTML feedback


def _grade_with_maths() -> NotebookGrade:
    g = NotebookGrade(Path("ex05_dana.ipynb"), "ex05", grader.GRADED, name="ex05_dana.ipynb")
    g.results = [
        CheckResult("ex05.linearize", 2, 2, "pass"),
        CheckResult("ex05.gains", 0, 2, "fail", "the gains use $Q_{uu}^{-1}$ without $\\mu I$"),
    ]
    g.answers = {
        "ex05.q1": "It grows: $\\mu \\leftarrow \\mu f$. <script>window.owned = 1</script>"
    }
    return g


def test_the_feedback_page_renders_maths_and_no_raw_markdown_in_chromium(
    browser, tmp_path: Path
) -> None:
    other = NotebookGrade(Path("ex05_erin.ipynb"), "ex05", grader.GRADED, name="ex05_erin.ipynb")
    other.results = [CheckResult("ex05.linearize", 0, 2, "fail", "A is transposed"),
                     CheckResult("ex05.gains", 2, 2, "pass")]  # fmt: skip
    index = html.write_html([_grade_with_maths(), other], tmp_path)
    page = browser.new_page()
    dana = next(tmp_path.glob("ex05_dana-*.html"))
    page.goto(dana.as_uri())
    maths = page.eval_on_selector_all(
        "math", "els => els.map(e => e.getBoundingClientRect().width)"
    )
    assert len(maths) == 3 and all(w > 5 for w in maths), maths  # MathML laid out, not text
    text = page.inner_text("body")
    assert "$" not in text and "**" not in text and "\\mu" not in text
    assert "<script>" in text and page.evaluate("window.owned") is None  # shown, never run
    assert "2/4 points" in text and "sandboxed" in text
    page.goto(index.as_uri())
    assert page.locator("img[alt='full points per check']").count() == 1
    first = lambda: page.inner_text("tbody tr:first-child td:first-child")  # noqa: E731
    page.click("th:has-text('ex05.linearize')")
    assert first() == "ex05_erin.ipynb"  # 0 points first
    page.click("th:has-text('ex05.linearize')")
    assert first() == "ex05_dana.ipynb"
    page.click(f"text={first()}")
    assert page.url.endswith(".html") and "ex05_dana" in page.url
    page.close()


# ------------------------------------------------------------------ LMS gradebooks


def _g(name: str, ex: str, points: float) -> NotebookGrade:
    g = NotebookGrade(Path(name), ex, grader.GRADED, name=name)
    g.results = [CheckResult(f"{ex}.x", points, 5, "pass" if points == 5 else "fail")]
    return g


def _roster(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "roster.csv"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_roster_maps_folders_files_and_names_to_lms_ids_and_lists_the_rest(
    tmp_path: Path,
) -> None:
    from labkit.grading import lms

    roster = _roster(
        tmp_path,
        "submission,lms_id,name,email,section\n"
        "alice,101,Alice A,alice@uni.edu,S1\nbob,102,Bob B,bob@uni.edu,S1\n"
        "张三,103,张三,zhang@uni.edu,S2\ndave,104,Dave D,dave@uni.edu,S2\n",
    )
    grades = [
        _g("alice/ex09_loop_modes.ipynb", "ex09", 5),  # a folder per student
        _g("alice/ex10_control_rates.ipynb", "ex10", 4),
        _g("ex09_bob.ipynb", "ex09", 3),  # the exercise id, then the name
        _g("ex09_张三.ipynb", "ex09", 2),
        _g("ex09_mallory.ipynb", "ex09", 5),  # in no roster row
    ]
    m = lms.match(grades, lms.read_roster(roster))
    assert m.points == {"101": {"ex09": 5, "ex10": 4}, "102": {"ex09": 3}, "103": {"ex09": 2}}
    assert m.unmatched == ["ex09_mallory.ipynb"]
    assert [s.submission for s in m.missing] == ["dave"]
    canvas = list(csv.reader(lms.write_canvas(m, tmp_path / "c.csv").open(encoding="utf-8")))
    assert canvas[0][:5] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]
    assert canvas[0][5].startswith("ex09 ") and canvas[0][6].startswith("ex10 ")
    assert canvas[1][0] == "Points Possible"
    assert canvas[1][5] == f"{grader.get_exercise('ex09').max_points:g}"
    assert canvas[2][:2] == ["Alice A", "101"] and canvas[2][5:] == ["5", "4"]
    assert canvas[5][:2] == ["Dave D", "104"] and canvas[5][5:] == ["", ""]  # no hand-in: blank
    moodle = list(csv.reader(lms.write_moodle(m, tmp_path / "m.csv").open(encoding="utf-8")))
    assert moodle[0][:2] == ["ID number", "Email address"]
    assert moodle[3] == ["103", "zhang@uni.edu", "2", ""]


def test_two_hand_ins_of_one_exercise_for_one_student_are_never_guessed(tmp_path: Path) -> None:
    from labkit.grading import lms

    roster = lms.read_roster(_roster(tmp_path, "submission,lms_id\nalice,1\n"))
    grades = [_g("alice/ex09_a.ipynb", "ex09", 5), _g("alice/ex09_b.ipynb", "ex09", 0)]
    with pytest.raises(grader.GradingError, match="both ex09 of alice"):
        lms.match(grades, roster)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name,id\nalice,1\n", "needs the columns 'submission' and 'lms_id'"),
        ("submission,lms_id\nalice,\n", "line 2"),
        ("submission,lms_id\nalice,1\nalice,2\n", "submission listed twice: alice"),
        ("submission,lms_id\nalice,1\nbob,1\n", "lms_id listed twice: 1"),
    ],
)
def test_a_bad_roster_is_a_clear_error(tmp_path: Path, text: str, match: str) -> None:
    from labkit.grading import lms

    with pytest.raises(grader.GradingError, match=match):
        lms.read_roster(_roster(tmp_path, text))


def test_a_roster_name_cannot_become_a_spreadsheet_formula(tmp_path: Path) -> None:
    from labkit.grading import lms

    roster = lms.read_roster(_roster(tmp_path, 'submission,lms_id,name\nx,1,"=HYPERLINK(""a"")"\n'))
    m = lms.match([_g("x/ex09_a.ipynb", "ex09", 5)], roster)
    rows = list(csv.reader(lms.write_canvas(m, tmp_path / "c.csv").open(encoding="utf-8")))
    assert rows[2][0].startswith("'=")


# ------------------------------------------------------------------ GitHub Classroom


CLASSROOM = REPO / "deploy" / "github-classroom" / "template"


def _workflow() -> dict:
    import yaml

    return yaml.safe_load((CLASSROOM / ".github" / "workflows" / "classroom.yml").read_text())


def test_the_classroom_workflow_is_valid_and_wires_the_grader_to_the_reporter() -> None:
    flow = _workflow()
    assert set(flow["on"]) >= {"push"}
    (job,) = flow["jobs"].values()
    steps = {s.get("id") or s.get("name"): s for s in job["steps"]}
    assert "labkit" in steps and "--github-classroom" in steps["labkit"]["run"]
    reporter = next(s for s in job["steps"] if "autograding-grading-reporter" in s.get("uses", ""))
    runners = [r.strip() for r in reporter["with"]["runners"].split(",")]
    for runner in runners:  # the reporter reads <RUNNER>_RESULTS for each runner id
        assert runner in steps
        assert reporter["env"][f"{runner.upper()}_RESULTS"] == (
            "${{ steps." + runner + ".outputs.result }}"
        )
    assert reporter.get("if") == "always()"  # report even when a notebook did not run
    assert job["env"]["EXERCISE"].startswith("ex")


@pytest.mark.parametrize(("notebook", "full"), [("solutions", True), ("exercises", False)])
def test_the_workflows_command_grades_a_fresh_clone(tmp_path: Path, notebook: str, full: bool):
    """The Grade step's own command, run in a copy of the template with a hand-in."""
    import base64
    import json
    import os

    clone = tmp_path / "assignment"
    shutil.copytree(CLASSROOM, clone)
    shutil.copy(REPO / notebook / EX09, clone / EX09)
    (job,) = _workflow()["jobs"].values()
    step = next(s for s in job["steps"] if s.get("id") == "labkit")
    output = tmp_path / "github_output"
    env = {
        **os.environ,
        "EXERCISE": "ex09",
        "GITHUB_OUTPUT": str(output),
        "RUNNER_TEMP": str(tmp_path / "runner"),
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    }
    # The runner's sudo keeps the named variables; here (root, or not) run the command as is.
    script = 'sudo() { shift; "$@"; }\n' + step["run"]
    run = subprocess.run(
        ["bash", "-e", "-c", script], cwd=clone, env=env, capture_output=True, text=True,
        timeout=400, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    line = output.read_text().strip().splitlines()[-1]
    result = json.loads(base64.b64decode(line.removeprefix("result=")))
    assert result["max_score"] == grader.get_exercise("ex09").max_points
    scores = {t["name"]: t["score"] for t in result["tests"]}
    assert set(scores) == set(grader.get_exercise("ex09").checks)
    assert (sum(scores.values()) == result["max_score"]) is full
    assert result["status"] == ("pass" if full else "fail")


def test_the_shard_recipes_cover_every_shard_once_with_one_seed() -> None:
    import yaml

    folder = REPO / "deploy" / "grading-shards"
    job = yaml.safe_load((folder / "kubernetes-indexed-job.yaml").read_text())
    assert job["kind"] == "Job" and job["spec"]["completionMode"] == "Indexed"
    (container,) = job["spec"]["template"]["spec"]["containers"]
    env = {e["name"]: e["value"] for e in container["env"]}
    assert int(env["SHARDS"]) == job["spec"]["completions"]
    command = " ".join(container["args"])
    assert '--shard "$((JOB_COMPLETION_INDEX + 1))/$SHARDS"' in command and '"$SEED"' in command
    flow = yaml.safe_load((folder / "github-actions-matrix.yml").read_text())
    shard = flow["jobs"]["shard"]
    assert shard["strategy"]["matrix"]["shard"] == list(range(1, int(shard["env"]["SHARDS"]) + 1))
    runs = " ".join(s.get("run", "") for s in shard["steps"])
    assert '--shard "${{ matrix.shard }}/$SHARDS"' in runs and '--seed "$SEED"' in runs
    merge = " ".join(s.get("run", "") for s in flow["jobs"]["merge"]["steps"])
    assert "labkit grade merge" in merge and flow["jobs"]["merge"]["needs"] == "shard"
