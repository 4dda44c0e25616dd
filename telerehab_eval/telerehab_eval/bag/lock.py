"""Who is writing a bag: the writer holds a lock in the bag folder while it writes.

A bag being written has no metadata.yaml yet (rosbag2 writes it last), and neither has a bag
whose recorder was killed; only the second needs `repair`. So a :class:`BagSink` holds an
exclusive ``flock`` on ``BAG/.writing`` (the file holds its pid) from the moment it creates
the folder until the bag is complete (or the writing failed). The kernel drops the lock
when the process ends, SIGKILL included, so a lock file left behind by a killed recorder is
not held: :func:`writer_of` tells a live writer (a run recording, or closing its bag) from
an interrupted recording. Readers and `repair` ask before they touch the folder.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

__all__ = ["LOCK_NAME", "WriteLock", "writer_of"]

LOCK_NAME = ".writing"


class WriteLock:
    """The lock a bag's writer holds on ``folder`` (which must exist) until :meth:`release`."""

    def __init__(self, folder: str | Path):
        self.path = Path(folder) / LOCK_NAME
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError:
            os.close(fd)
            raise
        self._fd: int | None = fd

    def release(self) -> None:
        """The bag is complete (or will not be): remove the lock file, then let go."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            self.path.unlink()
        except OSError:
            pass                     # the folder went away (a failed bag is removed)
        os.close(fd)


def writer_of(folder: str | Path) -> int | None:
    """The pid of the live process writing the bag in ``folder`` (0 if it holds the lock
    but its pid is unreadable), or None when nobody writes it (no lock file, or one left by
    a writer that died)."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.read(fd, 32).decode("ascii", "replace").strip()
            return int(text) if text.isdigit() else 0
        except OSError:
            return None
        return None
    finally:
        os.close(fd)
