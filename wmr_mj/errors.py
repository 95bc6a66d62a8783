"""The error types a command turns into one line: bad input (exit status 2) and an output that
could not be written (exit status 1)."""

from __future__ import annotations

import errno
import os
from typing import Any


class InputError(Exception):
    """Bad input from a user: a flag, a config key, a file.

    The message names the input, the value received and what is allowed, in one line.
    """

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; allowed: {allowed}")


def require(condition: bool, field: str, value: Any, allowed: str) -> None:
    """Raise InputError(field, value, allowed) unless condition holds."""
    if not condition:
        raise InputError(field, value, allowed)


class OutputError(Exception):
    """A file or folder that could not be written: a full disk, a folder where a file must go, no
    permission. Every command turns it into one line naming the file and exit status 1.

    Raised in place of the OSError, naming the file the user asked for (never a temporary name).
    """

    def __init__(self, path: str | os.PathLike[str], reason: str, action: str = "write") -> None:
        # The arguments are the exception's args, so that it crosses a process pool intact.
        super().__init__(str(path), reason, action)
        self.path = str(path)
        self.reason = reason
        self.action = action

    def __str__(self) -> str:
        return f"cannot {self.action} {self.path}: {self.reason}"

    @classmethod
    def from_os(cls, path: str | os.PathLike[str], err: OSError, action: str = "write"
                ) -> OutputError:
        name = errno.errorcode.get(err.errno or 0)
        reason = err.strerror or str(err) or type(err).__name__
        return cls(path, f"{reason} ({name})" if name else reason, action)
