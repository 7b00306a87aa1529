"""The recorder's writer thread: a real-time recording hands its samples to the recorder
(and so to its journal file, its writes and its fsyncs) from a thread of its own.

The loop's thread only stores each sample in a preallocated ring buffer (three numpy
arrays) and advances a counter; the writer thread wakes every ``period`` seconds (and
when the run ends), takes the samples in order and calls ``recorder.append`` for each, so
the journal keeps every sample as before (``DemonstrationRecorder`` flushes it every 50
samples or 50 ms, and fsyncs it every second), only off the loop's thread.

The ring is the bounded queue: if the writer falls ``capacity`` samples behind (a disk
that stopped), the next :meth:`_RecorderWriter.append` raises :class:`RecorderBehindError`
(the recording stops with zero torque and keeps what the journal has) rather than block
the loop or drop a sample. An error of the recorder in the writer thread (a full disk) is
raised in the loop's thread at its next append, and by :meth:`close`.

One writer and one reader: the loop writes the slots and then ``_head``, the writer reads
``_head`` and then the slots below it and writes ``_tail``; under CPython's GIL each of
those assignments is atomic and ordered, so no lock is taken on the loop's path.
"""

from __future__ import annotations

import threading

import numpy as np

from ..plant import PlantError

__all__ = ["RecorderBehindError"]


class RecorderBehindError(PlantError):
    """The recorder's writer thread fell a whole buffer behind the loop."""


class _RecorderWriter:
    """``append``/``close`` like the recorder it wraps, with the writes on a thread of its own."""

    def __init__(self, recorder, capacity: int = 16384, period: float = 0.005) -> None:
        self.recorder = recorder
        self.capacity = int(capacity)
        self._t = np.zeros(self.capacity)
        self._ticks = np.zeros((self.capacity, 3), dtype=np.int64)
        self._buttons = np.zeros(self.capacity, dtype=np.int64)
        self._head = 0  # samples stored by the loop
        self._tail = 0  # samples handed to the recorder
        self._period = float(period)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="falconlfd-recorder", daemon=True)
        self.thread.start()

    # ---- the loop's thread ----------------------------------------------------------------
    def append(self, t: float, ticks, buttons: int = 0) -> None:
        if self.error is not None:
            raise self.error
        head = self._head
        if head - self._tail >= self.capacity:
            raise RecorderBehindError(
                f"the recorder's writer fell {self.capacity} samples behind the loop (is the disk "
                "stalled?); the recording stops, the journal keeps the samples written so far")
        i = head % self.capacity
        self._t[i] = t
        self._ticks[i] = ticks
        self._buttons[i] = buttons
        self._head = head + 1

    @property
    def n_samples(self) -> int:
        return self._head

    # ---- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._drain()
        self._drain()

    def _drain(self) -> None:
        if self.error is not None:
            return
        head = self._head
        cap = self.capacity
        append = self.recorder.append
        try:
            while self._tail < head:
                i = self._tail % cap
                k = self._ticks[i]
                append(float(self._t[i]), (int(k[0]), int(k[1]), int(k[2])), int(self._buttons[i]))
                self._tail += 1
        except BaseException as exc:  # reported to the loop at its next append, and by close()
            self.error = exc

    # ---- the end ----------------------------------------------------------------------------
    def close(self):
        """Hand over every sample left, stop the thread, then close the recorder."""
        self._stop.set()
        self.thread.join()
        self._drain()
        if self.error is not None:
            err = self.error
            try:
                self.recorder.close()  # keeps the journal when it cannot write the file
            except Exception as exc:
                err.add_note(f"closing the recorder also failed: {exc}")
            raise err
        return self.recorder.close()
