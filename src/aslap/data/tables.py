"""Reading delimited text the way field instruments and spreadsheets write it.

Sonde exports and spreadsheet saves differ in three ways that matter: the delimiter
(``,``; ``;`` where the decimal mark is a comma, as Excel writes in French or German
locales; tab), the decimal mark, and the encoding (UTF-8, or Windows' cp1252 with ``°``
in a header). :func:`read_table` detects all three and says what it assumed, so a
caller can print it as a ``note:``. pandas' own sniffer (``sep=None``) guesses the
delimiter only and needs the python engine; the rule here also decides the decimal mark
from the same lines and refuses binary files.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from aslap.errors import InputError

DELIMITERS = (",", ";", "\t", "|")
_SNIFF_LINES = 50
_COMMA_NUMBER = re.compile(r"^\s*[-+]?\d+,\d+(?:[eE][-+]?\d+)?\s*$")
_DOT_NUMBER = re.compile(r"^\s*[-+]?(?:\d+\.\d*|\.\d+)(?:[eE][-+]?\d+)?\s*$")


@dataclass(frozen=True)
class Table:
    """A delimited file as strings, with what was detected.

    Attributes
    ----------
    frame : pandas.DataFrame
        Every cell as a string (decimal commas already turned into points).
    delimiter, decimal, encoding : str
    notes : tuple of str
        What a user should be told (a fallback encoding, a decimal comma).
    """

    frame: pd.DataFrame
    delimiter: str
    decimal: str
    encoding: str
    notes: tuple[str, ...]


def decode(raw: bytes, label: str) -> tuple[str, str, list[str]]:
    """Text, encoding and notes: UTF-8 (with or without a byte-order mark), else cp1252
    (Windows' Western European code page; latin-1 for the five bytes it leaves out)."""
    if b"\x00" in raw[:65536]:
        raise InputError(f"{label}: not a text file (it holds binary data); expected a CSV")
    try:
        return raw.decode("utf-8-sig"), "utf-8", []
    except UnicodeDecodeError as exc:
        where = exc.start
    for enc in ("cp1252", "latin-1"):
        try:
            text = raw.decode(enc)
        except UnicodeDecodeError:
            continue
        return text, enc, [f"not UTF-8 (byte {where}); read as {enc}"]
    raise AssertionError("latin-1 decodes any bytes")  # pragma: no cover


def sniff(lines: list[str]) -> tuple[str | None, str]:
    """Delimiter and decimal mark of the first lines of a file.

    The delimiter is the candidate that splits the most lines (at least 80 %) into the
    same number (≥ 2) of fields, then the one with most fields (None: no candidate
    does; a comma in ``12,5;3,1`` splits the data lines but not the header); a
    semicolon or tab file whose fields look like ``12,5`` more often than ``12.5`` has a
    decimal comma.
    """
    best, best_key = None, (0.0, 1)
    for d in DELIMITERS:
        counts = [len(row) for row in csv.reader(lines, delimiter=d) if row]
        k = max(set(counts), key=counts.count)
        share = counts.count(k) / len(counts)
        if k >= 2 and share >= 0.8 and (share, k) > best_key:
            best, best_key = d, (share, k)
    if best is None:
        return None, "."
    decimal = "."
    if best != ",":
        cells = [c for row in csv.reader(lines[1:], delimiter=best) for c in row]
        comma = sum(bool(_COMMA_NUMBER.match(c)) for c in cells)
        dot = sum(bool(_DOT_NUMBER.match(c)) for c in cells)
        if comma > dot:
            decimal = ","
    return best, decimal


def read_table(path: str | Path) -> Table:
    """Read a delimited text file as strings (see the module notes); InputError for a
    missing, empty, binary or unparsable file."""
    path = Path(path)
    label = str(path)
    if not path.is_file():
        raise InputError(f"{label}: no such file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{label}: cannot read ({exc.strerror})") from None
    text, encoding, notes = decode(raw, label)
    lines = [ln for ln in text.splitlines()[: _SNIFF_LINES + 1] if ln.strip()]
    if not lines:
        raise InputError(f"{label}: the file is empty")
    delimiter, decimal = sniff(lines)
    if delimiter is None:
        raise InputError(
            f"{label}: not a CSV (no delimiter among , ; tab | splits its lines into columns)"
        )
    try:
        frame = pd.read_csv(
            io.StringIO(text), sep=delimiter, dtype=str, keep_default_na=False, engine="c"
        )
    except pd.errors.EmptyDataError:
        raise InputError(f"{label}: the file is empty") from None
    except pd.errors.ParserError as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{label}: cannot read as CSV ({msg})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    if decimal == ",":
        frame = frame.apply(lambda s: s.str.replace(",", ".", regex=False))
        names = {";": "semicolon", "\t": "tab", "|": "bar"}
        notes.append(f"{names[delimiter]}-delimited with decimal commas")
    return Table(frame, delimiter, decimal, encoding, tuple(notes))
