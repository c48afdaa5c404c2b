"""The studio's web server (aiohttp): the page, the WebSocket of actions and frames, the session's downloads.

Security: the page and the WebSocket answer only requests whose ``Host`` is one of the allowed
host names at the bound port (127.0.0.1, localhost and ::1, plus any given), so another web site
cannot reach the studio through DNS rebinding; the WebSocket also refuses any ``Origin`` but the
studio's own.  Bound to anything but a loopback address, the studio makes a random token (as
Jupyter does) and answers no request without it — the page, the script, the downloads and the
WebSocket alike (403): the URL it prints carries it as ``?token=…``; the page passes it on to
the WebSocket and the download links, and a cookie for this port keeps it for the page's own
requests.  On loopback no token is needed (one given is ignored).  At most ``MAX_CLIENTS`` pages
connect at once.  Messages are parsed by ``protocol.parse_message`` (size-limited, depth- and
number-limited JSON, validated); a refused message — or one the session has no room for while
``MAX_QUEUED_COMMANDS`` wait ("busy") — is answered with an error and the connection and the
session go on.  Downloads are the files the session wrote, by name from the session's own list —
the page never names a path.  Each client has its own outbox (the newest frame and a bounded list of messages), so a
slow or broken client drops frames or its connection without holding up the session or the
others.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import logging
import secrets
import threading
import weakref
from collections import deque
from collections.abc import Iterable
from importlib import resources
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from sandwarp.studio.protocol import MAX_MESSAGE_BYTES, ProtocolError, parse_message
from sandwarp.studio.session import Session

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
WILDCARDS = ("0.0.0.0", "::", "")  # bind addresses meaning every interface
MAX_QUEUED_COMMANDS = 256  # commands waiting for the session; beyond, the page is told the session is busy
MAX_CLIENTS = 32  # WebSocket connections at once
TOKEN_PARAM = "token"
_STATIC = {"index.html": "text/html", "studio.js": "text/javascript"}
log = logging.getLogger("sandwarp.studio")


class _Client:
    """One WebSocket: the newest frame not yet sent and the messages not yet sent."""

    def __init__(self, ws: web.WebSocketResponse):
        self.ws = ws
        self.frame: bytes | None = None
        self.messages: deque = deque(maxlen=256)
        self.wake = asyncio.Event()

    def push_frame(self, frame: bytes) -> None:
        self.frame = frame
        self.wake.set()

    def push_message(self, message: dict) -> None:
        self.messages.append(message)
        self.wake.set()

    async def pump(self) -> None:
        while not self.ws.closed:
            await self.wake.wait()
            self.wake.clear()
            while self.messages and not self.ws.closed:
                await self.ws.send_json(self.messages.popleft())
            if self.frame is not None and not self.ws.closed:
                frame, self.frame = self.frame, None
                await self.ws.send_bytes(frame)


class _Hub:
    """Fans the session's frames and messages (from its thread) out to the clients (on the event loop)."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.clients: weakref.WeakSet[_Client] = weakref.WeakSet()
        self.last_frame: bytes | None = None

    def on_frame(self, frame: bytes) -> None:
        self.last_frame = frame
        self._post("push_frame", frame)

    def on_message(self, message: dict) -> None:
        self._post("push_message", message)

    def _post(self, method: str, item) -> None:
        if not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self._each, method, item)

    def _each(self, method: str, item) -> None:
        for client in list(self.clients):
            getattr(client, method)(item)


STATE = web.AppKey("studio", dict)  # {"port": the port the studio answers at, "hub": its _Hub, "token": …}


def is_loopback(host: str) -> bool:
    """True for an address only this machine reaches (127.0.0.0/8, ::1, localhost)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A random access token (256 bits, URL-safe)."""
    return secrets.token_urlsafe(32)


def cookie_name(port: int | None) -> str:
    return f"sandwarp-studio-token-{port}"


def allowed_hosts(host: str, extra: Iterable[str] = ()) -> set[str]:
    """Host names the studio answers to when bound to ``host``."""
    names = set(LOCAL_HOSTS) | {h.lower() for h in extra}
    if host not in WILDCARDS:
        names.add(host.lower())
    return names


def _split_host(value: str) -> tuple[str, int | None]:
    try:
        parts = urlsplit(f"//{value}")
        return (parts.hostname or "").lower(), parts.port
    except ValueError:
        return "", None


