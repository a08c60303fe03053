"""User errors in one line: the CLI's contract is exit 2 and one line naming the field.

Pydantic's errors are several lines long (every problem, with a documentation link);
:func:`one_line` keeps the first problem and counts the others. Every layer that
validates user input with pydantic (scenarios, checkpoints, campaign files, the CLI)
reports through it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from pydantic import ValidationError

__all__ = ["UnreadableFile", "one_line", "read_bounded"]

MAX_TEXT_BYTES = 64 << 20  # a campaign file, a checkpoint's metadata: far below this


def one_line(err: ValidationError) -> str:
    """The first problem of a pydantic error as 'field.path: message'."""
    first = err.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "campaign"
    message, shown = first["msg"], first["type"] not in ("missing", "value_error")
    if first["type"] == "value_error":  # our own validators' messages already say what is wrong
        message = message.removeprefix("Value error, ")
    extra = f" (got {first['input']!r})" if shown and "input" in first else ""
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{where}: {message}{extra}{more}"[:400]


class UnreadableFile(ValueError):
    """A user's file that is not a regular file of bounded size (one line, naming it)."""


def read_bounded(path: str | Path, limit: int = MAX_TEXT_BYTES, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (a ``what``, for the message), refusing in one
    line what is not one (a folder, a FIFO that would block, a device such as
    ``/dev/zero`` behind a link) and a file over ``limit`` bytes (never read whole)."""
    path = Path(path)
    try:
        info = os.stat(path)  # follows links: the file a link names is what is read
    except FileNotFoundError:
        raise FileNotFoundError(2, "no such file", str(path)) from None
    except OSError as err:
        raise UnreadableFile(f"{path}: cannot be read ({err.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise UnreadableFile(f"{path}: a folder, not a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise UnreadableFile(f"{path}: not a regular file (a pipe, socket or device)")
    if info.st_size > limit:
        raise UnreadableFile(f"{path}: {info.st_size:,} bytes, over the {limit:,} read here")
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as err:
        raise UnreadableFile(f"{path}: cannot be read ({err.strerror})") from None
    if len(data) > limit:  # it grew while being read
        raise UnreadableFile(f"{path}: over the {limit:,} bytes read here")
    return data
