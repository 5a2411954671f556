"""The one domain error type. The CLI turns it into a clean message and exit code 1."""

from __future__ import annotations


class DualadError(Exception):
    """A user-facing problem: bad input, a missing file, a failed model call.

    The message must name the file and the place (a JSON path, a line, a setting) so that the
    user can fix it without a traceback.
    """
