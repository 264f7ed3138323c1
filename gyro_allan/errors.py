"""One small error hierarchy for the package.

The CLI catches only these and prints ``error: <what> — <how to fix>``; anything
else is a bug and may show its traceback.
"""

from __future__ import annotations


class GyroAllanError(Exception):
    """Base class of every error this package raises on purpose."""


class InputError(GyroAllanError):
    """Bad input data or arguments (file, column, units, samples, rate)."""


class NoMessagesError(InputError):
    """A bag (or a recorder segment) holds no message of the topic at all."""


class FitError(GyroAllanError):
    """The noise model cannot be fitted or used."""


class ProtocolError(GyroAllanError):
    """The serial bridge protocol was violated."""
