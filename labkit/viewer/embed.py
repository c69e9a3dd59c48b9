"""Where a viewer can be reached from, and how a notebook shows it.

Four situations (chosen by :func:`embed_mode`):

``"auto"`` (the default)
    The browser decides. The notebook's output is an iframe whose page
    script computes the Jupyter base URL it is served under (JupyterLab's
    ``jupyter-config-data``, else its own address up to ``/lab``, ``/tree``,
    ``/notebooks`` or ``/doc``), tries ``<base>proxy/PORT/`` (what
    ``jupyter-server-proxy`` serves, behind the same login as the notebook)
    and falls back to the direct ``http://127.0.0.1:PORT/``. One notebook so
    works on a laptop, behind ``--ServerApp.base_url=/some/prefix/``, through
    an SSH tunnel, on JupyterHub and on Binder, with no variable set. The
    link under the frame always shows the URL the frame uses.
``"local"``
    Only the direct address (``http://HOST:PORT/``; ``localhost`` for 0.0.0.0).
``"proxy"``
    Only the proxy: ``<prefix>proxy/PORT/`` with the prefix from
    ``LABKIT_PROXY_PREFIX`` or JupyterHub's ``JUPYTERHUB_SERVICE_PREFIX``
    (trailing slash matters), else the base URL the page computes.
``"static"``
    No live server can be reached (a hosted kernel without the proxy, an
    HTML export): a recorded playback made with viser's scene serializer,
    embedded as a self-contained ``srcdoc`` iframe.

``LABKIT_EMBED`` (one of the modes) overrides the guess.

Security note: the viewer's own port has no login. Through the proxy only
the notebook's user reaches it, but anyone who can open connections on the
kernel's host (other users of one shared machine) can connect to the port
directly; ``deploy/jupyterhub/README.md`` says which spawners isolate users.
"""

from __future__ import annotations

import contextlib
import html
import importlib.util
import io
import json
import os
import secrets
from collections.abc import Iterator

from labkit.errors import InvalidInputError
from labkit.i18n import t
from labkit.network import bind_host

MODES = ("auto", "local", "proxy", "static")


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
    return "auto"


def browser_url(host: str, port: int) -> str:
    """The URL a browser on this machine opens for a server bound to ``host``."""
    if host in ("0.0.0.0", "::", ""):
        host = "localhost"
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def controls_note() -> str:
    """The line under every live frame: where the controls are.

    The first cell that opens a lab in a notebook shows it, in the course's language.
    """
    return t(
        "Controls: the panel on the right of the 3-D view (pause, step, reset, push, "
        "sliders, live plots; its list 'In the scene' explains what is drawn). Mouse: "
        "drag the view to turn it, scroll to zoom, drag a target's ball to move it."
    )


class LiveFrame:
    """A notebook display of a live viewer, with a link to open it in a tab.

    In ``"auto"`` and prefix-less ``"proxy"`` mode a page script picks the
    URL (see the module docstring); the frame's ``data-labkit-url``
    attribute and the link then name the URL in use.

    Parameters
    ----------
    port
        The viewer's port.
    direct
        The direct URL (``http://127.0.0.1:PORT/``): the frame's ``src`` when
        no script runs, and the fallback.
    mode
        ``"auto"``, ``"local"`` or ``"proxy"``.
    height
        Height in pixels.
    """

    def __init__(self, port: int, direct: str, mode: str = "auto", height: int = 520) -> None:
        if mode not in ("auto", "local", "proxy"):
            raise InvalidInputError(f"a live frame's mode is auto, local or proxy, not {mode!r}")
        self.port = int(port)
        self.direct = direct
        self.mode = mode
        self.height = int(height)
        prefix = proxy_prefix() if mode == "proxy" else None
        #: The URL the frame opens before (or without) its script.
        self.src = f"{prefix}proxy/{self.port}/" if prefix else direct
        self._decide = mode == "auto" or (mode == "proxy" and prefix is None)

    def _repr_html_(self) -> str:
        uid = "labkit-viewer-" + secrets.token_hex(6)
        src = "" if self._decide else self.src  # the script sets it
        esc = html.escape(self.src, quote=True)
        body = (
            f'<div id="{uid}" class="labkit-viewer">'
            f'<iframe src="{html.escape(src, quote=True)}" '
            f'data-labkit-url="{html.escape(src, quote=True)}" '
            f'width="100%" height="{self.height}" style="border:1px solid #ddd" '
            'allow="fullscreen"></iframe>'
            f'<div style="font-size:12px;color:#555">{html.escape(controls_note())}</div>'
            f'<div style="font-size:12px;color:#555">{html.escape(t("viewer:"))} '
            f'<a href="{esc}" target="_blank" rel="noopener">{html.escape(self.src)}</a></div>'
            "</div>"
        )
        if not self._decide:
            return body
        cfg = json.dumps(
            {"id": uid, "port": self.port, "direct": self.direct, "proxyOnly": self.mode == "proxy"}
        )
        return body + f"<script>({_CHOOSE_URL_JS})({cfg});</script>"

    def __repr__(self) -> str:
        return f"LiveFrame(port={self.port}, mode={self.mode!r}, src={self.src!r})"


