"""Where a viewer can be reached from, and how a notebook shows it.

Three situations (chosen by :func:`embed_mode`):

``"local"``
    Jupyter runs on the same machine as the browser: an ``IFrame`` at
    ``http://127.0.0.1:PORT/`` (the bound address; ``localhost`` for 0.0.0.0).
``"proxy"``
    JupyterHub / Binder (``JUPYTERHUB_SERVICE_PREFIX`` is set) with
    ``jupyter-server-proxy`` installed: the browser cannot reach the kernel's
    ports, but the hub proxies ``<prefix>proxy/PORT/`` (trailing slash
    matters) to them.
``"static"``
    No live server can be reached (a hosted kernel without the proxy, an
    HTML export): a recorded playback made with viser's scene serializer,
    embedded as a self-contained ``srcdoc`` iframe.

``LABKIT_EMBED`` (``local``, ``proxy`` or ``static``) overrides the guess;
``LABKIT_PROXY_PREFIX`` overrides the proxy prefix.
"""

from __future__ import annotations

import html
import importlib.util
import os

from labkit.errors import InvalidInputError
from labkit.network import bind_host

MODES = ("local", "proxy", "static")


def default_host(host: str | None = None) -> str:
    """The address servers bind: ``host``, else ``LABKIT_HOST``, else 127.0.0.1."""
    return bind_host(host)


def check_bindable(host: str, port: int | None = None) -> None:
    """Raise a clear error unless this machine can listen on ``host`` (and ``port``).

    viser retries a failing bind forever; checking first turns a typo in
    ``--host`` into a one-line error instead of a hang.
    """
    import socket

    from labkit.errors import LabkitError

    try:
        infos = socket.getaddrinfo(host, port or 0, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise LabkitError(f"cannot resolve host {host!r} ({exc}); try 127.0.0.1") from exc
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            what = f"{host}:{port}" if port else host
            raise LabkitError(
                f"cannot listen on {what} ({exc.strerror or exc}); pick another "
                f"--host/--port, or leave --port out for a free one"
            ) from exc


def proxy_prefix() -> str | None:
    """The JupyterHub/Binder URL prefix of this server, or ``None``."""
    prefix = os.environ.get("LABKIT_PROXY_PREFIX") or os.environ.get("JUPYTERHUB_SERVICE_PREFIX")
    if not prefix:
        return None
    return prefix if prefix.endswith("/") else prefix + "/"


def embed_mode() -> str:
    """Guess how a notebook can show a live viewer (see the module docstring)."""
    forced = os.environ.get("LABKIT_EMBED", "").strip().lower()
    if forced:
        if forced not in MODES:
            raise InvalidInputError(f"LABKIT_EMBED={forced!r}; use one of {', '.join(MODES)}")
        return forced
    if proxy_prefix() is not None:
        has_proxy = importlib.util.find_spec("jupyter_server_proxy") is not None
        return "proxy" if has_proxy else "static"
    if "COLAB_RELEASE_TAG" in os.environ or "COLAB_GPU" in os.environ:
        return "static"  # Colab cannot reach kernel ports without its own helper
    return "local"


def browser_url(host: str, port: int) -> str:
    """The URL a browser on this machine opens for a server bound to ``host``."""
    if host in ("0.0.0.0", "::", ""):
        host = "localhost"
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def notebook_url(host: str, port: int, mode: str | None = None) -> str:
    """The iframe ``src`` of a live viewer for the current notebook."""
    mode = mode or embed_mode()
    if mode == "proxy":
        return f"{proxy_prefix() or '/'}proxy/{port}/"
    return browser_url(host, port)


def iframe(src: str, height: int = 520):
    """An ``IPython.display.IFrame`` (returned, so the cell shows it and never blocks)."""
    from IPython.display import IFrame

    return IFrame(src=src, width="100%", height=height)


def static_html(page: str, height: int = 520):
    """A self-contained page as an inline ``srcdoc`` iframe."""
    from IPython.display import HTML

    doc = html.escape(page, quote=True)
    # Wrapped in a div: IPython warns about bare <iframe> HTML.
    return HTML(
        f'<div style="border:1px solid #ddd"><iframe srcdoc="{doc}" width="100%" '
        f'height="{height}" style="border:none;display:block"></iframe></div>'
    )
