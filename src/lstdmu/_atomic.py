"""Safe files: atomic writes, stale temporary files cleaned, only regular files read.

Every file lstdmu writes goes through :func:`atomic_path` (or :func:`atomic_open`):
the data is written to ``.NAME.<16 hex>.tmp`` beside the target, flushed, then
renamed over it, so a reader sees the old file or the new one, never a partial
one. The writer holds an exclusive ``flock`` on its temporary file for the
whole write; a temporary file that nobody holds is the leftover of a killed
write. The next write to the same target removes those of that target;
:func:`clean_temporary` (``lstdmu clean OUT``) removes them under a folder.

Nothing is written through a symlink: the temporary file is created with
``O_CREAT | O_EXCL | O_NOFOLLOW`` (and written through that descriptor), and the
rename replaces a symlink at the target by the new file, leaving what it pointed
to untouched. :func:`create_nofollow` opens other files lstdmu creates in a folder
it may not own (the folder lock) the same way.

Readers call :func:`open_regular`: FIFOs, devices, sockets and folders (also
behind a symlink) are refused by name before anything is read, so a FIFO named
``x.npz`` cannot block a load and ``/dev/zero`` cannot feed one without end.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .errors import DataError

try:  # POSIX; elsewhere staleness falls back to the age of the file
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "atomic_open",
    "atomic_path",
    "clean_temporary",
    "check_regular",
    "create_nofollow",
    "open_regular",
    "stale_temporary",
]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_TMP = re.compile(r"\.(?P<target>.+)\.[0-9a-f]{16}\.tmp")
# Without flock, a temporary file untouched this long is taken as abandoned.
_STALE_AGE_S = 24 * 3600.0


# ------------------------------------------------------------------- reading
def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_regular(path: str | os.PathLike, what: str = "file") -> os.stat_result:
    """``os.stat(path)`` (through symlinks) if it is a regular file, else ``DataError``.

    A missing path raises ``FileNotFoundError``. Nothing is opened.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise DataError(f"{path}: expected a regular {what}, got {_kind_of(st.st_mode)}")
    return st


