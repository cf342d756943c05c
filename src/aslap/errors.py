"""Errors meant for people: one line that names what is wrong and what would be valid."""


class InputError(ValueError):
    """Unusable input (a file, a column, an option value).

    The command-line interface prints it as one ``error:`` line and exits with status 2.
    """


class NumericalError(RuntimeError):
    """A numerical fault that could not be repaired (for example a covariance that stays
    indefinite after jitter escalation, or a non-finite belief value)."""
