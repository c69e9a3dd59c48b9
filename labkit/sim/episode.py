"""The session's logger tap: attach an episode logger, copy the episode out safely."""

from __future__ import annotations

import threading
from typing import Any

from labkit.errors import LabkitError
from labkit.sim.commands import Command
from labkit.sim.validate import check_timeout


class EpisodeTap:
    """Logging methods of :class:`labkit.sim.Session` (mixed into it).

    The logger records inside the step (see :mod:`labkit.sim.stepper`);
    these methods attach it and take consistent copies of what it holds.
    """

    def attach_logger(self, logger: Any) -> Any:
        """Tap ``logger`` (an :class:`labkit.log.EpisodeLogger`) into the loop.

        It starts recording from the current state.
        """
        with self._run_lock:  # type: ignore[attr-defined]
            self.logger = logger
            logger.begin(self)
        return logger

    def save_log(self, path: Any) -> Any:
        """Write the attached logger's episode to ``path`` (.npz); return the path."""
        if self.logger is None:
            raise LabkitError("this session has no logger; create it with log=True")
        from labkit.log.format import save_log

        # A consistent copy taken between steps; compressed outside the loop.
        return save_log(self.episode(), path)

    def episode(self, timeout: float = 10.0) -> Any:
        """The episode recorded so far, as a :class:`labkit.log.EpisodeLog` of copies.

        Safe while the session runs: the copy is then taken by the simulation
        thread between two steps (through the command queue, without an
        event), so no array is read while ``MjData`` changes. Not running, it
        is taken in the caller's thread under the loop's lock.

        Parameters
        ----------
        timeout
            Wall seconds to wait for a running loop to take the copy.

        Raises
        ------
        LabkitError
            The session records no episode (create it with ``log=True``, or
            :meth:`attach_logger`), or a running loop did not take the copy
            within ``timeout`` (a blocked policy or callback).
        """
        logger = self.logger
        if logger is None:
            raise LabkitError(
                "this session records no episode; create it with log=True "
                "(labkit.labs.open(name, log=True)) or call attach_logger(EpisodeLogger()) first"
            )
        timeout = check_timeout(timeout)
        if self.running and threading.current_thread() is not self._thread:  # type: ignore[attr-defined]
            box: dict[str, Any] = {}

            def take() -> None:
                try:
                    box["log"] = logger.to_log(self)
                except BaseException as exc:  # re-raised in the caller's thread
                    box["error"] = exc

            cid = self._post(Command("sync", fn=take))  # type: ignore[attr-defined]
            if not self.wait_applied(cid, timeout=timeout):  # type: ignore[attr-defined]
                raise LabkitError(
                    f"the simulation thread did not copy the episode within {timeout} s; "
                    f"a policy or callback is probably blocked (or pass a larger timeout)"
                )
            if "error" in box:
                raise box["error"]
            if "log" in box:
                return box["log"]
        with self._run_lock:  # type: ignore[attr-defined]
            return logger.to_log(self)

    logger: Any
    running: bool
