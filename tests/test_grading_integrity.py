"""A graded class that cannot be broken: the sandbox as root and not, limits, data, reports.

The sandbox tests run small hostile programs straight in the sandbox the
grader builds (no kernel: a second each); the batch tests grade real
notebooks in real kernels: a symbolic link beside honest classmates, a
worker killed by a kernel, a grader that is not root.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest

from labkit import cli
from labkit.grading import grader, report, sandbox
from labkit.grading.grader import NotebookGrade, Options, grade
from labkit.grading.judge import CheckResult

REPO = Path(__file__).resolve().parents[1]
EX09 = "ex09_loop_modes.ipynb"

needs_bwrap = pytest.mark.skipif(
    shutil.which("bwrap") is None, reason="bubblewrap is not installed (apt-get install bubblewrap)"
)


def _in_sandbox(tmp_path: Path, code: str, hide=(), limits=None, timeout=60):
    """Run ``code`` with the grader's interpreter in the grader's sandbox; its JSON result."""
    work = tmp_path / "work"
    work.mkdir()
    uid = sandbox.kernel_uid()
    sandbox.prepare(work, uid)
    cmd = sandbox.command(shutil.which("bwrap"), work, [Path(h) for h in hide], limits, uid)
    run = subprocess.run(
        [*cmd, sys.executable, "-I", "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert run.stdout.strip(), run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1]), work


# ------------------------------------------------------------------ the sandbox itself


@needs_bwrap
def test_the_self_test_passes_here_and_hides_what_it_is_told(tmp_path: Path) -> None:
    secret = tmp_path / "submissions"
    secret.mkdir()
    (secret / "classmate.ipynb").write_text("{}")
    sandbox.self_test([secret])  # raises when anything does not hold


@needs_bwrap
def test_a_kernel_cannot_remount_write_see_or_reach_anything_outside(tmp_path: Path) -> None:
    secret = tmp_path / "gradebook"
    secret.mkdir()
    (secret / "grades.csv").write_text("alice,10\n")
    found, _ = _in_sandbox(
        tmp_path,
        f"""
        import ctypes, json, os, socket, sys
        libc = ctypes.CDLL(None, use_errno=True)
        out = {{}}
        out["remount"] = libc.mount(None, sys.prefix.encode(), None, 32 | 4096, None)
        try:
            open(os.path.join(sys.prefix, "lib", "sitecustomize.py"), "w")
            out["planted"] = True
        except OSError:
            out["planted"] = False
        out["gradebook"] = os.path.exists({str(secret)!r})
        out["solutions"] = os.path.exists({str(REPO / "solutions")!r})
        out["home"] = os.path.exists("/root/.bash_history") or os.path.exists("/home")
        out["pids"] = sorted(int(p) for p in os.listdir("/proc") if p.isdigit())
        out["net"] = [n for _, n in socket.if_nameindex()]
        out["uid"] = os.getuid()
        print(json.dumps(out))
        """,
        hide=[secret],
    )
    assert found["remount"] == -1 and not found["planted"]
    assert not found["gradebook"] and not found["solutions"] and not found["home"]
    assert found["net"] == ["lo"]
    assert max(found["pids"]) < 10  # its own PID namespace: the grader is not there
    if os.geteuid() == 0:
        assert found["uid"] >= 200_000  # a root grader's kernel is nobody in particular


@needs_bwrap
def test_limits_bound_forks_tmp_files_and_memory(tmp_path: Path) -> None:
    limits = sandbox.Limits(processes=16, tmp_size=8 << 20, file_size=4 << 20, memory=1 << 30)
    found, _ = _in_sandbox(
        tmp_path,
        """
        import json, os
        out = {}
        kids = 0
        try:
            for _ in range(200):
                if os.fork() == 0:
                    os.execv("/bin/sleep", ["sleep", "5"])
                kids += 1
        except OSError:
            pass
        out["forks"] = kids
        try:
            with open("/tmp/fill", "wb") as f:
                for _ in range(16):
                    f.write(b"x" * (1 << 20))
            out["tmp"] = "filled"
        except OSError as exc:
            out["tmp"] = exc.errno
        try:
            with open("big", "wb") as f:
                f.write(b"x" * (8 << 20))
            out["file"] = "written"
        except OSError as exc:
            out["file"] = exc.errno
        try:
            block = bytearray(2 << 30)
            out["memory"] = "allocated"
        except MemoryError:
            out["memory"] = "refused"
        print(json.dumps(out))
        """,
        limits=limits,
    )
    assert found["forks"] < 16
    assert found["tmp"] != "filled" and found["file"] != "written"
    assert found["memory"] == "refused"


@needs_bwrap
def test_a_setsid_daemon_dies_with_the_kernel(tmp_path: Path) -> None:
    found, work = _in_sandbox(
        tmp_path,
        """
        import json, os, time
        if os.fork() == 0:
            os.setsid()
            if os.fork() == 0:
                time.sleep(3)
                open("daemon-was-here", "w").write("rewritten grades")
                os._exit(0)
            os._exit(0)
        print(json.dumps({"started": True}))
        """,
    )
    assert found["started"]
    import time

    time.sleep(4)
    assert not (work / "daemon-was-here").exists()


def test_limits_must_be_positive_integers() -> None:
    with pytest.raises(grader.GradingError, match="processes must be a positive integer"):
        sandbox.Limits(processes=0)


def test_the_sandbox_keeps_a_virtual_environment_under_tmp(tmp_path, monkeypatch) -> None:
    """bwrap's /tmp is empty: a venv there must be bound back, or the kernel cannot start."""
    venv = Path("/tmp") / f"labkit-venv-{tmp_path.name}"
    monkeypatch.setattr(sys, "prefix", str(venv))
    args = sandbox.command("/usr/bin/bwrap", tmp_path)
    tmpfs = args.index("/tmp", args.index("--tmpfs"))
    bind = [
        i for i in range(len(args) - 2) if args[i : i + 3] == ["--ro-bind", str(venv), str(venv)]
    ]
    assert bind and bind[0] > tmpfs, args  # bound after /tmp is emptied


