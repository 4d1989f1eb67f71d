"""The one user-error type of the package.

:class:`ConfigError` marks a bad *user input*: an unknown name, a value out of
range, a malformed recipe, a missing or unusable file. The ``daecrit`` command
prints it as one line naming the bad value and exits with code 2; any other
exception is a bug and keeps its traceback. It subclasses ``ValueError`` so
code that catches ``ValueError`` keeps working.
"""
from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A bad user input (name, range, recipe key, file); reported without a traceback."""
