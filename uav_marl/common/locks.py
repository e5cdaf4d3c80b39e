"""One writer per file or folder: an exclusive ``flock`` on a lock file beside it.

The lock file holds its holder (PID, host, command line), so a second process is refused in one
line naming it. The kernel drops a ``flock`` with its process, so a lock left by a process that is
gone (killed, crashed) is simply taken over; a holder removes the file on release (nothing left
behind), and a process that waited on a file removed under it takes the one now at its path.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
from pathlib import Path


class FileLock:
    """Exclusive lock on ``path`` (created with its folder); ``busy`` is the message a second
    process gets, as ``error(busy + "; held by ...")``. A context manager, or ``acquire`` /
    ``release``."""

    def __init__(self, path: str | Path, busy: str, error: type[Exception] = ValueError):
        self.path = Path(path)
        self.busy = busy
        self.error = error
        self._file = None
        self._made: list[Path] = []

    def acquire(self) -> FileLock:
        missing = [p for p in (self.path.parent, *self.path.parent.parents) if not p.exists()]
        self._made = missing[::-1]  # the folders this lock makes, outermost first: gone again on release if empty
        for _ in range(100):
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                lock = open(self.path, "a+")
            except OSError as exc:
                raise self.error(f"cannot write {self.path.parent}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                lock.close()
                raise self.error(f"{self.busy}; held by {self.holder()}") from None
            except OSError as exc:  # a file system without flock (some NFS mounts)
                lock.close()
                raise self.error(f"cannot lock {self.path}: {exc.strerror or exc}") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(lock.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                lock.close()  # removed by its holder while we opened it: take the one now there
                continue
            self._file = lock
            try:
                lock.seek(0)
                lock.truncate()
                lock.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                       "command": " ".join(sys.argv)[:300]}))
                lock.flush()
            except OSError as exc:  # a full disk: the lock is not taken, nothing left behind
                self.release()
                raise self.error(f"cannot write {self.path}: {exc.strerror or exc}") from None
            return self
        raise self.error(f"cannot lock {self.path}")  # pragma: no cover

    def holder(self) -> str:
        """Who holds the lock, as its file says: ``process PID on HOST (COMMAND)``."""
        try:
            info = json.loads(self.path.read_text())
            return f"process {info['pid']} on {info['host']} ({info['command']})"
        except (OSError, ValueError, KeyError, TypeError):
            return f"another process (lock file {self.path})"

    def release(self) -> None:
        """Remove the lock file while holding it, then release it (and the folders it made, if
        nothing else was written there)."""
        if self._file is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass
        try:
            self._file.close()
        finally:
            self._file = None
            for folder in reversed(self._made):
                try:
                    folder.rmdir()
                except OSError:  # not empty (the run wrote there), or gone
                    break

    def __enter__(self) -> FileLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
