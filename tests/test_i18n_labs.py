"""The labs, the viewer and labkit's figures in Chinese (``--lang zh``), and their fallback.

What a student sees changes language; what code uses (parameter keys, lab
names, plot keys, log fields) stays English. Without a CJK font the labels
stay English and one hint says which font to install.
"""

from __future__ import annotations

import argparse
import re
import socket
import time
from pathlib import Path

import matplotlib
import pytest

import labkit.i18n as i18n
from labkit import cli, course, labs
from labkit.controllers import DECLARED_PARAMS
from labkit.errors import LabkitError
from labkit.i18n import fonts
from labkit.labs import registry
from labkit.params.declared import declarations

matplotlib.use("Agg")

CJK = re.compile(r"[\u4e00-\u9fff]")


@pytest.fixture(autouse=True)
def _automatic_language(automatic_language):
    """The language chosen automatically, the font hint unsaid, rcParams and labs restored."""
    fonts._hint_once.cache_clear()
    with matplotlib.rc_context():  # use_cjk_font() edits rcParams: give them back
        yield
    fonts._hint_once.cache_clear()
    labs.stop_all()


def _needs_cjk_font() -> str:
    family = fonts.cjk_font()
    if family is None:
        pytest.skip("no CJK font on this machine (CI installs fonts-noto-cjk)")
    return family


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, what: str, timeout: float = 20.0) -> None:
    deadline = time.time() + timeout
    while not cond():
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


# --------------------------------------------------------------------------- the viewer


def test_a_lab_opened_in_chinese_shows_chinese_labels_and_keeps_english_keys() -> None:
    _needs_cjk_font()
    i18n.set_language("zh")
    lab = labs.open("joint-pd", port=_free_port())
    controls = lab.viewer.controls
    assert controls["pause"].label == "暂停"
    assert controls["reset"].label == "重置" and controls["push"].label == "推动"
    assert controls["reset"].hint == "R：重置到初始状态"
    kp = controls["param:kp"]
    assert kp.label == "刚度 Kp [N·m/rad]" and kp.hint == "kp: 关节刚度"
    assert CJK.search(controls["param:kp:log"].label)
    assert controls["key:space"].label == "暂停 / 继续"
    # Code, plots and the log keep the English names.
    assert lab.params.names() == ["kp", "damping_ratio", "bias_compensation", "amp", "freq"]
    assert list(lab.plots) == ["joint error [rad]", "torque [N m]"]
    assert lab.plots["joint error [rad]"].handle.title == "关节误差 [rad]"
    lab.session.set_param("kp", 200.0)  # applied between steps of the running session
    _wait(lambda: lab.params["kp"] == 200.0, "the English key to reach the session")


def test_the_pause_button_toggles_between_chinese_labels() -> None:
    _needs_cjk_font()
    i18n.set_language("zh")
    lab = labs.open("joint-pd", port=_free_port())
    lab.session.toggle_pause()
    v = lab.viewer
    _wait(lambda: v.controls["pause"].label == "继续", "the button to say 继续 (resume)")
    assert "已暂停" in v.readout.content