# Runs in the notebook page (JupyterLab runs scripts of trusted outputs, and
# outputs made in the session are trusted). Kept small and dependency-free.
_CHOOSE_URL_JS = r"""function (c) {
  var root = document.getElementById(c.id);
  if (!root) return;
  var frame = root.querySelector("iframe"), link = root.querySelector("a");
  function use(url) {
    frame.src = url; frame.setAttribute("data-labkit-url", url);
    link.href = url; link.textContent = url;
  }
  function base() {
    var el = document.getElementById("jupyter-config-data");
    if (el) {
      try {
        var b = JSON.parse(el.textContent).baseUrl;
        if (b) return b.charAt(b.length - 1) === "/" ? b : b + "/";
      } catch (e) {}
    }
    var m = location.pathname.match(/^(.*?\/)(lab|tree|notebooks|doc|edit|voila)(\/|$)/);
    return m ? m[1] : null;
  }
  var b = (location.protocol === "http:" || location.protocol === "https:") ? base() : null;
  if (b === null) { use(c.direct); return; }
  var proxy = new URL(b + "proxy/" + c.port + "/", location.href).href;
  if (c.proxyOnly) { use(proxy); return; }
  var ctl = window.AbortController ? new AbortController() : null;
  var timer = setTimeout(function () { if (ctl) ctl.abort(); }, 5000);
  var opts = {credentials: "same-origin", cache: "no-store", signal: ctl ? ctl.signal : undefined};
  fetch(proxy, opts)
    .then(function (r) { use(r.ok ? proxy : c.direct); })
    .catch(function () { use(c.direct); })
    .finally(function () { clearTimeout(timer); });
}"""


def live_frame(host: str, port: int, mode: str | None = None, height: int = 520):
    """The notebook display of a live viewer bound to ``host:port``.

    Parameters
    ----------
    host, port
        Where the viewer listens.
    mode
        ``"auto"``, ``"local"`` or ``"proxy"``; default :func:`embed_mode`.
    height
        Height in pixels.
    """
    mode = mode or embed_mode()
    return LiveFrame(port, browser_url(host, port), mode, height)


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Keep viser's console messages (its banner, "Server stopped") out of notebooks.

    viser prints them with ``rich``, whose global console shows them as
    notebook outputs in a kernel; redirecting ``sys.stdout`` alone misses
    those. Wrap ``ViserServer(...)`` and ``server.stop()`` in this (``stop``
    joins the thread that prints "Server stopped").
    """
    import rich
    import rich.console

    sink = io.StringIO()
    saved = rich.get_console()
    rich._console = rich.console.Console(file=sink, force_jupyter=False)
    try:
        with contextlib.redirect_stdout(sink):
            yield
    finally:
        rich._console = saved


def static_html(page: str, height: int = 520):
    """A self-contained page as an inline ``srcdoc`` iframe."""
    from IPython.display import HTML

    doc = html.escape(page, quote=True)
    # Wrapped in a div: IPython warns about bare <iframe> HTML.
    return HTML(
        f'<div style="border:1px solid #ddd"><iframe srcdoc="{doc}" width="100%" '
        f'height="{height}" style="border:none;display:block"></iframe></div>'
    )
