"""The one error a user's mistake raises: it names the file, the field, the value and what was expected."""

__all__ = ["InputError"]


class InputError(Exception):
    """Bad user input, reported as one line and exit code 2 by the CLI.

    Parameters
    ----------
    source : file name (or "data", "option") the value came from
    field : dotted field name inside the source, e.g. ``params.inertia``
    value : the offending value
    expected : what would have been accepted, in words
    """

    def __init__(self, source: str, field: str, value: object, expected: str) -> None:
        self.source = source
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{source}: {field} = {value!r}: expected {expected}")