def test_without_a_cjk_font_the_lab_stays_english_with_one_hint(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    i18n.set_language("zh")
    monkeypatch.setattr(fonts, "cjk_font", lambda: None)
    lab = labs.open("joint-pd", port=_free_port())
    controls = lab.viewer.controls
    assert controls["pause"].label == "Pause"
    assert controls["param:kp"].label == "kp [N m/rad]"
    assert controls["param:kp"].hint == "joint stiffness"  # English hints, no key prefix
    assert lab.plots["joint error [rad]"].handle.title == "joint error [rad]"
    panel = lab.widgets()  # a second GUI: still English, no second hint
    assert panel.controls["kp"].description == "kp [N m/rad]"
    err = capsys.readouterr().err
    assert err.count("fonts-noto-cjk") == 1, err
    assert not CJK.search(controls["pause"].label)


def test_english_labels_are_unchanged() -> None:
    lab = labs.open("opspace", serve=False)
    p = lab.params.spec("pos_stiffness")
    assert p.label == "pos_stiffness [N/m]" and p.hint == "translational task stiffness"
    assert lab.params.spec("damping_ratio").hint == "K_d = 2 ζ √K_p (critical for unit Λ)"


def test_the_notebook_panel_speaks_the_notebooks_language() -> None:
    _needs_cjk_font()
    i18n.set_language("zh")
    lab = labs.open("impedance-push", serve=False)
    panel = lab.widgets()
    assert panel.controls["push_force"].description == "推力 [N]"
    assert panel.controls["push_force"].tooltip == "push_force: “推动”按钮施加的力"
    assert panel.controls["bias_compensation"].description == "偏置力补偿"


def test_mpc_sliders_name_their_planners_in_chinese() -> None:
    _needs_cjk_font()
    i18n.set_language("zh")
    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner="sampling")
    n = lab.params.spec("n_samples")
    assert n.label == "采样数"
    assert n.hint.startswith(
        "n_samples: 每次迭代的前向仿真 (rollout) 次数；由 cem, mppi, sampling 使用"
    )
    assert lab.params.spec("w_vertical").label == "权重：竖直"
    assert lab.params.spec("p_goal").label == "任务参数：目标位置"
    assert "w_vertical" in lab.params  # the key is still the English name


def test_every_label_the_labs_show_is_in_the_catalogue() -> None:
    """Parameter names, hints and plot titles come from data, so the literal scan misses them."""
    from labkit.mpc import planners, tasks

    zh = i18n.catalogue("zh")
    missing: set[str] = set()
    for name in registry.names():
        if name == "mpc":
            continue
        spec = registry.entry(name).build()
        for p in spec.session.params:
            missing |= {s for s in (p.name, p.doc) if s and s not in zh}
        missing |= {pl.title for pl in spec.view.plots if pl.title not in zh}
    for cls in DECLARED_PARAMS:  # every controller parameter, on a slider or not
        for name, decl in declarations(cls).items():
            missing |= {s for s in (name, decl.doc) if s and s not in zh}
    for cls in planners.PLANNERS.values():
        for t in cls.tunables:
            missing |= {s for s in (t.name, t.doc) if s not in zh}
    for name in ("planner", "plan", "action", "task parameter", "cost", "actions", "total"):
        missing |= {name} - set(zh)
    for task in tasks.names():
        missing |= set(tasks.make(task).term_names) - set(zh)
    replay = ("speed", "t", "loop", "playback speed", "timeline: drag to seek")
    missing |= set(replay) - set(zh)  # the replay viewer's controls
    assert not missing, f"add these to labkit/i18n/zh/labs.json: {sorted(missing)}"


# --------------------------------------------------------------------------- the CLI


def test_lang_is_an_option_of_lab_and_course_and_a_bad_one_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    parser = cli.build_parser()
    assert parser.parse_args(["lab", "joint-pd", "--lang", "zh"]).lang == "zh"
    assert parser.parse_args(["course", "--lang", "en"]).lang == "en"
    for argv in (["lab", "joint-pd", "--lang", "fr"], ["course", "--lang", "ZH-cn"]):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2
        assert "--lang: invalid choice" in capsys.readouterr().err


def test_labkit_lab_lang_zh_sets_the_language() -> None:
    assert cli.main(["lab", "joint-pd", "--headless", "--duration", "0.01", "--lang", "zh"]) == 0
    assert i18n.language() == "zh"


def _course_args(root: Path, lang: str | None) -> argparse.Namespace:
    return argparse.Namespace(host=None, port=None, no_browser=True, dir=str(root), lang=lang)


def _shipped(tmp_path: Path, *, chinese: bool) -> dict[str, Path]:
    folders = {name: tmp_path / f"_{name}" for name in course.COURSE_FOLDERS}
    (folders["notebooks"] / "zh").mkdir(parents=True)
    (folders["notebooks"] / course.INDEX_NOTEBOOK).write_text("{}")
    if chinese:
        (folders["notebooks"] / "zh" / course.INDEX_NOTEBOOK).write_text("{}")
    return folders