def make_app(hosts: set[str], session: Session | None = None, port: int | None = None,
             token: str | None = None) -> web.Application:
    """The aiohttp application answering ``hosts`` at ``app[STATE]["port"]`` (``port``, or set by
    ``serve`` once bound).  Without a ``session`` the page shows the stage of its preparation
    (``set_stage``) until ``attach`` gives it one.  With a ``token`` every request must carry it:
    ``?token=``, an ``Authorization: token …`` header, or the cookie the page sets."""

    def presented_token(request: web.Request) -> str | None:
        if TOKEN_PARAM in request.query:
            return request.query[TOKEN_PARAM]
        auth = request.headers.get("Authorization", "")
        if auth.lower().startswith("token "):
            return auth[6:].strip()
        return request.cookies.get(cookie_name(request.app[STATE]["port"]))

    def token_ok(request: web.Request) -> bool:
        given = presented_token(request)
        return given is not None and hmac.compare_digest(given.encode("utf-8", "replace"), token.encode())

    def host_ok(request: web.Request) -> bool:
        name, p = _split_host(request.headers.get("Host", ""))
        return name in hosts and p == request.app[STATE]["port"]

    def origin_ok(request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return False
        try:
            parts = urlsplit(origin)
            return (parts.scheme == "http" and (parts.hostname or "").lower() in hosts
                    and parts.port == request.app[STATE]["port"])
        except ValueError:
            return False

    @web.middleware
    async def guard(request: web.Request, handler):
        if not host_ok(request):
            return web.Response(status=403, text="forbidden host\n")
        if token is not None and not token_ok(request):
            log.debug("studio: refused %s %s from %s without the token", request.method, request.path,
                      request.remote)
            return web.Response(status=403, text="this studio needs its token: open the URL it printed "
                                                 "(…/?token=…)\n")
        response = await handler(request)
        if token is not None and TOKEN_PARAM in request.query and request.path in ("/", "/index.html"):
            response.set_cookie(cookie_name(request.app[STATE]["port"]), token, httponly=True, samesite="Strict",
                                path="/")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Cache-Control", "no-store")
        response.headers.setdefault(
            "Content-Security-Policy",
            "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; style-src 'self' 'unsafe-inline'")
        return response

    app = web.Application(middlewares=[guard], client_max_size=MAX_MESSAGE_BYTES)
    state = app[STATE] = {"port": port, "hub": None, "session": None, "stage": "starting"}
    static = resources.files("sandwarp.studio") / "static"

    async def page(request: web.Request) -> web.Response:
        name = request.match_info.get("name", "index.html")
        if name not in _STATIC:
            raise web.HTTPNotFound()
        body = (static / name).read_bytes()
        if token is not None and name == "index.html":  # the script is fetched with the token too
            body = body.replace(b'src="/studio.js"', f'src="/studio.js?{TOKEN_PARAM}={token}"'.encode())
        return web.Response(body=body, content_type=_STATIC[name], charset="utf-8")

    async def download(request: web.Request) -> web.StreamResponse:
        session = state["session"]
        path = session.files.get(request.match_info["name"]) if session is not None else None
        if path is None or not path.is_file():
            raise web.HTTPNotFound()
        return web.FileResponse(path, headers={"Content-Disposition": f'attachment; filename="{path.name}"'})

    async def socket(request: web.Request) -> web.StreamResponse:
        if not origin_ok(request):
            return web.Response(status=403, text="foreign origin\n")
        hub = state["hub"]
        if len(hub.clients) >= MAX_CLIENTS:
            return web.Response(status=503, text=f"the studio serves at most {MAX_CLIENTS} pages at once\n")
        ws = web.WebSocketResponse(max_msg_size=4 * MAX_MESSAGE_BYTES, heartbeat=30.0)
        await ws.prepare(request)
        client = _Client(ws)
        hub.clients.add(client)
        if state["session"] is None:
            client.push_message({"type": "preparing", "stage": state["stage"]})
        else:
            client.push_message(state["session"].hello())
            if hub.last_frame is not None:
                client.push_frame(hub.last_frame)
        pump = asyncio.ensure_future(client.pump())
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT or msg.type == WSMsgType.BINARY:
                    _receive(state["session"], client, msg.data)
                elif msg.type == WSMsgType.ERROR:
                    break
        except Exception:  # one client's failure never reaches the server
            log.exception("studio: client connection failed")
        finally:
            hub.clients.discard(client)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump
            await ws.close()
        return ws

    async def started(app: web.Application) -> None:
        state["hub"] = _Hub(asyncio.get_running_loop())
        if session is not None:
            attach(app, session)

    async def closing(app: web.Application) -> None:
        for client in list(state["hub"].clients):
            await client.ws.close()

    async def stopped(app: web.Application) -> None:
        if state["session"] is not None:
            hub = state["hub"]
            state["session"].listeners.remove((hub.on_frame, hub.on_message))
            await asyncio.get_running_loop().run_in_executor(None, state["session"].stop)

    app.router.add_get("/", page)
    app.router.add_get("/{name:(index\\.html|studio\\.js)}", page)
    app.router.add_get("/files/{name}", download)
    app.router.add_get("/ws", socket)
    app.on_startup.append(started)
    app.on_shutdown.append(closing)
    app.on_cleanup.append(stopped)
    return app


def set_stage(app: web.Application, stage: str) -> None:
    """Tell the pages what the studio is preparing (on the event loop)."""
    app[STATE]["stage"] = stage
    app[STATE]["hub"].on_message({"type": "preparing", "stage": stage})


def attach(app: web.Application, session: Session) -> None:
    """Give the running application its session and start it (on the event loop)."""
    state = app[STATE]
    hub = state["hub"]
    state["session"] = session
    session.listeners.append((hub.on_frame, hub.on_message))
    hub.on_message(session.hello())
    session.start()


def _receive(session: Session | None, client: _Client, data) -> None:
    """Validate one message and queue it for the session, or tell the client why not."""
    try:
        if session is None:
            raise ProtocolError("the studio is still preparing the sand")
        command = parse_message(data, session.limits)
        if session.pending_commands() >= MAX_QUEUED_COMMANDS:
            raise ProtocolError("busy: too many actions waiting; this one was dropped")
        session.submit(command)
    except ProtocolError as exc:
        client.push_message({"type": "error", "message": str(exc)})
    except Exception as exc:  # never let one message end the connection: say why it was refused
        log.exception("studio: message refused")
        client.push_message({"type": "error", "message": f"message refused ({type(exc).__name__})"})


async def serve(session: Session | None, host: str, port: int, extra_hosts: Iterable[str] = (),
                ready=None, stop: asyncio.Event | None = None, token: str | None = None) -> None:
    """Serve at http://host:port until ``stop`` is set (or the task is cancelled).

    ``ready(app, url, port)`` is called once the socket is bound (``port`` 0 picks a free one);
    without a ``session``, give one later with ``attach``.  Beyond loopback every request needs
    ``token`` (a random one when None; ``url`` carries it); on loopback ``token`` is ignored.
    """
    if is_loopback(host):
        token = None
    elif token is None:
        token = new_token()
    app = make_app(allowed_hosts(host, extra_hosts), session, token=token)
    app[STATE]["token"] = token
    runner = web.AppRunner(app, handle_signals=False, access_log=None)
    try:
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        await site.start()
        bound = runner.addresses[0][1]
        app[STATE]["port"] = bound
        shown = f"[{host}]" if ":" in host else host
        query = f"?{TOKEN_PARAM}={token}" if token is not None else ""
        if ready is not None:
            ready(app, f"http://{shown}:{bound}/{query}", bound)
        await (stop.wait() if stop is not None else asyncio.Event().wait())
    finally:
        await runner.cleanup()


class StudioServer:
    """``serve`` in a background thread with its own event loop, for a caller that keeps its main
    thread (the command line prepares the sand there, so Ctrl-C reaches the fit; tests drive a browser).

    Use as a context manager: ``url``/``port`` are set on entry; ``stage(text)`` and
    ``attach(session)`` may be called from any thread.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, extra_hosts: Iterable[str] = (),
                 session: Session | None = None, token: str | None = None):
        self.token = None if is_loopback(host) else (token or new_token())
        self._args = (session, host, port, tuple(extra_hosts))
        self._bound = threading.Event()
        self._error: BaseException | None = None
        self.url = self.port = None
        self._thread = threading.Thread(target=self._run, name="sandwarp-studio-server", daemon=True)

    def _run(self) -> None:
        async def main():
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            await serve(*self._args, ready=self._ready, stop=self._stop, token=self.token)

        try:
            asyncio.run(main())
        except BaseException as exc:  # reported by __enter__ (e.g. the port is taken)
            self._error = exc
        finally:
            self._bound.set()

    def _ready(self, app, url, port) -> None:
        self._app, self.url, self.port = app, url, port
        self._bound.set()

    def __enter__(self) -> "StudioServer":
        self._thread.start()
        self._bound.wait()
        if self._error is not None:
            raise self._error
        return self

    def stage(self, text: str) -> None:
        self._loop.call_soon_threadsafe(set_stage, self._app, text)

    def attach(self, session: Session) -> None:
        self._loop.call_soon_threadsafe(attach, self._app, session)

    def wait(self) -> None:
        """Block until the server stops (Ctrl-C still reaches the calling thread)."""
        while self._thread.is_alive():
            self._thread.join(0.5)

    def __exit__(self, *exc) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(60)
