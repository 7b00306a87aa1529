"""The one-time token every request and WebSocket needs (as Jupyter does).

Other users of the same machine can reach the loopback interface too, so the server prints
an address with a random token in it (``?token=...``). A request is let through when it
carries the token in one of:

* the query string (``?token=...``), which is how the printed address opens the page; the
  answer then sets a cookie, so the page's own requests need not repeat it;
* the cookie :func:`cookie_name` (``HttpOnly``, ``SameSite=Strict``: another site's page
  cannot make the browser send it);
* the header ``Authorization: token <token>`` (or ``Bearer <token>``), for programs.

Anything else gets 401 (a WebSocket is refused before it opens, with HTTP 401 where the
server supports the denial response, else close code 4401). The comparison is
constant-time. A ``Host`` header that names neither the address the server listens on nor a
loopback name is refused too (403), which defeats DNS rebinding.
"""

from __future__ import annotations

import hmac
import json
import secrets
from http.cookies import SimpleCookie
from urllib.parse import parse_qs

__all__ = ["new_token", "cookie_name", "TokenGuard"]

_LOOPBACK = ("127.0.0.1", "localhost", "[::1]", "::1")


def new_token() -> str:
    """A fresh random token (32 bytes, URL-safe)."""
    return secrets.token_urlsafe(32)


def cookie_name(port: int) -> str:
    """The cookie that carries the token (one per port, so two servers do not clash)."""
    return f"falconlfd-token-{int(port)}"


class TokenGuard:
    """ASGI middleware: 401 for any HTTP request or WebSocket without the token."""

    def __init__(self, app, token: str, *, port: int, hosts: tuple[str, ...] = ()) -> None:
        self.app = app
        self.token = token.encode()
        self.port = int(port)
        self.cookie = cookie_name(port)
        self.hosts = set(_LOOPBACK) | {h.lower() for h in hosts if h}

    def _presented(self, scope) -> tuple[bool, bool]:
        """(whether the token is right, whether it came in the query string)."""
        qs = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        for value in qs.get("token", []):
            if hmac.compare_digest(value.encode(), self.token):
                return True, True
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        scheme, _, value = auth.partition(" ")
        if scheme.lower() in ("token", "bearer") and hmac.compare_digest(value.strip().encode(), self.token):
            return True, False
        if "cookie" in headers:
            c = SimpleCookie()
            try:
                c.load(headers["cookie"])
            except Exception:
                return False, False
            morsel = c.get(self.cookie)
            if morsel is not None and hmac.compare_digest(morsel.value.encode(), self.token):
                return True, False
        return False, False

    def _host_ok(self, scope) -> bool:
        for k, v in scope.get("headers", []):
            if k.lower() == b"host":
                host = v.decode("latin-1").lower()
                if host.startswith("["):
                    name = host.split("]")[0] + "]"
                else:
                    name = host.rsplit(":", 1)[0] if ":" in host else host
                return name in self.hosts
        return True  # HTTP/1.0 without Host: nothing to rebind

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        if not self._host_ok(scope):
            return await self._deny(scope, receive, send, 403, "this server answers only to its own address")
        ok, in_query = self._presented(scope)
        if not ok:
            return await self._deny(scope, receive, send, 401,
                                    "the token is missing or wrong: open the address the server printed "
                                    "(with ?token=...)")
        if kind == "http" and in_query:
            cookie = (f"{self.cookie}={self.token.decode()}; Path=/; HttpOnly; SameSite=Strict").encode()

            async def send_with_cookie(message):
                if message["type"] == "http.response.start":
                    message = dict(message)
                    message["headers"] = [*message.get("headers", []), (b"set-cookie", cookie)]
                await send(message)

            return await self.app(scope, receive, send_with_cookie)
        return await self.app(scope, receive, send)

    async def _deny(self, scope, receive, send, status: int, detail: str):
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        if scope["type"] == "http":
            await send({"type": "http.response.start", "status": status, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        # WebSocket: wait for the connect, then refuse before accepting
        message = await receive()
        if message["type"] != "websocket.connect":
            return
        if "websocket.http.response" in scope.get("extensions", {}):
            await send({"type": "websocket.http.response.start", "status": status, "headers": headers})
            await send({"type": "websocket.http.response.body", "body": body})
        else:
            await send({"type": "websocket.close", "code": 4000 + status})
