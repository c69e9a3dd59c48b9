"""Headless clients of a labkit viewer, for benchmarks, tests and scripts.

* :class:`HeadlessClient` is a bare viser websocket client that drains every
  message, so a server sees a real connected client without a browser.
* :data:`CHROMIUM` and :data:`CHROMIUM_ARGS` launch Debian's chromium
  headless (through Playwright) on a machine with a closed network: the
  background-networking flags keep it from dialling out at start.
"""

from __future__ import annotations

import os
import threading

import viser

#: The chromium executable (``LABKIT_CHROMIUM`` overrides Debian's path).
CHROMIUM = os.environ.get("LABKIT_CHROMIUM", "/usr/bin/chromium")

#: Flags for a headless, sandbox-free chromium that stays off the network.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


class HeadlessClient:
    """A viser client that connects on loopback and reads every message.

    Parameters
    ----------
    port
        The viewer's port (``lab.viewer.port``).

    Attributes
    ----------
    messages, bytes
        Messages and bytes received so far.
    """

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect

        # viser speaks one subprotocol per release; a mismatch is refused.
        self.ws = connect(
            f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None
        )
        self.messages = 0
        self.bytes = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name="labkit-headless")
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server closed the connection
                return
            self.messages += 1
            self.bytes += len(msg)

    def close(self) -> None:
        """Disconnect and join the reader thread."""
        self._stop.set()
        self.ws.close()
        self.thread.join(2)
