"""The one exception type for problems a user causes: a bad option, file, config or directory.

`UserError` subclasses ValueError, so `except ValueError` still catches it. The `rap` command prints a UserError
as one line (`rap: error: ...`, exit code 2); a plain ValueError is a bug and keeps its traceback. Its message
says what is wrong and what to do instead.
"""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(ValueError):
    """Something the user can fix: the message names the problem and the way out."""
