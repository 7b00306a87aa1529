"""The helper's app: teach, check, save and play tasks from a browser (``falconlfd app``).

A local web server (FastAPI on uvicorn) in front of a :class:`Station`, which owns the
device, the drafts and whatever runs (a recording, a preview, a play session) in threads
of the server: a page that closes or a network that drops loses nothing. The page is plain
HTML, CSS and JavaScript served by this package (``static/``), so it works offline.

Modules: ``_station`` (the state and every action), ``_check`` (fits at three smoothing
levels, smoothness numbers, warnings), ``_devices`` (opening sim, emulated, usb), ``_live``
(frames read from the run log the loop fills), ``_auth`` (the token), ``_server`` (the
HTTP + WebSocket API), ``_play`` (play sessions through the session API).
"""

from __future__ import annotations

from ._auth import cookie_name, new_token
from ._check import SMOOTHING_WORDS, check_demonstration, ldlj, sparc
from ._devices import DEVICES, DeviceOptions
from ._station import Station, StationError

__all__ = ["Station", "StationError", "DeviceOptions", "DEVICES", "SMOOTHING_WORDS", "check_demonstration",
           "sparc", "ldlj", "new_token", "cookie_name", "create_app", "AppServer"]


def create_app(station, *, token: str, port: int, hosts: tuple[str, ...] = ()):
    """The ASGI application (FastAPI and the token guard); see :mod:`falconlfd.app._server`."""
    from ._server import create_app as _create

    return _create(station, token=token, port=port, hosts=hosts)


def __getattr__(name):
    if name == "AppServer":
        from ._serve import AppServer

        return AppServer
    raise AttributeError(name)
