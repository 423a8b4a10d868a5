"""``annotate review --serve``: the review as a local web page (Starlette on uvicorn).

The app (:func:`build_app`) serves one page (``annotate/static``: plain HTML, JS and CSS,
shipped with the package, no build step, nothing from a CDN) and a small JSON API over a
:class:`annotate.review_session.BrowserReview`. :class:`ReviewServer` binds it and runs it
until the person finishes (or the process is stopped: the decisions are on disk already,
:mod:`annotate.review_state`).

Security, as for a notebook server (every request is checked by :class:`Guard`):

- it binds to 127.0.0.1 by default; another address needs ``allow_remote`` (the CLI's
  ``--allow-remote``, which also prints a warning) — :func:`check_host`;
- a random token is in the URL printed at start; a request without it (in the query, or in
  the cookie the first page load sets, or an ``X-Review-Token`` header) is refused (403);
- the ``Host`` header must name this server (a page of another site whose name was rebound
  to 127.0.0.1 sends its own name: DNS rebinding), and an ``Origin`` header, when sent, must
  be this server's: else 403;
- only the page's own files and the API are served: any other path is 404, whatever it
  contains (``..`` included).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import secrets
import socket
import threading
from dataclasses import dataclass, field
from importlib import resources
from typing import TYPE_CHECKING

from annotate.errors import AnnotateError

if TYPE_CHECKING:
    from annotate.review_decisions import Decision
    from annotate.review_session import BrowserReview

STATIC_FILES: dict[str, str] = {
    "review.js": "text/javascript; charset=utf-8",
    "review.css": "text/css; charset=utf-8",
}
"""The page's files besides ``index.html``, and their types: nothing else is served."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address or ``localhost``.

    >>> is_loopback("127.0.0.1"), is_loopback("::1"), is_loopback("localhost")
    (True, True, True)
    >>> is_loopback("0.0.0.0"), is_loopback("192.168.1.5")
    (False, False)
    """
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool) -> None:
    """Refuse a non-loopback bind address unless ``allow_remote``.

    Raises
    ------
    ValueError
    """
    if not is_loopback(host) and not allow_remote:
        raise ValueError(f"--host {host} is not a loopback address: anyone who can reach it "
                         "could see the review (pass --allow-remote to do it anyway, or use "
                         "ssh -L to reach 127.0.0.1 from another machine)")


@dataclass(frozen=True)
class ServeOptions:
    """Where and how the review page is served.

    Attributes
    ----------
    host : str
        Bind address (loopback unless ``allow_remote``).
    port : int
        0: any free port.
    allow_remote : bool
    token : str
        The secret in the URL (random by default).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    allow_remote: bool = False
    token: str = field(default_factory=lambda: secrets.token_urlsafe(24), repr=False)

    def __post_init__(self) -> None:
        check_host(self.host, self.allow_remote)
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port {self.port} is not between 0 and 65535")


def allowed_hosts(host: str, port: int) -> frozenset[str]:
    """The ``Host`` headers that name this server (lower case).

    >>> sorted(allowed_hosts("127.0.0.1", 8000))
    ['127.0.0.1:8000', '[::1]:8000', 'localhost:8000']
    """
    names = {host.lower()}
    if is_loopback(host):
        names |= {"127.0.0.1", "localhost", "[::1]"}
    elif host in ("0.0.0.0", "::"):
        names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
    return frozenset(f"[{n}]:{port}" if ":" in n and not n.startswith("[") else f"{n}:{port}"
                     for n in names)


