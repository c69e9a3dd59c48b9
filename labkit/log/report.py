"""Reports: a metrics table, a figure with events on the time axis, comparisons."""

from __future__ import annotations

import math
import unicodedata
from pathlib import Path
from typing import Any

import numpy as np

from labkit.i18n import t
from labkit.i18n.fonts import tl, use_cjk_font
from labkit.log.format import EpisodeLog, load_log
from labkit.log.metrics import episode_metrics

#: (metric key, English label, format); the label is translated when a table is printed.
_ROWS = [
    ("steps", "steps", "{:d}"),
    ("duration", "duration [s]", "{:.3f}"),
    ("error_key", "error signal", "{}"),
    ("rms_error", "RMS error", "{:.4g}"),
    ("peak_error", "peak error", "{:.4g}"),
    ("saturation_rate", "saturation rate", "{:.2%}"),
    ("hf_energy", "HF energy (RMS du)", "{:.4g}"),
    ("pushes", "pushes", "{:d}"),
    ("recovery_time", "mean recovery [s]", "{:.3f}"),
    ("contact_anomalies", "contact anomalies", "{:d}"),
    ("max_penetration", "max penetration [m]", "{:.4g}"),
]


def _fmt(fmt: str, v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "n/a" if math.isnan(v) else "never"
    try:
        return fmt.format(v)
    except (ValueError, TypeError):
        return str(v)


def _width(text: str) -> int:
    """Columns ``text`` takes in a terminal (a Chinese character takes two)."""
    return sum(2 if unicodedata.east_asian_width(ch) in "WF" else 1 for ch in text)


def _pad(text: str, width: int) -> str:
    return text + " " * max(0, width - _width(text))


def _labels() -> list[tuple[str, str, str]]:
    """:data:`_ROWS` with each label in the reader's language (printed text needs no font)."""
    return [(key, t(label), fmt) for key, label, fmt in _ROWS]


def _as_log(log: EpisodeLog | str | Path) -> EpisodeLog:
    return log if isinstance(log, EpisodeLog) else load_log(log)


def metrics_table(metrics: dict[str, Any], title: str = "") -> str:
    """A two-column text table of :func:`episode_metrics` output."""
    lines = [title] if title else []
    rows = _labels()
    width = max(_width(label) for _, label, _ in rows)
    for key, label, fmt in rows:
        if key in metrics:
            lines.append(f"{_pad(label, width)}  {_fmt(fmt, metrics[key])}")
    if metrics.get("error_key") is None:
        lines.append(
            t(
                "(no error signal: log one with {example}; its name must contain 'err')",
                example="Session(quantities=lambda m, d: {'ee_error': ...})",
            )
        )
    return "\n".join(lines)


def compare(
    a: EpisodeLog | str | Path,
    b: EpisodeLog | str | Path,
    *,
    names: tuple[str, str] = ("A", "B"),
    **kw: Any,
) -> str:
    """Side-by-side metrics of two episodes (for before/after a tuning change)."""
    ma, mb = episode_metrics(_as_log(a), **kw), episode_metrics(_as_log(b), **kw)
    rows = _labels()
    width = max(_width(label) for _, label, _ in rows)
    lines = [f"{_pad(t('metric'), width)}  {names[0]:>14}  {names[1]:>14}"]
    for key, label, fmt in rows:
        if key in ma or key in mb:
            va, vb = _fmt(fmt, ma.get(key)), _fmt(fmt, mb.get(key))
            lines.append(f"{_pad(label, width)}  {va:>14}  {vb:>14}")
    return "\n".join(lines)


def plot_episode(
    log: EpisodeLog | str | Path,
    path: str | Path | None = None,
    *,
    error: str | None = None,
) -> Any:
    """Figure: tracking error, controls with their limits, events marked on the time axis.

    Returns the matplotlib figure; saves it when ``path`` is given.
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    use_cjk_font()  # a Chinese figure needs a font with the glyphs (else tl() keeps English)
    lg = _as_log(log)
    m = episode_metrics(lg, error=error)
    t = lg.clock  # sim time, continued across resets
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    ax_e, ax_u = axes
    key = m["error_key"]
    if key is not None:
        e = lg.quantities()[key]
        n = np.abs(e) if e.ndim == 1 else np.linalg.norm(e.reshape(len(e), -1), axis=1)
        ax_e.plot(t, n, lw=1.2, label=f"||{key}||")
        ax_e.set_ylabel(tl("error"))
        ax_e.legend(loc="upper right")
    else:
        ax_e.text(0.5, 0.5, tl("no error signal logged"), ha="center", transform=ax_e.transAxes)
    names = lg.meta.get("actuator_names") or [f"u{i}" for i in range(lg.ctrl.shape[1])]
    rng = lg.meta.get("ctrl_range") or []
    for i in range(lg.ctrl.shape[1]):
        (line,) = ax_u.plot(t, lg.ctrl[:, i], lw=1.0, label=names[i] or f"u{i}")
        if i < len(rng) and rng[i] is not None:
            for lim in rng[i]:
                ax_u.axhline(lim, color=line.get_color(), ls="--", lw=0.8, alpha=0.7)
    ax_u.set_ylabel(tl("ctrl"))
    ax_u.set_xlabel(tl("episode time [s] (sim time, continued across resets)"))
    if lg.ctrl.shape[1] <= 8:
        ax_u.legend(loc="upper right", fontsize="small")
    colors = {
        "push": "red",
        "push_joint": "red",
        "param": "green",
        "mocap": "purple",
        "reset": "black",
        "pause": "gray",
        "error": "orange",
    }
    labels: dict[float, list[str]] = {}
    for ev in lg.events:
        kind = ev.get("kind")
        if kind in ("resume", "step", "pause"):
            continue
        x = lg.event_clock(ev)
        c = colors.get(kind, "gray")
        for ax in axes:
            ax.axvline(x, color=c, lw=0.8, alpha=0.6)
        labels.setdefault(x, []).append(kind if ev.get("name") is None else f"{kind}:{ev['name']}")
    for x, names_at in labels.items():  # one label per instant, however many events
        text = ", ".join(names_at[:3]) + (f" +{len(names_at) - 3}" if len(names_at) > 3 else "")
        ax_e.annotate(
            text, (x, 1.0), xycoords=("data", "axes fraction"), rotation=90, va="top", fontsize=7
        )
    title = lg.meta.get("lab") or lg.meta.get("model") or tl("episode")
    fig.suptitle(
        tl(
            "{title}: RMS error {rms}, saturation {saturation}",
            title=title,
            rms=_fmt("{:.4g}", m["rms_error"]),
            saturation=_fmt("{:.1%}", m["saturation_rate"]),
        )
    )
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_compare(
    a: EpisodeLog | str | Path,
    b: EpisodeLog | str | Path,
    path: str | Path | None = None,
    *,
    names: tuple[str, str] = ("A", "B"),
    error: str | None = None,
) -> Any:
    """Overlay two episodes: error norm and controls on a shared time axis.

    Returns the matplotlib figure; saves it when ``path`` is given.
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    use_cjk_font()
    logs = (_as_log(a), _as_log(b))
    fig, (ax_e, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for lg, name, style in zip(logs, names, ("-", "--"), strict=True):
        key = error or episode_metrics(lg)["error_key"]
        if key is not None:
            e = lg.quantities()[key]
            n = np.abs(e) if e.ndim == 1 else np.linalg.norm(e.reshape(len(e), -1), axis=1)
            ax_e.plot(lg.clock, n, style, lw=1.2, label=f"{name}: ||{key}||")
        for i in range(lg.ctrl.shape[1]):
            ax_u.plot(lg.clock, lg.ctrl[:, i], style, lw=1.0, label=f"{name}: u{i}")
    ax_e.set_ylabel(tl("error"))
    ax_u.set_ylabel(tl("ctrl"))
    ax_u.set_xlabel(tl("episode time [s]"))
    ax_e.legend(loc="upper right", fontsize="small")
    if sum(lg.ctrl.shape[1] for lg in logs) <= 8:
        ax_u.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
