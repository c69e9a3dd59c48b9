"""``labkit course`` serves the student's copy, updates it without touching their work, quietly.

The copy's update rule is the checksum ``python -m labkit.grading generate``
stamps (:func:`labkit.grading.generate.untouched` is the reference here); the
news prompt is checked in the page configuration a real JupyterLab serves.
"""

from __future__ import annotations

import argparse
import html
import json
import re
import subprocess
import urllib.request
from pathlib import Path

import nbformat
import pytest
from jupyterlab_driver import REPO, free_port, running

from labkit import course
from labkit.errors import LabkitError
from labkit.grading.generate import untouched

v4 = nbformat.v4
ANNOUNCEMENTS = "@jupyterlab/apputils-extension:announcements"


def _nb(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(v4.new_notebook(cells=[v4.new_markdown_cell(text), v4.new_code_cell("1")]), path)
    return path


def _shipped(root: Path) -> dict[str, Path]:
    folders = {name: root / name for name in course.COURSE_FOLDERS}
    _nb(folders["notebooks"] / course.INDEX_NOTEBOOK, "# Index")
    _nb(folders["notebooks"] / "S2_01_a.ipynb", "# S2.1, first edition")
    _nb(folders["notebooks"] / "zh" / "S2_01_a.ipynb", "# S2.1 中文")
    _nb(folders["exercises"] / "ex01_a.ipynb", "# ex01")
    _nb(folders["solutions"] / "ex01_a.ipynb", "# ex01 solved")
    return folders


def _source(path: Path) -> str:
    return nbformat.read(path, as_version=4).cells[0].source


def test_the_first_run_copies_every_notebook_stamped_and_a_rerun_writes_nothing(tmp_path):
    shipped = _shipped(tmp_path / "ship")
    done = course.copy_course(tmp_path / "mine", shipped)
    mine = tmp_path / "mine"
    names = sorted(p.relative_to(mine).as_posix() for p in mine.rglob("*.ipynb"))
    assert names == sorted(
        p.relative_to(tmp_path / "ship").as_posix()
        for p in shipped["notebooks"].parent.rglob("*.ipynb")
    )
    assert len(done.copied) == 5 and not done.updated and not done.kept and bool(done)
    assert all(untouched(p) for p in mine.rglob("*.ipynb"))
    again = course.copy_course(mine, shipped)
    assert not again and not again.copied and not again.updated
    assert (mine / course.COPY_MARKER).is_file()


def test_an_update_replaces_what_the_student_left_alone_and_keeps_their_work(tmp_path):
    shipped = _shipped(tmp_path / "ship")
    mine = tmp_path / "mine"
    course.copy_course(mine, shipped)
    # The student runs the exercise (autosave writes outputs) and adds a notebook of their own.
    ex = nbformat.read(mine / "exercises" / "ex01_a.ipynb", as_version=4)
    ex.cells[1].outputs = [v4.new_output("execute_result", data={"text/plain": "1"})]
    nbformat.write(ex, mine / "exercises" / "ex01_a.ipynb")
    own = _nb(mine / "notebooks" / "scratch.ipynb", "my notes")
    edited = (mine / "exercises" / "ex01_a.ipynb").read_text(encoding="utf-8")
    # A new release: S2.1 and the exercise change, a notebook is added, one is retired.
    _nb(shipped["notebooks"] / "S2_01_a.ipynb", "# S2.1, second edition")
    _nb(shipped["exercises"] / "ex01_a.ipynb", "# ex01, fixed")
    _nb(shipped["notebooks"] / "S2_02_b.ipynb", "# S2.2")
    (shipped["solutions"] / "ex01_a.ipynb").unlink()
    done = course.copy_course(mine, shipped)
    assert _source(mine / "notebooks" / "S2_01_a.ipynb") == "# S2.1, second edition"
    assert done.updated == [mine / "notebooks" / "S2_01_a.ipynb"]
    assert done.copied == [mine / "notebooks" / "S2_02_b.ipynb"]
    assert done.kept == [mine / "exercises" / "ex01_a.ipynb"]
    assert (mine / "exercises" / "ex01_a.ipynb").read_text(encoding="utf-8") == edited
    assert done.removed == [mine / "solutions" / "ex01_a.ipynb"]
    assert not (mine / "solutions" / "ex01_a.ipynb").exists()
    assert _source(own) == "my notes"
    assert "1 updated" in done.summary(mine) and "1 of yours kept" in done.summary(mine)


def test_the_checkout_is_never_served_in_place(tmp_path, monkeypatch):
    with pytest.raises(LabkitError, match="the course labkit ships"):
        course.course_dir(REPO)
    with pytest.raises(LabkitError, match="the course labkit ships"):
        course.course_dir(REPO / "notebooks")
    # From inside the checkout the copy goes to the home folder...
    home = tmp_path / "home" / "labkit-course"
    monkeypatch.setattr(course, "DEFAULT_COURSE_DIR", home)
    monkeypatch.chdir(REPO / "notebooks")
    assert course.default_course_dir() == home.resolve()
    # ...from any other folder, beside the student.
    monkeypatch.chdir(tmp_path)
    assert course.default_course_dir() == (tmp_path / "labkit-course").resolve()


def test_a_students_folder_is_copied_printed_and_served(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LABKIT_HOST", raising=False)
    args = argparse.Namespace(host=None, port=None, no_browser=True, dir=None, lang=None)
    plan = course.plan_course(args)
    assert plan.root == (tmp_path / "labkit-course").resolve()
    assert f"--ServerApp.root_dir={plan.root}" in plan.argv
    out = capsys.readouterr().out
    assert str(plan.root) in out and "copied" in out
    for name in course.COURSE_FOLDERS:  # the index's links to exercises and solutions resolve
        assert sorted(p.name for p in (plan.root / name).glob("*.ipynb")) == sorted(
            p.name for p in (REPO / name).glob("*.ipynb")
        )
    tracked = subprocess.run(
        ["git", "ls-files", str(plan.root)], cwd=REPO, capture_output=True, text=True
    )
    assert tracked.stdout == ""  # nothing JupyterLab serves is a tracked file
    # Run again from inside the copy: it is served as it is, not copied into itself.
    monkeypatch.chdir(plan.root)
    assert course.plan_course(args).root == plan.root
    assert not (plan.root / "labkit-course").exists()


@pytest.mark.timeout(180)
def test_jupyterlab_under_labkit_course_asks_nothing_about_news(tmp_path):
    root = tmp_path / "c"
    (root / "notebooks").mkdir(parents=True)
    port = free_port()
    plan = course.plan_course(
        argparse.Namespace(host="127.0.0.1", port=port, no_browser=True, dir=str(root), lang=None)
    )
    token, env = plan.token, course.course_env(plan.host)
    with running(plan.argv, port, cwd=root, env=env, log=tmp_path / "lab.log"):
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/lab?token={token}", timeout=60)
        text = page.read().decode()
    found = re.search(
        r'<script id="jupyter-config-data" type="application/json">(.*?)</script>', text, re.S
    )
    assert found, text[:2000]
    config = json.loads(html.unescape(found.group(1)))
    # JupyterLab leaves out every plugin listed here; the news prompt is that plugin's.
    assert ANNOUNCEMENTS in config["disabledExtensions"], config["disabledExtensions"]
    assert str(course.JUPYTER_CONFIG) in env["JUPYTER_CONFIG_PATH"].split(":")