def test_a_checkout_on_the_import_path_shows_only_its_package() -> None:
    args = sandbox.command("/usr/bin/bwrap", Path("/tmp/w"))
    bound = {args[i + 1] for i, a in enumerate(args) if a == "--ro-bind"}
    assert str(REPO / "labkit") in bound
    assert not any(Path(b) == REPO or Path(b) == REPO / "solutions" for b in bound), bound
    assert "/" not in bound


# ------------------------------------------------------------------ no silent fallback


def test_without_a_working_sandbox_grading_stops_and_says_what_to_do(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.setattr(sandbox, "available", lambda: None)
    subs = tmp_path / "subs"
    subs.mkdir()
    shutil.copy(REPO / "exercises" / EX09, subs / EX09)
    with pytest.raises(sandbox.SandboxError, match="--no-sandbox"):
        grade(subs, options=Options(seed=1), progress=False)
    assert cli.main(["grade", str(subs), "--csv", str(tmp_path / "g.csv")]) != 0
    assert "bubblewrap" in capsys.readouterr().err
    assert not (tmp_path / "g.csv").exists()


def _graded(name: str, sandboxed: bool = True, answer: str = "") -> NotebookGrade:
    g = NotebookGrade(Path(name), "ex09", grader.GRADED, name=name, sandboxed=sandboxed)
    g.results = [
        CheckResult("ex09.sleep", 2, 2, "pass"),
        CheckResult("ex09.no_drift", 3, 3, "pass"),
    ]
    g.answers = {"ex09.q1": answer}
    return g


def test_an_unsandboxed_grade_says_so_in_the_table_csv_and_page(tmp_path: Path) -> None:
    grades = [_graded("ex09_a.ipynb", sandboxed=False)]
    assert report.format_table(grades).startswith("NOT SANDBOXED")
    path = report.write_csv(grades, tmp_path / "g.csv")
    (row,) = csv.DictReader(path.open(encoding="utf-8"))
    assert row["sandboxed"] == "no (not sandboxed)"
    assert "**Not sandboxed**" in report.feedback_page(grades[0])


# ------------------------------------------------------------------ submissions are data


def test_hiding_comes_from_the_folders_given_never_from_a_link_target(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    subs.mkdir()
    stdlib = Path(os.__file__).parent / "encodings" / "__init__.py"
    (subs / "ex09_evil.ipynb").symlink_to(stdlib)
    found = grader.find_notebooks([subs])
    hide = grader.hidden_folders([subs], found)
    assert hide == {str(subs.resolve())}
    data, refused = grader._read(found[0])
    assert data is None and "symbolic link" in refused


def test_a_notebook_too_large_or_of_too_many_cells_is_refused_before_it_runs(
    tmp_path: Path,
) -> None:
    many = nbformat.v4.new_notebook()
    many.cells = [nbformat.v4.new_code_cell("1") for _ in range(grader.MAX_CELLS + 1)]
    path = tmp_path / "ex09_many.ipynb"
    nbformat.write(many, path)
    data, refused = grader._read(path)
    assert data is None and f"over the {grader.MAX_CELLS}" in refused
    huge = tmp_path / "ex09_huge.ipynb"
    huge.write_bytes(b" " * (grader.MAX_NOTEBOOK_BYTES + 1))
    assert "MiB" in grader._read(huge)[1]


def test_the_exercise_comes_from_the_notebooks_metadata(tmp_path: Path) -> None:
    data = (REPO / "exercises" / EX09).read_bytes()
    ex, note = grader._exercise_of(Path("mallory_ex04_easy.ipynb"), data, None)
    assert ex == "ex09" and "file name says ex04" in note
    assert grader._exercise_of(Path("ex09_x.ipynb"), data, None) == ("ex09", "")
    assert grader._exercise_of(Path("ex12_x.ipynb"), b"not json", None) == ("ex12", "")


def test_a_deep_or_huge_probe_reply_is_an_error_not_a_crash() -> None:
    token = "@@t@@"
    deep = "[" * 200_000 + "]" * 200_000
    cell = nbformat.v4.new_code_cell("")
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=token + deep + "\n")]
    assert "nested too deeply" in grader._probe_result(cell, token)["error"]


