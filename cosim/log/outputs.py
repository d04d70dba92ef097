"""The files a run writes, claimed before its first step (RELIABILITY "Logs are never lost").

- :func:`check_writable`: a path the run will write (the log, its layout, the metrics) must not
  be a directory and its folder must be creatable and writable; otherwise the run stops at once
  (exit 5), not after the whole run.
- :class:`LogLock`: one writer per log. The run holds an exclusive ``flock`` on
  ``<log>.lock`` (holding its PID) from before the first step until the log is renamed into
  place. A second run on the same path stops at once with a :class:`OutputError` naming the
  other run's PID, and never touches the first run's ``.partial``. The kernel releases the lock
  of a killed process, so a stale ``.lock`` file never blocks a later run; a forked writer
  process inherits the lock and holds it until it has finished the log.
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from pathlib import Path
from types import TracebackType

__all__ = ["OutputError", "LogLock", "check_writable", "lock_path"]


class OutputError(RuntimeError):
    """An output of the run cannot be written (exit 5): a directory, no permission, or a log
    another run is writing."""


def lock_path(log: Path) -> Path:
    return log.with_name(log.name + ".lock")


def _folder(path: Path, what: str) -> None:
    """Refuse a directory as a file name; create the file's folder."""
    if path.is_dir():
        raise OutputError(f"{what} {path} is a directory; give a file name (e.g. {path}/run.mcap)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{what} {path}: cannot create its folder: {err.strerror}") from None


def check_writable(path: Path, what: str) -> None:
    """Raise OutputError unless ``path`` can be created or replaced by this process."""
    _folder(path, what)
    if path.exists():
        if not os.access(path, os.W_OK):
            raise OutputError(f"{what} {path}: the file exists and is not writable")
        return
    try:  # the one sure test (root passes os.access on read-only file systems such as /proc)
        path.open("x").close()
    except OSError as err:
        raise OutputError(f"{what} {path}: cannot create it: {err.strerror}") from None
    path.unlink()


def _holder(fd: int, wait_s: float = 2.0) -> str:
    """The PID the lock's holder wrote; it writes it just after locking, so wait a little."""
    deadline = time.monotonic() + wait_s
    while True:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if text or time.monotonic() > deadline:
            return text or "unknown"
        time.sleep(0.01)


class LogLock:
    """Exclusive claim on a log path for the lifetime of one run (a context manager)."""

    def __init__(self, log: Path):
        self.log = Path(log)
        self.path = lock_path(self.log)
        self._fd: int | None = None

    def acquire(self) -> LogLock:
        _folder(self.log, "log")
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise OutputError(f"log {self.log}: cannot create {self.path.name}: "
                                  f"{err.strerror}") from None  # fmt: skip
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                holder = _holder(fd)
                os.close(fd)
                if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputError(f"log {self.log}: cannot lock it: {err.strerror}") from None
                raise OutputError(
                    f"log {self.log} is being written by another run (PID {holder}); wait for it "
                    "to end or choose another --out"
                ) from None
            # the holder before us may have removed the file between our open and our lock:
            # then we locked a file nobody else will see; start again on the current one
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return self
            os.close(fd)

    def release(self) -> None:
        """Remove the lock file, then unlock (in this order: see acquire); idempotent."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> LogLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        self.release()
