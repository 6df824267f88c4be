"""Opening input files: regular files only, refused at once otherwise.

Every reader of slamstop opens its input through :func:`open_regular` (or checks it with
:func:`check_regular` when a library opens the path itself). A FIFO, a character or block
device (``/dev/zero``), a socket or a directory given where a file is expected is a
:class:`~slamstop.errors.FormatError` raised before anything is read, never a hang or an
endless read. The file is opened with ``O_NONBLOCK`` and checked with ``fstat`` on the open
descriptor, so opening a FIFO does not block and the check and the read see the same file.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO

from ..errors import FormatError

__all__ = ["open_regular", "check_regular", "read_bytes_regular", "read_text_regular", "shorten", "clip"]

PathLike = str | os.PathLike[str]


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _refuse(path: PathLike, mode: int) -> FormatError:
    kind = _kind(mode)
    what = kind if kind.startswith("not") else f"is {kind}, not a regular file"
    return FormatError(what, path)


def check_regular(path: PathLike) -> Path:
    """``path`` as a Path if it names an existing regular file (symlinks followed).

    Raises:
        FormatError: ``path:`` no such file / is a directory / is a FIFO, device or socket /
            cannot be read (permission).
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FormatError("no such file", p) from None
    except (OSError, ValueError) as exc:  # ValueError: an embedded NUL byte in the name
        raise FormatError(f"cannot read: {getattr(exc, 'strerror', None) or exc}", p) from None
    if not stat.S_ISREG(st.st_mode):
        raise _refuse(p, st.st_mode)
    return p


def open_regular(path: PathLike) -> BinaryIO:
    """Open ``path`` for binary reading if it is a regular file (the caller closes it).

    Raises:
        FormatError: as :func:`check_regular`; the FIFO case is refused without blocking.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FormatError("no such file", p) from None
    except IsADirectoryError:
        raise FormatError("is a directory, not a regular file", p) from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a socket, or a FIFO opened for writing only
            raise FormatError("not a regular file", p) from None
        raise FormatError(f"cannot read: {exc.strerror or exc}", p) from None
    except ValueError as exc:  # an embedded NUL byte in the name
        raise FormatError(f"cannot read: {exc}", p) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise _refuse(p, mode)
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes_regular(path: PathLike) -> bytes:
    """The bytes of a regular file (see :func:`open_regular`)."""
    with open_regular(path) as fh:
        try:
            return fh.read()
        except OSError as exc:
            raise FormatError(f"cannot read: {exc.strerror or exc}", path) from None


def read_text_regular(path: PathLike, encoding: str = "utf-8") -> str:
    """The text of a regular file; a byte that is not ``encoding`` is a FormatError."""
    data = read_bytes_regular(path)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise FormatError(f"not {encoding.upper()} text (byte {exc.start + 1})", path, line) from None


def shorten(text: str, limit: int = 40) -> str:
    """``repr(text)`` for an error message, cut to ``limit`` characters: ``'99999…' (4301 characters)``."""
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}… ({len(text)} characters)"


def clip(text: str, limit: int = 100) -> str:
    """``text`` for an error message: its first line, cut to ``limit`` characters."""
    first = text.splitlines()[0] if text else ""
    return first if len(first) <= limit else first[:limit] + "…"