def open_regular(path: str | os.PathLike, what: str = "file") -> IO[bytes]:
    """Open a regular file for binary reading; refuse anything else by name, unread.

    The path is checked with ``os.stat`` first; the open itself is non-blocking and
    checked again with ``fstat`` (the path may have been swapped in between).
    """
    check_regular(path, what)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise DataError(f"{path}: expected a regular {what}, got {_kind_of(st.st_mode)}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | os.PathLike, what: str = "file") -> bytes:
    """The bytes of a regular file (see :func:`open_regular`)."""
    with open_regular(path, what) as fh:
        return fh.read()


# ------------------------------------------------------------- temp files
def _lock(fd: int, blocking: bool) -> bool | None:
    """Take the exclusive flock: True, False if another holds it, None where unsupported."""
    if fcntl is None:  # pragma: no cover - Windows
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    except OSError:  # a file system without locks (some network or FUSE mounts)
        return None
    return True


def _old(st: os.stat_result) -> bool:
    return time.time() - st.st_mtime >= _STALE_AGE_S


def _remove_if_stale(path: Path, dry_run: bool = False) -> bool:
    """Remove ``path`` if no live writer holds it; True if it was (or would be) removed.

    Without file locks, a temporary file untouched for a day counts as abandoned.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(st.st_mode):
        return False
    try:
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
        fd = os.open(path, flags)
    except OSError:
        return False
    try:
        locked = _lock(fd, blocking=False)
        if locked is False or (locked is None and not _old(st)):
            return False  # a live writer holds it (or may)
        if dry_run:
            return True
        # Only unlink the file we locked (a new writer may have reused the name).
        try:
            same = os.path.samestat(os.fstat(fd), os.lstat(path))
        except FileNotFoundError:
            return False
        if same:
            path.unlink(missing_ok=True)
        return same
    finally:
        os.close(fd)


def stale_temporary(folder: str | os.PathLike, target: str | None = None) -> list[Path]:
    """Temporary files in ``folder`` (not below) that no writer holds (of ``target`` only)."""
    out = []
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return out
    for entry in entries:
        m = _TMP.fullmatch(entry.name)
        if m is None or (target is not None and m.group("target") != target):
            continue
        if _remove_if_stale(Path(entry.path), dry_run=True):
            out.append(Path(entry.path))
    return sorted(out)


def clean_temporary(folder: str | os.PathLike, *, dry_run: bool = False) -> list[Path]:
    """Remove the temporary files of interrupted writes anywhere under ``folder``.

    A temporary file (``.NAME.<16 hex>.tmp``) is removed only when no running
    writer holds it. Symlinked folders are not followed. Returns the files
    removed (with ``dry_run``: the ones that would be), sorted.
    """
    root = Path(folder)
    st = os.stat(root)
    if not stat.S_ISDIR(st.st_mode):
        raise DataError(f"{root}: expected a folder, got {_kind_of(st.st_mode)}")
    removed = []
    for dirpath, _dirs, files in os.walk(root, followlinks=False):
        for name in files:
            if _TMP.fullmatch(name) and _remove_if_stale(Path(dirpath) / name, dry_run):
                removed.append(Path(dirpath) / name)
    return sorted(removed)


def create_nofollow(path: str | os.PathLike, what: str = "file") -> int:
    """Open (creating it if missing) a regular file for read-write, never through a symlink.

    Returns the descriptor. A symlink, FIFO, device or folder at ``path``, or a file
    with other hard links, is refused with a :class:`~lstdmu.errors.DataError` naming
    it; nothing is written through it.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise DataError(
            f"{path}: expected a regular {what} or none, got a symlink (to "
            f"{os.readlink(path)!r}); lstdmu does not write through links: remove it"
        )
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise DataError(f"{path}: expected a regular {what} or none, got {_kind_of(st.st_mode)}")
    flags = os.O_RDWR | os.O_CREAT | _NOFOLLOW | _CLOEXEC | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError:
        if os.path.islink(path):  # swapped in since the lstat (ELOOP)
            raise DataError(
                f"{path}: expected a regular {what} or none, got a symlink; lstdmu does not "
                "write through links: remove it"
            ) from None
        raise
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
        os.close(fd)
        kind = _kind_of(st.st_mode) if not stat.S_ISREG(st.st_mode) else "a hard link"
        raise DataError(
            f"{path}: expected a regular {what} or none, got {kind} (a file with "
            f"{st.st_nlink} names: writing it would change the others)"
            if kind == "a hard link"
            else f"{path}: expected a regular {what} or none, got {kind}"
        )
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return fd


def _create_locked(path: Path) -> tuple[Path, int]:
    """A fresh temporary file beside ``path``, flock-ed by us; returns it and its fd."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
        # os.open with 0o666 honours the umask (mkstemp would leave the file private, 0o600)
        # O_EXCL | O_NOFOLLOW: a name planted beforehand (a symlink) is never opened
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o666)
        except FileExistsError:
            continue
        _lock(fd, blocking=True)
        try:  # a cleaner may have removed it between the create and the lock
            if os.path.samestat(os.fstat(fd), os.lstat(tmp)):
                return tmp, fd
        except FileNotFoundError:
            pass
        os.close(fd)
    raise OSError(f"{path}: could not create a temporary file beside it")  # pragma: no cover


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def _atomic(path: str | os.PathLike) -> Iterator[tuple[Path, int]]:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for old in stale_temporary(path.parent, path.name):
        _remove_if_stale(old)
    tmp, fd = _create_locked(path)
    try:
        yield tmp, fd
        try:  # the name still holds the file we created (not a file or link swapped in)
            same = os.path.samestat(os.fstat(fd), os.lstat(tmp))
        except FileNotFoundError:
            same = False
        if not same:
            raise DataError(f"{tmp}: expected the temporary file lstdmu created, got another")
        os.fsync(fd)  # data on disk before the rename makes it visible
        os.replace(tmp, path)  # a symlink at ``path`` is replaced, its target left alone
    except BaseException:
        with contextlib.suppress(OSError):
            if os.path.samestat(os.fstat(fd), os.lstat(tmp)):
                tmp.unlink()
        raise
    finally:
        os.close(fd)  # releases the lock
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it over ``path``.

    A failure at any point leaves the old file (if any) untouched and removes the
    temporary file; the temporary files that killed writes of the same target
    left behind are removed first. Prefer :func:`atomic_open`, which writes through
    the descriptor of the file created; here the name is checked to still be that
    file before the rename.
    """
    with _atomic(path) as (tmp, _fd):
        yield tmp


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator[IO[Any]]:
    """:func:`atomic_path` as an open file (text files: UTF-8, no newline translation).

    The file is the descriptor created with ``O_EXCL | O_NOFOLLOW``, never reopened by name.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: expected 'w' or 'wb', got {mode!r}")
    kwargs: dict[str, Any] = {"encoding": "utf-8", "newline": ""} if mode == "w" else {}
    with _atomic(path) as (_tmp, fd):
        with os.fdopen(os.dup(fd), mode, **kwargs) as fh:
            yield fh