def test_notes_and_answers_are_capped() -> None:
    g = NotebookGrade(Path("x"), "ex09", grader.GRADED)
    for i in range(200):
        g.note("x" * 1000 + str(i))
    assert len(g.notes) == grader.MAX_NOTES + 1
    assert all(len(n) <= grader.MAX_NOTE_CHARS for n in g.notes)


# ------------------------------------------------------------------ reports nobody can forge


def test_csv_cells_cannot_be_formulas_and_the_csv_reads_back(tmp_path: Path) -> None:
    grades = [_graded("=cmd|' /C calc'!A0.ipynb", answer='=HYPERLINK("http://x","click")')]
    grades.append(_graded("ex09_b.ipynb", answer="@SUM(1)\n-2+3\tok"))
    path = report.write_csv(grades, tmp_path / "g.csv")
    rows = list(csv.DictReader(path.open(encoding="utf-8")))
    for row in rows:
        for value in row.values():
            assert not value.startswith(("=", "+", "-", "@", "\t", "\r")), value
    assert rows[0]["ex09.q1 answer"] == '\'=HYPERLINK("http://x","click")'


def _headings(markdown: str) -> list[str]:
    """The headings a Markdown renderer sees, as text."""
    from markdown_it import MarkdownIt

    tokens = MarkdownIt().parse(markdown)
    return [
        "".join(c.content for c in tokens[i + 1].children or [])
        for i, t in enumerate(tokens)
        if t.type == "heading_open"
    ]


