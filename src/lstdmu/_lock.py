"""The lock of an output folder: one lstdmu process at a time writes into it.

Used by sweeps (:mod:`lstdmu.experiments.sweep`), ``lstdmu reproduce`` and ``lstdmu learn``.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ._atomic import create_nofollow
from ._json import loads_limited
from .errors import DataError

__all__ = ["LOCK_NAME", "SweepWarning", "folder_lock"]

#: The lock file of an output folder (see :func:`folder_lock`).
LOCK_NAME = ".lstdmu.lock"


class SweepWarning(UserWarning):
    """A message of a sweep: a run file set aside as corrupt, a stale lock taken over."""


def _notify_default(message: str) -> None:
    warnings.warn(message, SweepWarning, stacklevel=4)


try:  # POSIX advisory locks: released by the kernel when the holder dies
    import fcntl as _fcntl
except ImportError:  # pragma: no cover - Windows
    _fcntl = None

_HELD: dict[str, int] = {}  # folders this process holds, with the nesting depth


def _pid_alive(pid: Any) -> bool:
    if type(pid) is not int or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def _read_lock(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode("utf-8", "replace")
        info = loads_limited(text, "lock file") if text.strip() else {}
    except (OSError, DataError):
        return {"unreadable": True}
    return info if isinstance(info, dict) else {"unreadable": True}


def _describe_holder(info: Mapping[str, Any]) -> str:
    if info.get("unreadable") or not info:
        return "another process"
    cmd = " ".join(map(str, info.get("command") or [])) or "?"
    return (
        f"process {info.get('pid')} on {info.get('host')} (started {info.get('started_at')}, "
        f"settings {json.dumps(info.get('settings'))}, command: {cmd})"
    )


def _try_lock(fd: int) -> bool:
    if _fcntl is None:  # pragma: no cover - no flock: the pid in the file decides
        info = _read_lock(fd)
        return not (
            info and _pid_alive(info.get("pid")) and info.get("host") == socket.gethostname()
        )
    try:
        _fcntl.flock(fd, _fcntl.LOCK_EX | _fcntl.LOCK_NB)
    except OSError:
        return False
    return True


@contextlib.contextmanager
def folder_lock(
    out_dir: str | os.PathLike[str],
    settings: Mapping[str, Any] | None = None,
    *,
    notify: Callable[[str], None] | None = None,
) -> Iterator[Path]:
    """Hold ``out_dir`` for this process while the block runs (``out_dir/.lstdmu.lock``).

    The lock file records the holder's pid, host, start time, command line and
    ``settings``. Another process asking for the folder gets a
    :class:`~lstdmu.errors.DataError` naming the holder. A lock left by a process that
    died (the kernel released its ``flock``) is taken over, and ``notify`` (default: a
    :class:`SweepWarning`) says so. Re-entrant in the same process. The lock file is
    removed on exit. A symlink (or anything but a regular file) at the lock's name is
    refused with a :class:`~lstdmu.errors.DataError`: nothing is written through it.
    """
    out = Path(out_dir)
    key = str(out.resolve())
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield out / LOCK_NAME
        finally:
            _HELD[key] -= 1
        return
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    while True:
        try:  # never through a symlink: it could point to any file of the user's
            fd = create_nofollow(path, "lock file")
        except OSError as exc:
            raise DataError(
                f"{out}: expected a writable output folder, cannot create its lock file "
                f"{path} ({exc.strerror or exc})"
            ) from exc
        if not _try_lock(fd):
            info = _read_lock(fd)
            os.close(fd)
            raise DataError(
                f"{out}: expected an output folder no other lstdmu process is using, got one "
                f"held by {_describe_holder(info)}. Wait for it to finish (rerunning then "
                f"resumes), or use another output folder. The lock is {path}"
            )
        try:  # the file may have been removed by its last holder between open and flock
            same = os.path.samestat(os.lstat(path), os.fstat(fd))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        previous = _read_lock(fd)
        if previous:
            state = "no longer holds it" if _pid_alive(previous.get("pid")) else "is not running"
            (notify or _notify_default)(
                f"{out}: took over the stale lock of {_describe_holder(previous)}: "
                f"that process {state}"
            )
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": list(sys.argv),
            "settings": json.loads(json.dumps(settings or {}, default=str)),
        }
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(info) + "\n").encode())
        os.fsync(fd)
        _HELD[key] = 1
        try:
            yield path
        finally:
            del _HELD[key]
            with contextlib.suppress(OSError):
                path.unlink()  # while still locked, so no one holds a removed file
    finally:
        os.close(fd)