def test_course_lang_zh_opens_the_chinese_index(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("LABKIT_HOST", raising=False)
    shipped = _shipped(tmp_path, chinese=True)
    monkeypatch.setattr(course, "shipped_course", lambda: shipped)
    plan = course.plan_course(_course_args(tmp_path / "mine", "zh"))
    index = "notebooks/zh/00_index.ipynb"
    assert (plan.root / index).is_file()  # zh/ is copied too
    assert plan.index == index
    assert plan.url.startswith(f"http://127.0.0.1:{plan.port}/lab/tree/{index}?token=")
    assert f"--LabApp.default_url=/lab/tree/{index}" in plan.argv
    # The server is not told the language: English notebooks stay English.
    assert not any("LABKIT_LANG" in a for a in plan.argv)
    english = course.plan_course(_course_args(tmp_path / "mine", None))
    assert "/lab/tree/notebooks/00_index.ipynb?token=" in english.url


def test_course_lang_zh_without_the_chinese_edition_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    shipped = _shipped(tmp_path, chinese=False)
    monkeypatch.setattr(course, "shipped_course", lambda: shipped)
    with pytest.raises(LabkitError, match="Chinese edition is missing: no notebooks/zh/00_index"):
        course.plan_course(_course_args(tmp_path / "mine", "zh"))


# --------------------------------------------------------------------------- figures


@pytest.fixture(scope="module")
def episode_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    lab = labs.open("joint-pd", serve=False, log=True)
    try:
        lab.session.push("link7", magnitude=20.0, direction=(0.0, 1.0, 0.0), duration=0.05)
        lab.run(0.3)
        return lab.save_log(tmp_path_factory.mktemp("log") / "episode.npz")
    finally:
        lab.stop()


def _missing_glyphs(fig) -> list[str]:
    """Characters of the figure's texts that the font matplotlib picked for them lacks."""
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font
    from matplotlib.text import Text

    fig.canvas.draw()  # lay out (and so resolve) every text
    missing = []
    for text in fig.findobj(Text):
        s = text.get_text()
        if not s.strip():
            continue
        path = font_manager.findfont(text.get_fontproperties(), fallback_to_default=False)
        face = FT2Font(path)
        missing += [
            f"{ch!r} in {s!r}" for ch in set(s) if ch.strip() and not face.get_char_index(ord(ch))
        ]
    return missing


def test_a_report_figure_in_chinese_draws_every_glyph(episode_log: Path) -> None:
    import matplotlib.pyplot as plt

    from labkit.log.report import plot_episode

    _needs_cjk_font()
    i18n.set_language("zh")
    fig = plot_episode(episode_log)
    try:
        ax_e, ax_u = fig.axes
        assert ax_e.get_ylabel() == "误差" and ax_u.get_ylabel() == "控制量 ctrl"
        assert "RMS 误差" in fig.get_suptitle()
        assert _missing_glyphs(fig) == []
    finally:
        plt.close(fig)


def test_a_report_figure_without_a_cjk_font_is_english(
    episode_log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib.pyplot as plt

    from labkit.log.report import plot_episode

    i18n.set_language("zh")
    monkeypatch.setattr(fonts, "cjk_font", lambda: None)
    fig = plot_episode(episode_log)
    try:
        assert fig.axes[0].get_ylabel() == "error"
        assert not any(CJK.search(t.get_text()) for t in fig.texts)
        assert not CJK.search(fig.get_suptitle())
    finally:
        plt.close(fig)


def test_the_metrics_table_is_printed_in_the_readers_language(episode_log: Path) -> None:
    from labkit.log.format import load_log
    from labkit.log.metrics import episode_metrics
    from labkit.log.report import metrics_table

    i18n.set_language("zh")
    table = metrics_table(episode_metrics(load_log(episode_log)))
    assert "步数" in table and "控制饱和率" in table
    # Columns line up on screen: a Chinese character takes two columns.
    from labkit.log.report import _width

    values = [line for line in table.splitlines() if "  " in line]
    columns = {_width(line.rsplit("  ", 1)[0]) for line in values}
    assert len(columns) == 1, table
