"""Who may reach a viewer: its viser server takes websocket connections only from its own
pages (no foreign origin; with a token, only with the token), and the page that shows a
reconstruction's progress before the viewer is ready."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from think3d._checks import LOOPBACK_HOSTS, is_loopback
from think3d.errors import InvalidInputError, MissingDependencyError

__all__ = ["ProgressPage", "check_access", "progress_server", "serve_viewer", "viewer_url"]


def _viser() -> Any:
    try:
        import viser
    except ImportError as exc:
        raise MissingDependencyError(
            "think3d view needs viser: pip install 'think3d[viewer]'"
        ) from exc
    return viser


@dataclass
class ProgressPage:
    """A viser server that already serves a page saying how a reconstruction goes; hand its
    ``server`` to :class:`Think3DViewer` once the scene is made."""

    server: Any
    line: Any

    def update(self, stage: str) -> None:
        """Say the stage (``"done"``: the line goes, the scene comes)."""
        if stage == "done":
            self.line.remove()
        else:
            self.line.content = f"**think3d**: reconstructing the scene: {stage} ..."


def progress_server(host: str, port: int, token: str | None = None) -> ProgressPage:
    """The page of a reconstruction in progress on ``host``:``port`` (guarded as
    :func:`serve_viewer` guards)."""
    server = serve_viewer(host, port, token)
    return ProgressPage(server, server.gui.add_markdown("**think3d**: reconstructing the scene"))


def check_access(host: str, token: str | None) -> None:
    """Refuse to serve ``host`` beyond loopback without a token (``think3d view`` checks it
    before loading anything, :func:`serve_viewer` again when it binds).

    Raises:
        InvalidInputError: ``host`` is not loopback and no token is given.
    """
    if not is_loopback(host) and not token:
        raise InvalidInputError(
            f"--host {host} exposes the viewer beyond this machine: set --token or "
            "THINK3D_VIEW_TOKEN (the printed URL then carries the token)"
        )


def serve_viewer(host: str, port: int, token: str | None = None) -> Any:
    """A viser server on ``host``:``port`` whose websocket (all a page reads and drives)
    takes only connections from its own pages:

    * without ``token``, a browser connection whose ``Origin`` is not this server's own page
      (the loopback names of this port) is refused: any web page the user opens could
      otherwise drive the viewer and read the scene (cross-site websocket hijacking);
    * with ``token`` (required when ``host`` is not loopback, as for ``think3d mcp``, and
      for a ``--share`` URL), a connection must carry ``?token=TOKEN`` (open
      :func:`viewer_url`), compared in constant time; a foreign page cannot know it.

    Raises:
        InvalidInputError: ``host`` is not loopback and no token is given.
    """
    check_access(host, token)
    viser = _viser()
    server = viser.ViserServer(host=host, port=port, verbose=False)
    refused: set[int] = set()
    server._think3d_refused = refused  # read by Think3DViewer._connect
    sockets = server._websock_server  # viser 1.1: its websocket layer (pinned in pyproject)

    async def guard(connection: Any) -> None:
        live = sockets._live_connections.get(connection.client_id)
        request = getattr(live, "request", None)
        if request is None:
            return
        if not _connection_allowed(request, server.get_port(), host, token):
            refused.add(connection.client_id)
            await live.close(1008, "refused: not this viewer's page (origin or token)")

    # First of the connect callbacks (viser builds a client's handle in a later one), and
    # awaited before the connection's messages are read: a refused client never acts.
    sockets._client_connect_cb.insert(0, guard)
    return server


def _connection_allowed(request: Any, port: int, host: str, token: str | None) -> bool:
    """Whether a websocket handshake comes from this viewer's own page (see serve_viewer)."""
    import hmac
    from urllib.parse import parse_qs, urlsplit

    if token:  # the token is the proof, whatever name or tunnel (--share) the page came by
        given = parse_qs(urlsplit(request.path).query).get("token", [""])[0]
        return hmac.compare_digest(given.encode(), token.encode())
    origin = request.headers.get("Origin")
    if origin is None:  # not a browser: a browser always sends one on a websocket
        return True
    try:
        parts = urlsplit(origin)
        origin_port = parts.port or {"http": 80, "https": 443}.get(parts.scheme)
    except ValueError:
        return False
    return (
        parts.scheme in ("http", "https")
        and origin_port == port
        and (parts.hostname or "") in {*LOOPBACK_HOSTS, host}
    )


def viewer_url(server: Any, token: str | None = None) -> str:
    """The address to open: ``http://host:port`` (``?token=…`` with a token)."""
    host = server.get_host()
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{server.get_port()}" + (f"/?token={token}" if token else "")
