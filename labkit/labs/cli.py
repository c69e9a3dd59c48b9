"""``labkit lab ...``: list, serve, run headless, or open MuJoCo's native viewer."""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

from labkit.errors import InvalidInputError, LabkitError
from labkit.i18n import set_language, t
from labkit.labs import registry
from labkit.labs.lab import open as open_lab


def _say(msg: str) -> None:
    print(msg, flush=True)


def lab_main(args: Any) -> int:
    """Run ``labkit lab`` with parsed ``args`` (see :func:`labkit.cli.build_parser`).

    Returns
    -------
    int
        0 on success, 2 on bad input (with a one-line reason on stderr).
    """

    lang = getattr(args, "lang", None)
    if lang is not None:  # the lab's labels (and what it prints) in this language
        set_language(lang)
    if getattr(args, "list", False):
        names = registry.names()
        width = max(len(n) for n in names)
        for n in names:
            _say(f"{n:<{width}}  {registry.LABS[n].doc}")
        return 0
    name = getattr(args, "name", None)
    if not name:
        raise InvalidInputError(
            "name a lab, e.g. `labkit lab opspace`; `labkit lab --list` lists them"
        )
    entry = registry.entry(name)  # unknown name -> UnknownNameError listing the labs
    options = {k: getattr(args, k, None) for k in ("task", "planner")}
    options = {k: v for k, v in options.items() if v is not None}
    bad = set(options) - set(entry.options)
    if bad:
        opt = ", ".join(f"--{k}" for k in sorted(bad))
        raise InvalidInputError(f"lab {name!r} takes no {opt} (only the mpc lab does)")
    duration = getattr(args, "duration", None)
    if duration is not None and (not math.isfinite(duration) or duration <= 0):
        raise InvalidInputError(f"--duration must be a positive number of seconds, got {duration}")
    seed = int(getattr(args, "seed", 0) or 0)
    log_path = getattr(args, "log", None)
    control_dt = getattr(args, "control_dt", None)
    if control_dt is not None:  # validated (with the lab's timestep) by labs.open
        options["control_dt"] = control_dt
    if getattr(args, "native", False):
        return _native(name, options, seed)
    if getattr(args, "headless", False):
        return _headless(name, options, duration, log_path, seed)
    return _serve(name, options, duration, log_path, seed, args)


def _headless(
    name: str, options: dict[str, Any], duration: float | None, log_path: str | None, seed: int
) -> int:
    from labkit.fast import pick

    seconds = duration if duration is not None else pick(full=5.0, fast=0.5)
    lab = open_lab(name, serve=False, seed=seed, log=log_path is not None, **options)
    try:
        t0 = time.perf_counter()
        lab.run(seconds)
        wall = time.perf_counter() - t0
        s = lab.session
        msg = t(
            "{name}: simulated {sim:.3f} s in {wall:.2f} s wall",
            name=name,
            sim=s.snapshot().time,
            wall=wall,
        )
        if s.error:
            msg += t("; error: {error}", error=s.error)
        if log_path is not None:
            path = lab.save_log(log_path)
            msg += t("; log written to {path}", path=path)
        _say(msg)
        return 1 if s.error else 0
    finally:
        lab.stop()


def _serve(
    name: str,
    options: dict[str, Any],
    duration: float | None,
    log_path: str | None,
    seed: int,
    args: Any,
) -> int:

    try:
        lab = open_lab(
            name,
            host=getattr(args, "host", None),
            port=getattr(args, "port", None),
            seed=seed,
            log=log_path is not None,
            **options,
        )
    except OSError as exc:
        raise LabkitError(f"could not start the viewer server: {exc}") from exc
    _say(t("labkit lab {name}: open {url} in a browser (Ctrl-C to stop)", name=name, url=lab.url))
    s = lab.session
    failed = False
    try:
        while duration is None or s.time < duration:
            # A timed run whose simulation failed (and paused) would never reach
            # its duration: stop with the reason instead of waiting forever.
            if duration is not None and s.error and s.paused:
                failed = True
                _say(
                    t(
                        "{name}: stopped at t = {time:.3f} s; error: {error}",
                        name=name,
                        time=s.time,
                        error=s.error,
                    )
                )
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        _say(t("stopping"))
    finally:
        lab.stop()
        if log_path is not None:
            _say(t("log written to {path}", path=lab.save_log(log_path)))
    return 1 if failed else 0


def _native(name: str, options: dict[str, Any], seed: int) -> int:
    """MuJoCo's desktop viewer with the chapter's keys (space r [ ] . p)."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise LabkitError(
            "--native needs a desktop display (DISPLAY is not set); run `labkit lab "
            f"{name}` and open the printed URL in a browser instead"
        )
    import mujoco.viewer

    lab = open_lab(name, serve=False, seed=seed, **options)
    s, spec = lab.session, lab.spec
    ui = {"paused": False, "step": 0, "reset": False, "push": False, "gain": 1.0}

    def key(keycode: int) -> None:
        # Runs on the viewer's thread: only flip flags (the chapter's UiState);
        # the loop below, the one thread that touches MjData, acts on them.
        try:
            k = chr(keycode).lower()
        except ValueError:
            return
        if k == " ":
            ui["paused"] = not ui["paused"]
        elif k == "r":
            ui["reset"] = True
        elif k == ".":
            ui["step"] += 1
        elif k == "p":
            ui["push"] = True
        elif k == "]":
            ui["gain"] *= 1.1
        elif k == "[":
            ui["gain"] /= 1.1

    def handle_keys() -> None:
        if ui["reset"]:
            ui["reset"] = False
            s.reset(spec.keyframe)
        if ui["push"] and spec.push:
            ui["push"] = False
            push = dict(spec.push)
            s.push(push.pop("body"), **push)
        if ui["gain"] != 1.0 and spec.gain_param:
            factor, ui["gain"] = ui["gain"], 1.0
            p = lab.params.spec(spec.gain_param)
            v = float(lab.params[spec.gain_param]) * factor
            lo = p.low if p.low is not None else -math.inf
            hi = p.high if p.high is not None else math.inf
            s.set_param(spec.gain_param, min(max(v, lo), hi))

    frame = 1.0 / 60.0
    per_frame = max(1, round(frame / s.timestep))
    _say(
        t("{name}: MuJoCo viewer; keys: space pause, r reset, . step, p push, [ ] gain", name=name)
    )
    try:
        with mujoco.viewer.launch_passive(s.model, s.data, key_callback=key) as v:
            while v.is_running():
                t0 = time.perf_counter()
                with v.lock():
                    handle_keys()
                    if not ui["paused"]:
                        s.step_once(per_frame)
                    elif ui["step"]:
                        s.step_once(ui["step"])
                        ui["step"] = 0
                v.sync()
                time.sleep(max(0.0, frame - (time.perf_counter() - t0)))
    finally:
        lab.stop()
    return 0
