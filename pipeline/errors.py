"""Errors a user can fix: bad manifests, bad files, bad options.

The CLI prints an InputError as one line (no traceback) and exits with code 2.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_TASKS_FAILED = 1
EXIT_BAD_INPUT = 2


class InputError(Exception):
    """A problem with something the user gave us; the message names the file, field or value."""
