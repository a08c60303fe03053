"""User errors in one line: the CLI's contract is exit 2 and one line naming the field.

Pydantic's errors are several lines long (every problem, with a documentation link);
:func:`one_line` keeps the first problem and counts the others. Every layer that
validates user input with pydantic (scenarios, checkpoints, campaign files, the CLI)
reports through it.
"""

from __future__ import annotations

from pydantic import ValidationError

__all__ = ["one_line"]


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
