"""Benchmark of labkit.mpc: ratios against references measured in the same run.

Prints

1. sampling planners (predictive sampling, MPPI, CEM): time per iteration
   over the raw ``mujoco.rollout`` time of the same N x H rollouts with the
   same thread pool size (aim <= 1.15);
2. iLQG: time per iteration over H x (one ``mjd_transitionFD`` + one
   ``mj_step``) on the same model (aim <= 1.5), for both line searches
   (``backtrack``, the default, and MJPC's ``parallel``), with the split of
   its time and the number of line-search rollouts;
3. closed-loop cart-pole swing-up real-time factor (sim s / wall s) with
   synchronous planning at 50 Hz (``simulate``, free-running: the speed the
   deterministic mode could reach), predictive sampling with N = 10, 64,
   128, 256 and iLQG;
4. the MPC lab as a student runs it (``labs.open("mpc", planner="sampling")``
   with its default settings but ``n_samples``, paced at speed 1, planning
   on the background thread): the closed-loop RTF for N = 10, 64, 128, 256
   over the RTF of the same lab with planning and action off (physics only),
   both measured in this run, with the plans per second, the late-plan
   waits and the policy's lag at the end (docs/decisions.md).

Measured 2026-12-17 on the shared 2-core machine, *not quiet* (load average
2.0-2.4 from other jobs; one rollout thread), section 4: physics-only RTF
1.004; N = 10: RTF 0.996 (0.99 of the reference, 50 plans/s, no late wait);
N = 64: 0.93; N = 128: 0.49 (113 ms per plan); N = 256: 0.25. Synchronous
planning in the same minute (section 3, ``--quick``): N = 10 1.93, N = 128
0.13 (155 ms per plan). Under that load a 128-sample plan takes 4-6 times
its quiet-machine time (the issue's quiet figure, RTF 0.78 synchronous on one
thread, means about 25 ms per plan), beyond the 100 ms late-plan bound;
RTF >= 1 at N = 128 on a quiet 2-core machine is expected from those
figures (plans 4 times faster than the bound) but was not measured.

Usage: ``python bench/mpc.py [--threads T] [--repeats R] [--quick] [--only SECTION]``
(sections: sampling, ilqg, closed-loop, lab).
Timings are the best of interleaved repeats (the machine is shared, so load
comes in bursts; the minimum estimates the uncontended time of each side).
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from labkit import labs, models
from labkit.mpc import Agent, planners, simulate, tasks
from labkit.mpc.dynamics import FULL, default_threads


def _paired(ref, fn, repeats: int) -> tuple[float, float]:
    """Best-of-``repeats`` times of ``ref`` and ``fn``, run alternately.

    The machine is shared: load comes in bursts, so the minimum over
    alternating runs estimates each side's uncontended time best.
    """
    ref()
    fn()
    r, p = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        ref()
        r.append(time.perf_counter() - t)
        t = time.perf_counter()
        fn()
        p.append(time.perf_counter() - t)
    return min(r), min(p)


def bench_sampling(threads: int, repeats: int, sizes) -> None:
    print(f"\n== sampling planners vs raw mujoco.rollout (cartpole, H = 100, {threads} threads)")
    print(f"{'planner':>9} {'N':>5} {'raw ms':>8} {'iter ms':>8} {'ratio':>6}")
    task = tasks.make("cartpole-swingup")
    model = task.model
    x0 = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, task.make_data(), x0, FULL)
    pool = mj_rollout.Rollout(nthread=threads if threads > 1 else 0)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    for name in ("sampling", "mppi", "cem"):
        for N in sizes:
            pl = planners.make(name, task, nthread=threads, seed=0, n_samples=N, horizon=1.0)
            H = pl.steps
            U = np.random.default_rng(0).uniform(-1, 1, (N, H, model.nu))
            st = np.empty((N, H, x0.size))
            sd = np.empty((N, H, model.nsensordata))

            def raw(U=U, st=st, sd=sd):
                pool.rollout(model, datas, x0[None], U, state=st, sensordata=sd)

            def it(pl=pl):
                pl.iterate(x0, 0.0)

            r, p = _paired(raw, it, repeats)
            print(f"{name:>9} {N:>5} {r * 1e3:8.2f} {p * 1e3:8.2f} {p / r:6.2f}")
            pl.close()
    pool.close()


def _ilqg_reference(model: mujoco.MjModel, H: int, x0: np.ndarray) -> float:
    """Seconds for H x (one mjd_transitionFD + one mj_step)."""
    d = mujoco.MjData(model)
    mujoco.mj_setState(model, d, x0, FULL)
    nx = 2 * model.nv + model.na
    A, B = np.zeros((nx, nx)), np.zeros((nx, model.nu))
    t = time.perf_counter()
    for _ in range(H):
        mujoco.mjd_transitionFD(model, d, 1e-6, 0, A, B, None, None)
        mujoco.mj_step(model, d)
    return time.perf_counter() - t


def _ilqg_rows(pl, task, x0, H, repeats):
    """Best times of (a) the second iteration after a reset (a step is taken) and
    (b) repeated iterations from the same state (converging, then converged)."""
    ref, work, conv = [], None, None
    for _ in range(repeats):  # alternate with the reference; keep the best of each
        ref.append(_ilqg_reference(task.model, H, x0))
        pl.reset()
        pl.iterate(x0, 0.0)
        t = time.perf_counter()
        s = pl.iterate(x0, 0.0).stats
        dt = time.perf_counter() - t
        if work is None or dt < work[0]:
            work = (dt, s)
    for _ in range(repeats):
        t = time.perf_counter()
        s = pl.iterate(x0, 0.0).stats
        dt = time.perf_counter() - t
        if conv is None or dt < conv[0]:
            conv = (dt, s)
    return min(ref), work, conv


def bench_ilqg(threads: int, repeats: int) -> None:
    print(f"\n== iLQG vs H x (mjd_transitionFD + mj_step) ({threads} threads)")
    print(
        "   'step': 2nd iteration after a reset (a step is accepted); 'repeat': iterating"
        " from the same state (as MPC converges; a converged iteration skips the search)"
    )
    print(
        f"{'task':>17} {'line search':>11} {'H':>4} {'ref ms':>7} {'regime':>7} "
        f"{'iter ms':>8} {'ratio':>6} {'tries':>5}   split (ms)"
    )
    names = ["cartpole-swingup", "particle"]
    if "panda" in models.BUILTIN:
        names.append("panda-reach")
    for name in names:
        for ls in ("backtrack", "parallel"):
            task = tasks.make(name)
            pl = planners.make("ilqg", task, nthread=threads, seed=0, line_search=ls)
            x0 = pl.sim.state_of(task.model, task.make_data())
            H = pl.steps
            r, work, conv = _ilqg_rows(pl, task, x0, H, repeats)
            for regime, (p, s) in (("step", work), ("repeat", conv)):
                parts = " ".join(f"{k}={v * 1e3:.2f}" for k, v in s.times.items() if k != "total")
                print(
                    f"{name:>17} {ls:>11} {H:>4} {r * 1e3:7.2f} {regime:>7} {p * 1e3:8.2f} "
                    f"{p / r:6.2f} {s.extra['rollouts']:>5}   {parts}"
                )
            pl.close()


def bench_closed_loop(threads: int, duration: float, sizes) -> None:
    print(
        f"\n== closed-loop cartpole swing-up, planning at 50 Hz, {duration:g} s sim, "
        f"{threads} threads"
    )
    print(f"{'planner':>9} {'N':>5} {'RTF':>6} {'plan ms':>8}  real time?  upright at end?")
    configs = [("sampling", {"n_samples": N}) for N in sizes] + [("ilqg", {})]
    for name, kw in configs:
        with Agent(
            "cartpole-swingup", name, nthread=threads, seed=0, plan_period=0.02, **kw
        ) as agent:
            run = simulate(agent, duration)
        plan_ms = run.plan_wall / max(len(run.plan_stats), 1) * 1e3
        up = abs(np.arctan2(np.sin(run.qpos[-1, 1]), np.cos(run.qpos[-1, 1]))) < 0.1
        rtf = run.realtime_factor
        label = kw.get("n_samples", "-")
        print(
            f"{name:>9} {label:>5} {rtf:6.2f} {plan_ms:8.2f}  "
            f"{'yes' if rtf >= 1 else 'no':>10}  {'yes' if up else 'no':>13}"
        )


def _lab_run(n_samples: int | None, wall: float) -> dict:
    """Serve-free paced run of the MPC lab for ``wall`` seconds; what it reached.

    ``n_samples=None``: the physics-only reference (plan and action off).
    """
    lab = labs.open("mpc", serve=False, planner="sampling", planning="background")
    try:
        s = lab.session
        bg = lab.spec.session.policy.background
        if n_samples is None:
            s.set_param("plan", False)
            s.set_param("action", False)
        else:
            s.set_param("n_samples", n_samples)
        s.start()
        time.sleep(0.5)  # the first plan and the pacing settle
        sim0, w0, plans0, waits0 = s.time, time.perf_counter(), bg.plans, bg.late_waits
        time.sleep(wall)
        sim1, w1 = s.time, time.perf_counter()
        s.stop()
        theta = float(s.snapshot().qpos[1])
        pub = bg.published
        return {
            "rtf": (sim1 - sim0) / (w1 - w0),
            "plans_per_s": (bg.plans - plans0) / (w1 - w0),
            "waits": bg.late_waits - waits0,
            "lag_ms": 1e3 * bg.lag,
            "plan_ms": 0.0 if pub is None else 1e3 * pub.stats.times.get("total", 0.0),
            "up": abs(np.arctan2(np.sin(theta), np.cos(theta))) < 0.1,
            "error": s.error,
        }
    finally:
        lab.stop()


def bench_lab(wall: float, sizes) -> None:
    print(
        f"\n== the MPC lab (sampling, default settings, 50 Hz planning, paced at speed 1, "
        f"background planning, {default_threads()} rollout thread(s)), {wall:g} s wall each"
    )
    ref0 = _lab_run(None, wall)["rtf"]
    rows = [(N, _lab_run(N, wall)) for N in sizes]
    ref = max(ref0, _lab_run(None, wall)["rtf"])  # the reference before and after: the best
    print(f"   physics-only reference RTF {ref:.3f} (before {ref0:.3f})")
    print(
        f"{'N':>5} {'RTF':>6} {'/ ref':>6} {'plans/s':>8} {'plan ms':>8} {'waits':>6} "
        f"{'lag ms':>7}  upright at end?"
    )
    for N, r in rows:
        print(
            f"{N:>5} {r['rtf']:6.3f} {r['rtf'] / ref:6.3f} {r['plans_per_s']:8.1f} "
            f"{r['plan_ms']:8.1f} {r['waits']:>6} {r['lag_ms']:7.1f}  "
            f"{'yes' if r['up'] else 'no'}{'  ' + r['error'] if r['error'] else ''}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=default_threads())
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="fewer sizes and a shorter run")
    ap.add_argument(
        "--only", choices=("sampling", "ilqg", "closed-loop", "lab"), help="one section"
    )
    a = ap.parse_args()
    sizes = (10, 64) if a.quick else (10, 64, 128)
    loop_sizes = (10, 128) if a.quick else (10, 64, 128, 256)
    print(f"mujoco {mujoco.__version__}; threads {a.threads}")
    if a.only in (None, "sampling"):
        bench_sampling(a.threads, a.repeats, sizes)
    if a.only in (None, "ilqg"):
        bench_ilqg(a.threads, a.repeats)
    if a.only in (None, "closed-loop"):
        bench_closed_loop(a.threads, 2.0 if a.quick else 5.0, loop_sizes)
    if a.only in (None, "lab"):
        bench_lab(2.0 if a.quick else 5.0, loop_sizes)


if __name__ == "__main__":
    main()
