"""``labkit replay`` and ``labkit report`` (argument parsing lives in labkit.cli)."""

from __future__ import annotations

import argparse
from pathlib import Path

from labkit.log.format import load_log


def replay_main(args: argparse.Namespace) -> int:
    """``labkit replay LOG --headless [--control] [--allow-model-mismatch]``.

    Run the control replay check and print it (exit 0 when bit-exact, 1 with
    the first divergence). Without ``--control`` the run also walks the
    state replay once. (With a viewer, :mod:`labkit.cli` hands the log to
    :func:`labkit.viewer.replay_log`: the viewer sits above this package.)
    """
    from labkit.log.replay import StateReplay, control_replay

    log = load_log(args.log)
    allow = bool(getattr(args, "allow_model_mismatch", False))
    if not args.control:
        rp = StateReplay(log, allow_mismatch=allow)
        n = sum(1 for _ in rp.frames(realtime=False))
        print(f"state replay: {n} frames over {rp.duration:.3f} s of sim time")
    res = control_replay(log, allow_mismatch=allow)
    print(res.message())
    return 0 if res.exact else 1


def report_main(args: argparse.Namespace) -> int:
    """``labkit report LOG [--out PNG]``: print the metrics table, write the figure."""
    from labkit.log.metrics import episode_metrics
    from labkit.log.report import metrics_table, plot_episode

    log = load_log(args.log)
    m = episode_metrics(log)
    title = f"{args.log} ({log.meta.get('lab') or log.meta.get('model')})"
    print(metrics_table(m, title=title))
    out = Path(args.out) if args.out else Path(args.log).with_suffix(".png")
    plot_episode(log, out)
    print(f"figure: {out}")
    return 0
