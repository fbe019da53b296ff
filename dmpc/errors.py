"""The error hierarchy: every error the project raises on purpose, each carrying its exit code.

The ``dmpc`` command maps them in one place (:func:`cosim.cli.main`): it prints
the message, which names the field, file or process at fault, and exits with
``exit_code``. Anything else that escapes is a bug and keeps its traceback.

===================  ====  ==========================================================
class                exit  raised when
===================  ====  ==========================================================
``InvalidInput``     2     the user's input cannot be used: a scenario field, a file,
                           an argument, a model (subclasses below)
``ConfigError``      2     a scenario or command-line setting is invalid
``InputFileError``   2     a file is missing, unreadable or not what it claims
``RunError``         1     a run failed while running (plant, communication, DDS)
``BuildError``       1     a toolchain step failed (Modelica lowering, gcc, FMU packaging)
===================  ====  ==========================================================

Project exceptions subclass built-ins too (``ConfigError`` is a ``ValueError``),
so code that catches those keeps working.
"""

from __future__ import annotations


class DmpcError(Exception):
    """Base of the project's errors; ``exit_code`` is what ``dmpc`` exits with."""

    exit_code = 1
    #: how the command line introduces the message
    kind = "error"


class InvalidInput(DmpcError):
    """The user's input cannot be used; the message names the field, file or argument."""

    exit_code = 2
    kind = "invalid input"


class ConfigError(InvalidInput, ValueError):
    """A scenario or command-line setting is invalid (names the dotted field and the problem)."""


class InputFileError(InvalidInput, ValueError):
    """A file is missing, unreadable or does not match what it claims (names the file)."""


class RunError(DmpcError, RuntimeError):
    """A run failed while running; its data so far is kept and marked incomplete."""

    kind = "run failed"


class BuildError(DmpcError, RuntimeError):
    """A build step failed (Modelica lowering, C generation, gcc, FMU packaging or validation)."""

    kind = "build failed"
