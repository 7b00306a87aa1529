"""Run the app: a socket, a token, uvicorn; in the foreground (the CLI) or a thread (tests)."""

from __future__ import annotations

import contextlib
import socket
import sys
import threading
import time

from ..errors import InputError
from ._auth import new_token
from ._devices import warm_up

__all__ = ["AppServer", "SWITCH_INTERVAL"]

#: The interpreter's thread switch interval while the app serves (s). The 1 kHz loop runs in
#: a thread of the server; with Python's default of 5 ms a busy server thread could hold
#: the interpreter lock past the loop's deadline, so the app asks for switches every 0.2 ms.
SWITCH_INTERVAL = 0.0002


class AppServer:
    """The app on ``host:port`` (port 0: any free port) around a :class:`~.Station`.

    ``url`` is the address to open, with the token in it. Use :meth:`serve_forever` in the
    foreground, or :meth:`start` / :meth:`close` (or ``with``) to run it in a thread.
    """

    def __init__(self, station, *, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
                 log_level: str = "warning") -> None:
        import uvicorn

        from . import create_app

        self.station = station
        self.token = token or new_token()
        self.host = host
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, int(port)))
        except OSError as exc:
            sock.close()
            raise InputError(f"cannot listen on {host}:{port}: {exc.strerror or exc} (is another server "
                             "running there? choose another --port)") from None
        sock.listen(64)
        self.socket = sock
        self.port = sock.getsockname()[1]
        hosts = (host,) if host not in ("0.0.0.0", "::") else tuple(_local_addresses())
        self.app = create_app(station, token=self.token, port=self.port, hosts=hosts)
        config = uvicorn.Config(self.app, log_level=log_level, lifespan="on", ws_ping_interval=5.0,
                                ws_ping_timeout=10.0, timeout_graceful_shutdown=2)
        self.server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None
        self._old_switch = None

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::") else _primary_address()
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{self.port}/?token={self.token}"

    def _switch(self) -> None:
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL)

    def serve_forever(self) -> None:
        """Serve until Ctrl-C or SIGTERM; then stop what runs (zero torque) and close."""
        try:
            warm_up()
            self._switch()
            self.server.run(sockets=[self.socket])
        finally:
            self.station.close()
            if self._old_switch is not None:
                sys.setswitchinterval(self._old_switch)

    def start(self) -> AppServer:
        """Serve in a background thread; returns once the server accepts connections."""
        warm_up()
        self._switch()
        self._thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.socket]},
                                        name="falconlfd-app", daemon=True)
        self._thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if not self._thread.is_alive():
                raise RuntimeError("the app server did not start")
            if time.monotonic() - t0 > 30:
                raise RuntimeError("the app server did not start within 30 s")
            time.sleep(0.01)
        return self

    def close(self) -> None:
        """Stop serving, stop what runs, close the library (idempotent)."""
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(10)
            self._thread = None
        self.station.close()
        with contextlib.suppress(OSError):
            self.socket.close()
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None

    def __enter__(self) -> AppServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def _primary_address() -> str:
    """The name a tablet on the local network uses for this machine."""
    return socket.gethostname() or "127.0.0.1"


def _local_addresses() -> list[str]:
    """Names and addresses of this machine (the Host headers a tablet may send)."""
    out = {socket.gethostname(), socket.getfqdn()}
    with contextlib.suppress(OSError):
        out.update(i[4][0] for i in socket.getaddrinfo(socket.gethostname(), None))
    return sorted(h for h in out if h)