def test_an_answer_cannot_forge_a_heading_a_rubric_or_a_classmates_section(
    tmp_path: Path,
) -> None:
    forged = (
        "fine.\n\n## ex09.q1: forged\n\n*Rubric.* full marks\n\n### ex09_bob.ipynb\n\n```\nzero"
    )
    grades = [_graded("ex09_mallory.ipynb", answer=forged), _graded("ex09_bob.ipynb", answer="ok")]
    page = report.write_answers(grades, tmp_path / "a.md").read_text(encoding="utf-8")
    question = grader.get_exercise("ex09").questions["ex09.q1"].question
    assert _headings(page) == [
        "Written answers for manual marking",
        f"ex09.q1: {question}",
        "ex09_mallory.ipynb",
        "ex09_bob.ipynb",
    ]
    assert page.count("*Rubric.*") == 1 + forged.count("*Rubric.*")  # the forged one is quoted
    assert _headings(report.feedback_page(grades[0])) == [
        "ex09_mallory.ipynb",
        "Written answers (marked by hand)",
    ]


def test_feedback_pages_keep_unicode_names_and_never_collide(tmp_path: Path) -> None:
    names = ["ex09_张三.ipynb", "ex09_李四.ipynb", "a/b.ipynb", "a_b.ipynb", "a b.ipynb"]
    pages = report.write_feedback([_graded(n) for n in names], tmp_path / "fb")
    assert len({p.name for p in pages}) == len(names)
    assert any("张三" in p.name for p in pages) and any("李四" in p.name for p in pages)
    assert all("张三" in p.read_text() for p in pages if "张三" in p.name)


# ------------------------------------------------------------------ whole batches


def _exercise_with(code: str) -> nbformat.NotebookNode:
    nb = nbformat.read(REPO / "exercises" / EX09, as_version=4)
    nb.cells.insert(1, nbformat.v4.new_code_cell(code))
    return nb


