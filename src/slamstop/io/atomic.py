"""Atomic file writes and output folders: an output file is either complete or absent.

* :func:`atomic_path` / :func:`write_text_atomic`: write to a temporary file beside the
  target and rename it into place (atomic on POSIX).
* :func:`save_figure`: a matplotlib figure saved atomically in one or more formats.
* :func:`output_dir`: create (or reuse) an output folder, with a one-line
  :class:`~slamstop.errors.SlamstopError` when it cannot be.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import SlamstopError

__all__ = ["atomic_path", "write_text_atomic", "save_figure", "output_dir"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary file name beside ``path``; write to it inside the ``with`` block.

    On success the file is renamed onto ``path`` (atomic on POSIX) with the usual permissions
    (0666 minus the umask); on any error it is removed and ``path`` is left as it was.

    Raises:
        SlamstopError: ``path`` is an existing directory, or no file can be created beside it
            (a missing or read-only folder, ``/proc``); nothing is written then.
    """
    target = Path(path)
    if target.is_dir():
        raise SlamstopError(f"cannot write {target}: it is a directory")
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + target.suffix, dir=target.parent)
    except OSError as exc:
        raise SlamstopError(f"cannot write {target}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write a UTF-8 text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def save_figure(fig: Any, path: str | os.PathLike[str], *, formats: Sequence[str] | None = None,
                dpi: int = 110, tight: bool = True) -> list[Path]:
    """Save a matplotlib ``Figure`` atomically; returns the files written.

    Without ``formats`` the file is ``path`` in the format its suffix names; with
    ``formats`` (e.g. ``("png", "svg")``) one file per format, ``path`` with that suffix.
    """
    base = Path(path)
    targets = [base] if formats is None else [base.with_suffix(f".{ext}") for ext in formats]
    for target in targets:
        fmt = target.suffix.lstrip(".").lower() or "png"
        with atomic_path(target) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt, bbox_inches="tight" if tight else None)
    return targets


def output_dir(path: str | os.PathLike[str]) -> Path:
    """Create the output folder ``path`` (and its parents) if needed and return it.

    Raises:
        SlamstopError: ``path`` is empty, is an existing file, or cannot be created.
    """
    if not os.fspath(path):
        raise SlamstopError("the output folder must not be empty (give --out DIR)")
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SlamstopError(f"cannot create output folder {out}: a file of that name exists") from None
    except OSError as exc:
        raise SlamstopError(f"cannot create output folder {out}: {exc.strerror or exc}") from None
    return out
