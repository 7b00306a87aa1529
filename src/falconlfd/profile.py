"""Device profiles: one Falcon's identified model, stored as JSON and loaded when present.

A profile is written by ``falconlfd identify`` (:func:`save_profile`) and read by every
command that drives a Falcon (:func:`load_profile`, :func:`find_profile`). Its format is
documented in ``docs/device-profile.md`` and validated field by field on loading: a bad
profile is an :class:`~falconlfd.errors.InputError` naming the file, the field and what
was expected.

Where profiles live: ``$FALCONLFD_PROFILE_DIR`` (default ``~/.config/falconlfd/profiles``)
holds one file per device, ``<key>.profile.json``, where the key is the Falcon's USB serial
when it has one, else the kind of device (``sim``, ``mujoco``, ``emulated``).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
from dataclasses import dataclass, field
from typing import Any

from ._io import atomic_path
from .dynamics import PAPER_PARAMETERS, DynamicParameters
from .errors import InputError

__all__ = ["PROFILE_FORMAT", "PROFILE_VERSION", "DeviceProfile", "ProfileFileError", "save_profile",
           "load_profile", "device_serial", "profile_dir", "profile_path_for", "find_profile",
           "profile_from_result"]

PROFILE_FORMAT = "falconlfd.device-profile"
PROFILE_VERSION = 1
_PARAMS = ("c_m", "c_I", "c_d", "c_s", "m", "varphi")


class ProfileFileError(InputError):
    """A device profile file is missing, unreadable or not in the documented format."""

    def __init__(self, path, problem: str) -> None:
        self.path = pathlib.Path(path)
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class DeviceProfile:
    """One Falcon's identified model.

    Attributes
    ----------
    params : DynamicParameters
        The identified parameters (count units, as Table 1).
    serial : str or None
        USB serial of the Falcon (None for simulated devices).
    device : str
        Name of the device it was identified on.
    ci95 : dict
        95 % half-widths of the parameters.
    fit : dict
        Fit facts: held-out residual, Table 1's residual on the same rows, condition number.
    created : str
        ISO 8601 time of the identification.
    max_toy_grams : float or None
        A payload range chosen for this device (grams), if any.
    """

    params: DynamicParameters
    serial: str | None = None
    device: str = ""
    ci95: dict[str, float] = field(default_factory=dict)
    fit: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    max_toy_grams: float | None = None

    def to_json(self) -> dict[str, Any]:
        p = self.params
        return {
            "format": PROFILE_FORMAT,
            "version": PROFILE_VERSION,
            "device": {"name": self.device, "serial": self.serial},
            "created": self.created,
            "parameters": {**{k: float(getattr(p, k)) for k in _PARAMS}, "g": float(p.g),
                           "phi": [float(v) for v in p.phi]},
            "units": {"c_m": "count", "c_I": "count s^2/rad", "c_d": "count s/rad", "c_s": "count",
                      "m": "count s^2/m^2 (0.1 g)", "varphi": "rad", "g": "m/s^2", "phi": "rad"},
            "confidence_95": {k: float(v) for k, v in self.ci95.items()},
            "fit": self.fit,
            "payload": {"max_toy_grams": self.max_toy_grams},
        }


def profile_from_result(result, *, serial: str | None = None, device: str = "",
                        max_toy_grams: float | None = None) -> DeviceProfile:
    """The profile of an :class:`~falconlfd.identification.IdentificationResult`."""
    import datetime

    fit = {"heldout_rms_counts": result.heldout_rms, "table1_heldout_rms_counts": result.table1_heldout_rms,
           "heldout_torque_rms_counts": result.heldout_torque_rms,
           "condition_number": result.condition_number, "rows": dict(result.rows),
           "excitation": {k: v for k, v in result.excitation.items() if k != "spec"}}
    return DeviceProfile(params=result.params, serial=serial, device=device or
                         str(result.excitation.get("device", "")), ci95=dict(result.ci95), fit=fit,
                         created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                         max_toy_grams=max_toy_grams)


def save_profile(profile: DeviceProfile, path: str | os.PathLike[str]) -> pathlib.Path:
    """Write ``profile`` to ``path`` atomically (JSON)."""
    path = pathlib.Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(profile.to_json(), indent=2, default=_plain) + "\n")
    return path


def _plain(obj):
    try:
        return float(obj)
    except (TypeError, ValueError):
        return str(obj)


def _number(path, doc: dict, where: str, name: str, *, positive=False, nonneg=False) -> float:
    if name not in doc:
        raise ProfileFileError(path, f"field {where}.{name} is missing (expected a number)")
    v = doc[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ProfileFileError(path, f"field {where}.{name} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ProfileFileError(path, f"field {where}.{name} must be positive, got {v!r}")
    if nonneg and v < 0:
        raise ProfileFileError(path, f"field {where}.{name} must be non-negative, got {v!r}")
    return float(v)


def load_profile(path: str | os.PathLike[str]) -> DeviceProfile:
    """Read and validate a device profile.

    Raises
    ------
    ProfileFileError
        The file is missing, not JSON, of another format or version, or a field is missing
        or out of range; the message names the file and the field.
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ProfileFileError(path, "no such device profile") from None
    except IsADirectoryError:
        raise ProfileFileError(path, "is a directory, not a device profile (a .json file)") from None
    except OSError as exc:
        raise ProfileFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:  # an HDF5 file, a picture: not text
        raise ProfileFileError(path, "not a text file, so not a device profile (a JSON file written by "
                                     "`falconlfd identify -o`)") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProfileFileError(path, f"not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise ProfileFileError(path, "expected a JSON object at the top level")
    if doc.get("format") != PROFILE_FORMAT:
        raise ProfileFileError(path, f"field format must be {PROFILE_FORMAT!r}, got {doc.get('format')!r} "
                                     "(is this a device profile?)")
    if doc.get("version") != PROFILE_VERSION:
        raise ProfileFileError(path, f"field version must be {PROFILE_VERSION}, got {doc.get('version')!r}")
    pars = doc.get("parameters")
    if not isinstance(pars, dict):
        raise ProfileFileError(path, "field parameters must be an object")
    vals = {
        "c_m": _number(path, pars, "parameters", "c_m"),
        "c_I": _number(path, pars, "parameters", "c_I", positive=True),
        "c_d": _number(path, pars, "parameters", "c_d", nonneg=True),
        "c_s": _number(path, pars, "parameters", "c_s", nonneg=True),
        "m": _number(path, pars, "parameters", "m", positive=True),
        "varphi": _number(path, pars, "parameters", "varphi"),
        "g": _number(path, pars, "parameters", "g", positive=True) if "g" in pars else PAPER_PARAMETERS.g,
    }
    if abs(vals["varphi"]) > math.pi:
        raise ProfileFileError(path, f"field parameters.varphi must be an angle in [-pi, pi] rad, "
                                     f"got {vals['varphi']!r}")
    phi = pars.get("phi", list(PAPER_PARAMETERS.phi))
    if not (isinstance(phi, list) and len(phi) == 3 and all(isinstance(v, (int, float)) for v in phi)):
        raise ProfileFileError(path, f"field parameters.phi must be a list of 3 angles (rad), got {phi!r}")
    dev = doc.get("device", {})
    if not isinstance(dev, dict):
        raise ProfileFileError(path, "field device must be an object")
    serial = dev.get("serial")
    if serial is not None and not isinstance(serial, str):
        raise ProfileFileError(path, f"field device.serial must be a string or null, got {serial!r}")
    ci = doc.get("confidence_95", {})
    if not isinstance(ci, dict):
        raise ProfileFileError(path, "field confidence_95 must be an object")
    payload = doc.get("payload") or {}
    mtg = payload.get("max_toy_grams") if isinstance(payload, dict) else None
    if mtg is not None:
        mtg = _number(path, payload, "payload", "max_toy_grams", positive=True)
    return DeviceProfile(params=DynamicParameters(phi=tuple(float(v) for v in phi), **vals), serial=serial,
                         device=str(dev.get("name", "")), ci95={k: float(v) for k, v in ci.items()
                                                               if isinstance(v, (int, float))},
                         fit=doc.get("fit", {}) if isinstance(doc.get("fit"), dict) else {},
                         created=str(doc.get("created", "")), max_toy_grams=mtg)


def device_serial(plant) -> str | None:
    """The USB serial of a plant (through safety wrappers), or None for simulated devices."""
    seen = 0
    while plant is not None and seen < 8:
        link = getattr(plant, "link", None)
        ser = getattr(link, "serial", None) if link is not None else None
        if isinstance(ser, str) and ser:
            return ser
        plant = getattr(plant, "plant", None)
        seen += 1
    return None


def profile_dir() -> pathlib.Path:
    """Directory of the installed profiles: ``$FALCONLFD_PROFILE_DIR`` or ``~/.config/falconlfd/profiles``."""
    env = os.environ.get("FALCONLFD_PROFILE_DIR")
    d = pathlib.Path(env) if env else pathlib.Path.home() / ".config" / "falconlfd" / "profiles"
    if d.exists() and not d.is_dir():
        where = f"FALCONLFD_PROFILE_DIR={env}" if env else str(d)
        raise InputError(f"{where}: the directory of installed device profiles is a file; "
                         + ("point FALCONLFD_PROFILE_DIR at a directory" if env else "move that file away"))
    return d


def profile_path_for(key: str) -> pathlib.Path:
    """Installed profile path of a device key (USB serial, or ``sim``/``mujoco``/``emulated``)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", key)
    if not safe:
        raise InputError(f"a device key must not be empty, got {key!r}")
    return profile_dir() / f"{safe}.profile.json"


def find_profile(key: str | None) -> DeviceProfile | None:
    """The installed profile of device ``key`` when there is one, else None (a bad one raises)."""
    if not key:
        return None
    path = profile_path_for(key)
    return load_profile(path) if path.exists() else None
