"""One training process per run folder: an exclusive lock on `<logdir>/run.lock`.

Two processes training the same logdir would interleave their replay, checkpoints and
metrics. `train.py` takes the lock before the trainer writes anything and holds it until
the process ends; a second `train.py` on that folder exits with `BUSY_EXIT` and names the
holder, and a sweep skips a run whose lock another process holds (so two sweeps started
side by side on one root share its runs). The lock is the kernel's (`flock`): a process
that dies, even by SIGKILL, releases it, so a stale `run.lock` file never blocks a resume.
"""
from __future__ import annotations

import fcntl
import os
import pathlib
import time
from typing import IO

LOCK_NAME = "run.lock"
BUSY_EXIT = 75  # sysexits' EX_TEMPFAIL: try again later


class RunBusy(RuntimeError):
    """Another process is training this run folder."""


def _read_pid(path: pathlib.Path) -> str:
    try:
        return path.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


class RunLock:
    """This process's lock on a run folder (see `acquire`)."""

    def __init__(self, handle: IO[str], path: pathlib.Path, created: list[pathlib.Path]) -> None:
        self.handle, self.path, self.created = handle, path, created

    def release(self, discard: bool = False) -> None:
        """Release the lock; with `discard` (the run never started) also remove the lock
        file and the folders `acquire` created, so a refused start leaves nothing behind."""
        self.handle.close()
        if discard:
            self.path.unlink(missing_ok=True)
            for folder in self.created:  # innermost first
                try:
                    folder.rmdir()
                except OSError:  # not empty: something else is in it now
                    break


def acquire(logdir: pathlib.Path, attempts: int = 20, wait_s: float = 0.05) -> RunLock:
    """Create `logdir` if needed and lock it for this process until `release` or the
    process's end. A `holder` probe holds the lock for microseconds, so a few `attempts`
    are made; raises RunBusy, naming the holder's pid, if another process keeps it."""
    created = [p for p in (logdir, *logdir.parents) if not p.exists()]
    logdir.mkdir(parents=True, exist_ok=True)
    path = logdir / LOCK_NAME
    handle = open(path, "a+")
    for attempt in range(attempts):
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if attempt + 1 == attempts:
                handle.close()
                raise RunBusy(f"{logdir} is being trained by another process (pid "
                              f"{_read_pid(path)}); wait for it to finish or stop it, "
                              f"then rerun") from None
            time.sleep(wait_s)
    handle.truncate(0)
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return RunLock(handle, path, created)


def holder(logdir: pathlib.Path) -> str | None:
    """The pid (as written) of the process that holds `logdir`'s lock, or None if free."""
    path = logdir / LOCK_NAME
    if not path.exists():
        return None
    with open(path) as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_pid(path)
        fcntl.flock(handle, fcntl.LOCK_UN)
    return None
