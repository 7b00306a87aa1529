"""Sound cues for scanning: one tone per item, played without a display.

A cue is a short sine tone whose pitch marks the item (a pentatonic step per item), so a
child who cannot see the LEDs hears the scan. It is played by the first audio player found
(``aplay`` from ALSA, ``paplay`` from PulseAudio or PipeWire, ``pw-play``), which works
without a display server; with none, cues are silent (the session says so once). The tone
is made with numpy and written as a WAV file with the standard library.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import wave

import numpy as np

__all__ = ["tone_wav", "make_cue", "PLAYERS"]

PLAYERS = ("aplay", "paplay", "pw-play")
_PENTATONIC = (0, 2, 4, 7, 9)


def tone_wav(item: int, *, duration: float = 0.25, rate: int = 22050, base_hz: float = 440.0) -> bytes:
    """A WAV file (bytes) of the tone for ``item``: a sine with 20 ms fades."""
    octave, step = divmod(int(item), len(_PENTATONIC))
    f = base_hz * 2.0 ** (octave + _PENTATONIC[step] / 12.0)
    n = int(duration * rate)
    t = np.arange(n) / rate
    y = np.sin(2 * np.pi * f * t)
    ramp = min(int(0.02 * rate), n // 2)
    env = np.ones(n)
    env[:ramp] = np.linspace(0, 1, ramp)
    env[n - ramp:] = np.linspace(1, 0, ramp)
    pcm = (0.4 * 32767 * y * env).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())
    return buf.getvalue()


def make_cue(player: str | None = None):
    """``cue(item, name)`` playing the item's tone through an audio player, or None if none
    is installed."""
    found = (shutil.which(p) for p in PLAYERS if shutil.which(p))
    exe = shutil.which(player) if player else next(found, None)
    if exe is None:
        return None

    def cue(item: int, name: str) -> None:
        proc = subprocess.Popen([exe, "-"] if not exe.endswith("aplay") else [exe, "-q", "-"],
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            proc.stdin.write(tone_wav(item))
            proc.stdin.close()
        except OSError:
            proc.kill()

    return cue
