"""Atomic file writing: a crash never leaves a half-written file in place."""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
import tempfile
from collections.abc import Iterator

__all__ = ["atomic_path", "atomic_h5"]


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()
#: errno values of a full file system (or quota, or file size limit) while writing an output.
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[pathlib.Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    Write the whole file to the yielded path (with h5py, numpy, open(...)); when the block
    ends without an exception the file is fsync'd and renamed over ``path`` (``os.replace``
    is atomic on POSIX within one file system). On an exception the temporary file is
    removed and ``path`` is left as it was.
    """
    target = pathlib.Path(path)
    parent = target.parent if str(target.parent) else pathlib.Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{target}: directory {parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
    tmp_path = pathlib.Path(tmp)
    try:
        try:
            yield tmp_path
        except OSError as exc:  # name the file the user asked for, not the temporary one
            text = str(exc)
            if exc.filename is None and exc.errno in _DISK_FULL:  # a write to the target's file system
                raise OSError(exc.errno, f"{target}: {exc.strerror or text}") from None
            if tmp_path.name in text:
                if exc.strerror:
                    raise OSError(exc.errno, f"{target}: {exc.strerror}") from None
                raise OSError(exc.errno, text.replace(str(tmp_path), str(target))
                              .replace(tmp_path.name, target.name)) from None
            raise
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, target)
        with contextlib.suppress(OSError):  # make the rename itself durable
            dfd = os.open(parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike[str]):
    """Yield an ``h5py.File`` built in memory; on success its bytes are written to ``path``
    through :func:`atomic_path` with plain file I/O.

    HDF5 writing straight to a full disk fails in its flushes and destructors (errors
    printed from ``__dealloc__``, then a crash of the whole process); written this way a full
    disk is one ``OSError`` (ENOSPC) naming ``path``, the temporary file is removed and the
    old file stays. On an exception in the block nothing is written.
    """
    import io

    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        yield f
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(buf.getbuffer())