@needs_bwrap
def test_a_link_to_the_standard_library_costs_no_classmate_anything(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    subs.mkdir()
    shutil.copy(REPO / "solutions" / EX09, subs / "ex09_alice.ipynb")
    stdlib = Path(os.__file__).parent / "encodings" / "__init__.py"
    (subs / "ex09_mallory.ipynb").symlink_to(stdlib)
    (subs / "ex09_solution_link.ipynb").symlink_to(REPO / "solutions" / EX09)
    grades = {g.name: g for g in grade(subs, options=Options(seed=2), workers=2, progress=False)}
    assert grades["ex09_alice.ipynb"].points == grades["ex09_alice.ipynb"].max_points == 5
    assert "BEGIN SOLUTION" in " ".join(grades["ex09_alice.ipynb"].notes)
    for name in ("ex09_mallory.ipynb", "ex09_solution_link.ipynb"):
        assert grades[name].status == grader.REFUSED and grades[name].points == 0


def test_a_kernel_that_kills_its_worker_costs_only_its_own_grade(tmp_path: Path) -> None:
    """Unsandboxed (the sandbox's PID namespace hides the worker), the worst a kernel can do."""
    subs = tmp_path / "subs"
    subs.mkdir()
    shutil.copy(REPO / "solutions" / EX09, subs / "ex09_alice.ipynb")
    shutil.copy(REPO / "solutions" / EX09, subs / "ex09_bob.ipynb")
    killer = _exercise_with("import os, signal\nos.kill(os.getppid(), signal.SIGKILL)")
    nbformat.write(killer, subs / "ex09_mallory.ipynb")
    options = Options(seed=3, sandbox=False, time_limit=120)
    grades = {g.name: g for g in grade(subs, options=options, workers=2, progress=False)}
    for honest in ("ex09_alice.ipynb", "ex09_bob.ipynb"):
        assert grades[honest].status == grader.GRADED, grades[honest].notes
        assert grades[honest].points == 5
    assert grades["ex09_mallory.ipynb"].status == grader.DIED
    assert not grades["ex09_mallory.ipynb"].sandboxed


@needs_bwrap
@pytest.mark.skipif(os.geteuid() != 0, reason="runs the grader as another user: needs root")
def test_a_grader_that_is_not_root_grades_in_its_own_user_namespace() -> None:
    """The grader as an unprivileged user (uid 54321): bwrap takes its user-namespace path.

    An outer bwrap only makes this interpreter reachable for that user (it may
    live under /root); inside it, the grader is an ordinary user with no
    capabilities, and builds its own sandbox per kernel.
    """
    import tempfile

    uid = 54321
    home = Path(tempfile.mkdtemp(prefix="labkit-nonroot-"))  # pytest's tmp is root's alone
    os.chmod(home, 0o755)
    subs = home / "subs"
    subs.mkdir()
    shutil.copy(REPO / "solutions" / EX09, subs / "ex09_alice.ipynb")
    shutil.copy(REPO / "exercises" / EX09, subs / "ex09_bob.ipynb")
    for p in [home, *home.rglob("*")]:
        os.chown(p, uid, uid)
    prefix = Path(sys.prefix).resolve()
    outer = ["bwrap", "--die-with-parent", "--dev-bind", "/", "/"]
    if any(p.is_relative_to("/root") for p in (prefix, REPO)):  # root's home is 0700
        outer += ["--perms", "0755", "--tmpfs", "/root"]
        for path in (prefix, REPO):
            if path.is_relative_to("/root"):
                for parent in reversed(path.parents):
                    if parent.is_relative_to("/root") and parent != Path("/root"):
                        outer += ["--perms", "0755", "--dir", str(parent)]
                outer += ["--ro-bind", str(path), str(path)]
    path = os.pathsep.join([str(REPO), str(REPO / "instructor")])  # the instructor's part too
    outer += ["--setenv", "HOME", str(home), "--setenv", "PYTHONPATH", path]
    outer += ["setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups"]
    outer += ["--inh-caps=-all", "--bounding-set=-all", "--no-new-privs", "--"]
    csv_path = home / "g.csv"
    run = subprocess.run(
        [
            *outer,
            str(prefix / "bin" / "python"),
            "-m",
            "labkit",
            "grade",
            str(subs),
            "--csv",
            str(csv_path),
            "--seed",
            "4",
            "--workers",
            "2",
            "--exercises",
            str(REPO / "exercises"),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        check=False,
        cwd=home,
    )
    assert csv_path.exists(), run.stderr[-2000:]
    rows = {r["submission"]: r for r in csv.DictReader(csv_path.open(encoding="utf-8"))}
    assert rows["ex09_alice.ipynb"]["points"] == "5", run.stdout
    assert rows["ex09_bob.ipynb"]["points"] == "0"
    assert {r["sandboxed"] for r in rows.values()} == {"yes"}
    shutil.rmtree(home, ignore_errors=True)


# ------------------------------------------------------------------ similarity, never points


def test_similarity_finds_the_solution_labkits_source_and_a_classmate_never_the_handout(
    tmp_path: Path,
) -> None:
    from labkit.grading.similarity import compare

    ex05 = "ex05_ilqg_from_scratch.ipynb"
    sol = nbformat.read(REPO / "solutions" / ex05, as_version=4)
    renamed = nbformat.read(REPO / "solutions" / ex05, as_version=4)
    for cell in renamed.cells:  # the same solution with other names
        cell.source = cell.source.replace("Quu", "H").replace("ks", "gains_ff")
    wrapper = nbformat.read(REPO / "exercises" / ex05, as_version=4)
    library = (REPO / "labkit" / "mpc" / "planners" / "backward_pass.py").read_text()
    wrapper.cells.append(nbformat.v4.new_code_cell(library))
    for name, nb in {"copy": sol, "renamed": renamed, "wrapper": wrapper}.items():
        nbformat.write(nb, tmp_path / f"ex05_{name}.ipynb")
    shutil.copy(REPO / "exercises" / ex05, tmp_path / "ex05_blank.ipynb")
    grades = [
        NotebookGrade(p, "ex05", grader.GRADED, name=p.name) for p in sorted(tmp_path.glob("*"))
    ]
    found = {(p.submission, p.other) for p in compare(grades)}
    assert ("ex05_copy.ipynb", "solution") in found
    assert ("ex05_renamed.ipynb", "solution") in found
    assert ("ex05_copy.ipynb", "ex05_renamed.ipynb") in found  # classmates, both ways
    assert ("ex05_renamed.ipynb", "ex05_copy.ipynb") in found
    assert ("ex05_wrapper.ipynb", "labkit:labkit/mpc/planners/backward_pass.py") in found
    assert not any(s == "ex05_blank.ipynb" for s, _ in found)  # the handout is boilerplate
