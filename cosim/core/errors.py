"""Exceptions raised by cosim.

Every error about user input names the file, the key and the value, so a user
can find and fix it before any long work starts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class CosimError(Exception):
    """Base class of all cosim errors."""


class ConfigError(CosimError, ValueError):
    """Invalid user input: a scenario key, a data file entry or a CLI value.

    Parameters
    ----------
    source
        The file the value came from (or a description such as ``"--set"``).
    key
        Dotted key of the offending entry, e.g. ``"traffic.density"``.
    value
        The offending value (``None`` when a key is missing).
    message
        What is wrong and, where possible, what is allowed.
    """

    def __init__(self, source: str | Path | None, key: str, value: Any, message: str) -> None:
        self.source = str(source) if source is not None else "<scenario>"
        self.key = key
        self.value = value
        self.message = message
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.key} = {self.value!r}" if self.value is not None else self.key  # (no "= None")
        return f"{self.source}: {where}: {self.message}"

    def in_file(self, source: str | Path) -> ConfigError:
        """The same error naming ``source`` when it was raised without one (deep in a run, where the scenario's
        file is not known: the command line fills it in)."""
        if self.source != "<scenario>":
            return self
        err = ConfigError(source, self.key, self.value, self.message)
        err.__cause__ = self.__cause__
        return err


class TrafficError(CosimError, RuntimeError):
    """A traffic source failed (SUMO could not start, vehicles could not be placed, ...)."""


class ResumeError(CosimError, RuntimeError):
    """A run cannot be resumed (``cosim run --resume``): no checkpoint, no partial results file, a
    changed scenario or a complete run."""


class DivergenceError(CosimError, RuntimeError):
    """The coupled integration produced non-finite or growing energy."""
