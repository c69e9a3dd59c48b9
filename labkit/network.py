"""Where servers listen: ``LABKIT_HOST`` is read here and nowhere else.

Servers bind 127.0.0.1 unless the user asks for another address (rule 5 of
docs/architecture.md).
"""

from __future__ import annotations

import os

DEFAULT_HOST = "127.0.0.1"


def bind_host(host: str | None = None) -> str:
    """The address to bind: ``host``, else ``LABKIT_HOST``, else 127.0.0.1."""
    return host or os.environ.get("LABKIT_HOST", "").strip() or DEFAULT_HOST
