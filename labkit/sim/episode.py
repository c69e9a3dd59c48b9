"""The session's logger tap: attach an episode logger, copy the episode out safely.

The logger records inside the step (see :mod:`labkit.sim.stepper`); these
functions (behind :meth:`Session.attach_logger`, :meth:`Session.episode`
and :meth:`Session.save_log`) attach it and take consistent copies of what
it holds.
"""

from __future__ import annotations

import threading
from typing import Any

from labkit.errors import LabkitError
from labkit.sim.commands import Sync
from labkit.sim.validate import check_timeout


def attach_logger(session: Any, logger: Any) -> Any:
    """Tap ``logger`` (an :class:`labkit.log.EpisodeLogger`) into ``session``'s loop.

    It starts recording from the current state.
    """
    with session.loop.run_lock:
        session.stepper.logger = logger
        logger.begin(session)
    return logger


def save_log(session: Any, path: Any) -> Any:
    """Write the attached logger's episode to ``path`` (.npz); return the path."""
    if session.stepper.logger is None:
        raise LabkitError("this session has no logger; create it with log=True")
    from labkit.log.format import save_log as write

    # A consistent copy taken between steps; compressed outside the loop.
    return write(episode(session), path)


def episode(session: Any, timeout: float = 10.0) -> Any:
    """The episode recorded so far, as a :class:`labkit.log.EpisodeLog` of copies.

    Safe while the session runs: the copy is then taken by the simulation
    thread between two steps (through the command queue, without an
    event), so no array is read while ``MjData`` changes. Not running, it
    is taken in the caller's thread under the loop's lock.

    Parameters
    ----------
    session
        The :class:`labkit.sim.Session` whose logger holds the episode.
    timeout
        Wall seconds to wait for a running loop to take the copy.

    Raises
    ------
    LabkitError
        The session records no episode (create it with ``log=True``, or
        :meth:`Session.attach_logger`), or a running loop did not take the
        copy within ``timeout`` (a blocked policy or callback).
    """
    logger = session.stepper.logger
    if logger is None:
        raise LabkitError(
            "this session records no episode; create it with log=True "
            "(labkit.labs.open(name, log=True)) or call attach_logger(EpisodeLogger()) first"
        )
    timeout = check_timeout(timeout)
    if session.running and threading.current_thread() is not session.loop.thread:
        box: dict[str, Any] = {}

        def take() -> None:
            try:
                box["log"] = logger.to_log(session)
            except BaseException as exc:  # re-raised in the caller's thread
                box["error"] = exc

        cid = session.post(Sync(take))
        if not session.wait_applied(cid, timeout=timeout):
            raise LabkitError(
                f"the simulation thread did not copy the episode within {timeout} s; "
                f"a policy or callback is probably blocked (or pass a larger timeout)"
            )
        if "error" in box:
            raise box["error"]
        if "log" in box:
            return box["log"]
    with session.loop.run_lock:
        return logger.to_log(session)
