"""The one error a user's mistake raises: it names the file, the field, the value and what was expected."""

import math
from typing import TypeGuard

__all__ = ["InputError", "finite", "shown"]


class InputError(Exception):
    """Bad user input, reported as one line and exit code 2 by the CLI.

    Parameters
    ----------
    source : file name (or "data", "option") the value came from
    field : dotted field name inside the source, e.g. ``params.inertia``
    value : the offending value; None for a value that is missing (shown ``(missing)``)
    expected : what would have been accepted, in words

    Values are shown as a user writes them in a TOML or JSON file or on the command line, not as
    Python spells them: ``(missing)`` for None, ``true`` and ``false`` for booleans.

    A problem with the file itself (field ``(file)``) reads as ``mine.toml: no such file or directory: expected
    a readable rig file (TOML)``: the file, what is wrong with it (left out when it is only the file's name again)
    and what was expected.
    """

    def __init__(self, source: str, field: str, value: object, expected: str) -> None:
        self.source = source
        self.field = field
        self.value = value
        self.expected = expected
        if field == "(file)":
            what = "" if value is None or str(value) == source else f"{value}: "
            super().__init__(f"{source}: {what}expected {expected}")
        else:
            super().__init__(f"{source}: {field} = {_spelled(value)}: expected {expected}")


def _spelled(value: object) -> str:
    """``value`` in the user's notation: None is a value that is not there, booleans are TOML/JSON ``true``/``false``."""
    if value is None:
        return "(missing)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_spelled(v) for v in value) + "]"
    return repr(value)


def finite(value: object) -> TypeGuard[int | float]:
    """A finite int or float (not a bool); an integer too large for a float is not finite."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # math.isfinite converts an int to float
        return False


def shown(value: object) -> object:
    """``value`` for a message: an integer too large for a float by its size, not its hundreds of digits."""
    if isinstance(value, list):
        return [shown(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool) and not finite(value):
        return f"an integer of {len(str(abs(value)))} digits"
    return value
