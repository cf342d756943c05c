"""The version of aslap, and the one check of files a newer aslap wrote; at the bottom
layer so that any module can use them."""

from aslap.errors import InputError

__version__ = "0.1.0"


def refuse_newer(label: str, what: str, schema: int, newest: int) -> None:
    """Refuse a file of ``what`` (``"model"``, ``"session"``, ``"state"``) whose schema
    is newer than the ``newest`` this aslap reads, naming it and what to do."""
    if schema > newest:
        raise InputError(
            f"{label}: written by a newer aslap ({what} schema {schema}; this aslap "
            f"{__version__} reads up to {newest}); upgrade aslap"
        )
