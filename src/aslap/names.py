"""Safe names for files and NetCDF variables from the names people give quantities.

A sonde's column may be called ``Temp °C``, ``Cond µS/cm`` or ``O₂ %``; those true names
go inside the files (band descriptions, ``long_name``, GeoJSON properties), while the
file and variable names are slugs: ASCII, lowercase, deterministic, never a ``/``.

The rules of :func:`slug`, in order:

1. Unicode compatibility decomposition (NFKD), so ``₂`` is ``2`` and ``é`` is ``e`` plus
   an accent; accents (combining marks) are dropped;
2. a few letters NFKD leaves alone are spelled out (``µ``/``μ`` → ``u``, ``ß`` → ``ss``,
   ``ø`` → ``o``, ``æ`` → ``ae``, ``œ`` → ``oe``, ``ł`` → ``l``, ``đ`` → ``d``);
3. lowercase; every run of characters other than ``[a-z0-9_]`` becomes one ``-``, and
   ``-`` and ``_`` are stripped from both ends;
4. at most :data:`MAX_LENGTH` characters; an empty result is ``quantity``.

So ``Temp °C`` → ``temp-c``, ``Cond µS/cm`` → ``cond-us-cm``, ``O₂ %`` → ``o2``.

Two names of one run may give one slug (``pH`` and ``ph``); :func:`slugs` keeps the slug
of a name that is its own slug and gives every other name in the clash a suffix from its
SHA-256 (``ph-1a2b3c``), the same on every run. This module is at the bottom layer: it
imports nothing of aslap.
"""

from __future__ import annotations

import re
import unicodedata
from collections import Counter
from collections.abc import Callable, Iterable

from aslap.io import sha256_hex

MAX_LENGTH = 64  # far below a file system's 255 bytes, with room for "-mean.tif"

SPELLED = str.maketrans(
    {"µ": "u", "μ": "u", "ß": "ss", "ø": "o", "æ": "ae", "œ": "oe", "ł": "l", "đ": "d"}
)


def slug(name: str) -> str:
    """A quantity's name as a file-name part: ``[a-z0-9_-]``, starting and ending with a
    letter or digit (the module's rules). Not yet unique: see :func:`slugs`."""
    text = unicodedata.normalize("NFKD", str(name))
    text = "".join(c for c in text if not unicodedata.combining(c))
    text = text.translate(SPELLED).lower()
    text = re.sub(r"[^a-z0-9_]+", "-", text).strip("-_")
    text = text[:MAX_LENGTH].rstrip("-_")
    return text or "quantity"


def variable_stem(name: str) -> str:
    """A quantity's name as the stem of NetCDF variables (CF: ``[A-Za-z][A-Za-z0-9_]*``):
    its :func:`slug` with ``-`` as ``_``, ``q_`` in front where that starts with a digit."""
    text = slug(name).replace("-", "_")
    return text if text[0].isalpha() else f"q_{text}"


def _distinct(names: Iterable[str], base: Callable[[str], str], sep: str) -> dict[str, str]:
    names = list(dict.fromkeys(names))
    wanted = {n: base(n) for n in names}
    count = Counter(wanted.values())
    taken = {s for n, s in wanted.items() if s == n}  # names that are their own slug
    out = {}
    for n in names:
        s = wanted[n]
        if s != n and (s in taken or count[s] > 1):
            digest = sha256_hex(n.encode("utf-8", "surrogatepass"))
            k = 6
            while k < len(digest) and (
                f"{s}{sep}{digest[:k]}" in taken or count[f"{s}{sep}{digest[:k]}"]
            ):
                k += 2  # a name that spells out another's suffixed slug
            s = f"{s}{sep}{digest[:k]}"
        out[n] = s
        taken.add(s)
    return out


def slugs(names: Iterable[str]) -> dict[str, str]:
    """Name → :func:`slug`, distinct for distinct names (a clash adds ``-`` and the first
    six hex digits of the name's SHA-256, to every name in it that is not its own slug)."""
    return _distinct(names, slug, "-")


def variable_stems(names: Iterable[str]) -> dict[str, str]:
    """Name → :func:`variable_stem`, distinct for distinct names (a clash adds ``_`` and
    a hash, as :func:`slugs` does)."""
    return _distinct(names, variable_stem, "_")