class Guard:
    """ASGI middleware: the Host, Origin and token checks of the module notes."""

    def __init__(self, app, token: str, hosts: frozenset[str], cookie: str) -> None:
        self.app = app
        self.token = token
        self.hosts = hosts
        self.origins = frozenset(f"http://{h}" for h in hosts)
        self.cookie = cookie

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        from starlette.requests import Request
        from starlette.responses import PlainTextResponse

        request = Request(scope)
        reason = self._refusal(request)
        if reason is not None:
            await PlainTextResponse(reason, status_code=403)(scope, receive, send)
            return
        await self.app(scope, receive, send)

    def _refusal(self, request) -> str | None:
        if request.headers.get("host", "").lower() not in self.hosts:
            return "forbidden: unknown Host"
        origin = request.headers.get("origin")
        if origin is not None and origin.lower() not in self.origins:
            return "forbidden: cross-origin request"
        given = (request.query_params.get("token") or request.cookies.get(self.cookie)
                 or request.headers.get("x-review-token") or "")
        if not hmac.compare_digest(given.encode(), self.token.encode()):
            return "forbidden: this review needs the token in the URL the command printed"
        return None


def static_text(name: str) -> str:
    return resources.files("annotate").joinpath("static", name).read_text(encoding="utf-8")


def build_app(review: BrowserReview, token: str, hosts: frozenset[str], cookie: str,
              on_finish) -> Guard:
    """The Starlette app of one review, behind its :class:`Guard`.

    ``on_finish(decisions)`` is called once the person finished and the decisions were
    checked (:meth:`BrowserReview.checked_decisions`).
    """
    from starlette.applications import Starlette
    from starlette.routing import Route

    from annotate import review_routes as r

    routes = [
        Route("/", r.index(cookie)),
        Route("/static/{name}", r.static),
        Route("/api/session", r.session),
        Route("/api/state", r.state),
        Route("/api/track", r.track),
        Route("/api/view/{key}/{frame:int}", r.view),
        Route("/api/overlay/{key}/{frame:int}", r.overlay),
        Route("/api/decide", r.decide, methods=["POST"]),
        Route("/api/add", r.add, methods=["POST"]),
        Route("/api/undo", r.undo, methods=["POST"]),
        Route("/api/redo", r.redo, methods=["POST"]),
        Route("/api/finish", r.finish(on_finish), methods=["POST"]),
    ]
    app = Starlette(routes=routes)
    app.state.review = review
    return Guard(app, token, hosts, cookie)


class ReviewServer:
    """One review served on a bound socket until the person finishes.

    Parameters
    ----------
    review : BrowserReview
    options : ServeOptions

    Raises
    ------
    AnnotateError
        The address cannot be bound (a port in use).
    """

    def __init__(self, review: BrowserReview, options: ServeOptions) -> None:
        import uvicorn

        self.review = review
        self.options = options
        self.decisions: list[Decision] | None = None
        self.sock = _bind(options.host, options.port)
        self.port = int(self.sock.getsockname()[1])
        cookie = f"hitme_review_{self.port}"
        app = build_app(review, options.token, allowed_hosts(options.host, self.port), cookie,
                        self._finished)
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
        self.server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The URL to open (with the token)."""
        host = self.options.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/?token={self.options.token}"

    def _finished(self, decisions: list[Decision]) -> None:
        self.decisions = decisions
        self.server.should_exit = True

    def serve(self) -> list[Decision] | None:
        """Serve until finished (the decisions) or stopped (None)."""
        self.review.start()
        try:
            self.server.run(sockets=[self.sock])
        finally:
            self.review.close()
            self.sock.close()
        return self.decisions

    def start(self) -> None:
        """Serve in a thread (tests, benchmarks); :meth:`stop` ends it."""
        self._thread = threading.Thread(target=self.serve, name="review-server", daemon=True)
        self._thread.start()
        while not self.server.started and self._thread.is_alive():
            self._thread.join(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(10)


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP named: asyncio sets TCP_NODELAY on accepted connections only then, and
    # without it every response waits for the client's delayed ACK (40 ms).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise AnnotateError(f"cannot serve on port {port} ({exc.strerror}); pass another "
                            "--port", host) from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def json_bytes(obj) -> bytes:
    """Compact JSON (the session of a long video has thousands of frame times)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


__all__ = ["STATIC_FILES", "Guard", "ReviewServer", "ServeOptions", "allowed_hosts",
           "build_app", "check_host", "is_loopback", "json_bytes"]
