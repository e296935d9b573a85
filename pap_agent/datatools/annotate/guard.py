"""What stands between the annotation app and a request: the Host allow-list, the token, the body size cap, security headers.

A local server that edits people's data must assume a hostile page in the same
browser. A page whose host name resolves to 127.0.0.1 (DNS rebinding) reaches
the server with its own name in ``Host``: `HostAllowList` refuses it
(403). The token (as Jupyter's: needed on loopback too) keeps out any other
page or local user: `TokenGate` takes it from ``?token=`` (then sets a
cookie named after the port, so two servers on one host keep theirs apart),
the cookie, or an ``X-Token`` header, and compares bytes in constant time (a
non-ASCII guess is a plain 401). `BodyLimit` refuses a body over the
cap before any of it is parsed (413). `SecurityHeaders` puts a
``Content-Security-Policy`` with ``script-src 'self'`` on every response, so a
script smuggled into a dataset file cannot run even if it reached the page.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from http.cookies import SimpleCookie
from typing import Iterable
from urllib.parse import parse_qsl

from starlette.middleware.trustedhost import TrustedHostMiddleware

LOCAL_HOSTS = ("127.0.0.1", "localhost", "[::1]")
# The one inline style allowed: OpenSeadragon 6's own <style> (its mobile focus rule), by its hash.
_OSD_STYLE = "'sha256-9xTiqzfwFaL2SGb1rmr8gysEwVVjIvqWAgmZgqFqpEE='"
CSP = (
    f"default-src 'self'; script-src 'self'; style-src 'self' {_OSD_STYLE}; img-src 'self' data: blob:; connect-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
_SECURITY_HEADERS = [
    (b"content-security-policy", CSP.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),  # the first page load's URL carries the token
]


def allowed_hosts(host: str, extra: Iterable[str] = ()) -> list[str]:
    """The ``Host`` names a server bound to ``host`` answers: the loopback names, ``host`` itself and ``extra``.

    An IPv6 address is written in brackets, as it appears in a ``Host`` header.
    """
    out = list(LOCAL_HOSTS)
    for h in (host, *extra):
        h = h.strip().lower()
        if ":" in h and not h.startswith("["):
            h = f"[{h}]"
        if h and h not in out:
            out.append(h)
    return out


async def _send_json(send, status: int, detail: str, headers: list[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status, "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers]})
    await send({"type": "http.response.body", "body": body})


class HostAllowList:
    """Starlette's ``TrustedHostMiddleware``, answering 403 with the address to use (its own answer is a 400)."""

    def __init__(self, app, hosts: list[str], url: str = ""):
        self.app, self.url = app, url
        self.check = TrustedHostMiddleware(self._passed, allowed_hosts=hosts, www_redirect=False)

    async def _passed(self, scope, receive, send):
        scope["pap.host_ok"] = True
        await self.app(scope, receive, send)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def guarded(message):
            if scope.get("pap.host_ok"):
                await send(message)
            elif message["type"] == "http.response.start":
                host = dict(scope["headers"]).get(b"host", b"").decode("latin-1")[:200]
                hint = f": open {self.url}" if self.url else ""
                await _send_json(send, 403, f"Host {host!r} is not one this server answers (it guards against DNS rebinding){hint}")

        await self.check(scope, receive, guarded)


def cookie_name(port: int) -> str:
    """The token cookie's name for a server on ``port`` (cookies ignore ports: one name per port keeps servers apart)."""
    return f"pap_annotate_{port}"


class TokenGate:
    """Every request needs the token: ``?token=``, the port's cookie (set on the first visit) or ``X-Token``; else 401."""

    def __init__(self, app, token: str):
        if not token:
            raise ValueError("token must be a non-empty string")
        self.app = app
        self.token = token.encode("utf-8")
        # The cookie holds a digest of the token, not the token: always ASCII, whatever the token is.
        self.cookie_value = hashlib.sha256(b"pap-annotate-cookie\0" + self.token).hexdigest()

    @staticmethod
    def _port(scope) -> int:
        host = dict(scope["headers"]).get(b"host", b"").decode("latin-1")
        tail = host.rsplit("]", 1)[-1]
        if ":" in tail and tail.rsplit(":", 1)[1].isdigit():
            return int(tail.rsplit(":", 1)[1])
        server = scope.get("server") or (None, 80)
        return int(server[1] or 80)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = scope["headers"]
        name = cookie_name(self._port(scope))
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True, encoding="utf-8", errors="surrogateescape")
        from_query = [v.encode("utf-8", "surrogateescape") for k, v in query if k == "token"]
        given_header = [v for k, v in headers if k == b"x-token"]
        cookies = SimpleCookie()
        for k, v in headers:
            if k == b"cookie":
                try:
                    cookies.load(v.decode("latin-1"))
                except Exception:  # a garbled cookie header is no token
                    pass
        ok_query = any(hmac.compare_digest(v, self.token) for v in from_query)
        ok = ok_query or any(hmac.compare_digest(v, self.token) for v in given_header)
        if not ok and name in cookies:
            ok = hmac.compare_digest(cookies[name].value.encode("latin-1", "replace"), self.cookie_value.encode())
        if not ok:
            await _send_json(send, 401, "a token is required: open the URL that 'pap annotate' printed (with ?token=...)")
            return
        if not ok_query:
            await self.app(scope, receive, send)
            return
        cookie = f"{name}={self.cookie_value}; Path=/; HttpOnly; SameSite=Strict".encode()

        async def with_cookie(message):
            if message["type"] == "http.response.start":
                message = dict(message, headers=[*message.get("headers", []), (b"set-cookie", cookie)])
            await send(message)

        await self.app(scope, receive, with_cookie)


class BodyLimit:
    """A request body over ``max_bytes`` gets 413 before the app sees any of it (``Content-Length`` or counted)."""

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, int(max_bytes)

    def _refuse(self, send, size: str):
        return _send_json(send, 413, f"the request body ({size}) is over the {self.max_bytes} byte limit (max body size)")

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await _send_json(send, 400, "Content-Length must be an integer")
                return
            if n > self.max_bytes:
                await self._refuse(send, f"{n} bytes")
                return
        # Read the whole (bounded) body first: a chunked body without a length is counted as it arrives.
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            more = message.get("more_body", False)
            if size > self.max_bytes:
                await self._refuse(send, f"over {size} bytes")
                return
        body, replayed = b"".join(chunks), False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class SecurityHeaders:
    """The Content-Security-Policy (``script-src 'self'``), ``nosniff``, no framing, no referrer, on every response."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message):
            if message["type"] == "http.response.start":
                message = dict(message, headers=[*message.get("headers", []), *_SECURITY_HEADERS])
            await send(message)

        await self.app(scope, receive, with_headers)
