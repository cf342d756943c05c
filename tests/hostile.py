"""Hypothesis strategies that damage a JSON document the way a broken or hostile file
would: a value of another type, a key gone, numbers too big or not finite, names that
climb out of their folder, at any place in the document.

A :class:`Mutation` does not know the document it will damage: it carries the indices
that choose a place (each one taken modulo the number of children at its level, so any
document has a place for any draw) and what to do there. Use::

    @given(st.data())
    def test_x(data):
        doc = json.loads(real_file.read_text())
        muts = data.draw(st.lists(json_mutations(extra=[...]), min_size=1, max_size=3))
        path.write_text(mutated_text(doc, muts))
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from hypothesis import strategies as st

# What replaces a value with one of another type (``retype``); ``delete`` removes the key
# or the list item, ``replace`` puts ``value`` in its place.
RETYPES = ("str", "int", "float", "list", "dict", "null", "bool")
ACTIONS = ("replace", "delete", "retype")

HUGE_NUMBERS = (1e308, -1e308, 10**30, -(10**30), 2**63, 2**64 + 1, 5e-324, -1)
NOT_FINITE = (math.nan, math.inf, -math.inf)
ESCAPES = (
    "..",
    "../x.npz",
    "../../x/victim.npz",
    "/etc/passwd",
    "/dev/zero",
    "/",
    "",
    "a\x00b",
    "~/x",
    "C:\\x",
    "arrays-zz.npz",
)


@dataclass(frozen=True)
class Mutation:
    """Damage at one place in a JSON document.

    Attributes
    ----------
    picks : tuple of int or str
        The place: from the root, each pick chooses a child (an int modulo the number
        of children, a str the key of that name where there is one); the walk stops at
        a leaf, at a key that is not there, or when the picks run out.
    action : str
        One of :data:`ACTIONS`.
    value : Any
        The new value (``replace``) or the new type's name (``retype``).
    """

    picks: tuple[int | str, ...]
    action: str
    value: Any = None


def hostile_values(extra: Iterable[Any] = ()) -> st.SearchStrategy[Any]:
    """Values that break readers: wrong types, huge and non-finite numbers, path-like
    strings, and ``extra`` (values that only the caller knows, such as absolute paths
    of its own files or a WKB of the wrong geometry type)."""
    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(min_value=-5, max_value=5),
        st.sampled_from(HUGE_NUMBERS + NOT_FINITE),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
        st.sampled_from(ESCAPES),
    )
    extra = list(extra)
    if extra:
        scalars = st.one_of(scalars, st.sampled_from(extra))
    return st.one_of(
        scalars,
        st.lists(scalars, max_size=3),
        st.dictionaries(st.text(max_size=4), scalars, max_size=3),
    )


def json_mutations(extra: Iterable[Any] = (), depth: int = 6) -> st.SearchStrategy[Mutation]:
    """One :class:`Mutation` at a place 1 to ``depth`` levels into the document (the
    root itself is never the place: one test of a whole other document is enough)."""
    index = st.integers(min_value=0, max_value=2**16)
    picks = st.lists(index, min_size=1, max_size=depth).map(tuple)
    return st.one_of(
        st.builds(Mutation, picks, st.just("replace"), hostile_values(extra)),
        st.builds(Mutation, picks, st.just("delete")),
        st.builds(Mutation, picks, st.just("retype"), st.sampled_from(RETYPES)),
    )


def targeted_mutations(
    paths: Iterable[Sequence[str]], values: Iterable[Any]
) -> st.SearchStrategy[Mutation]:
    """One of ``values`` put at one of ``paths`` (keys from the root), or that key
    deleted: for the places a reader trusts most (a file name, a geometry)."""
    paths = [tuple(p) for p in paths]
    return st.one_of(
        st.builds(
            Mutation, st.sampled_from(paths), st.just("replace"), st.sampled_from(list(values))
        ),
        st.builds(Mutation, st.sampled_from(paths), st.just("delete")),
    )


def _retype(value: Any, kind: str) -> Any:
    if kind == "str":
        return json.dumps(value, allow_nan=True) if not isinstance(value, str) else value + "x"
    if kind == "int":
        try:
            return int(value) + 1
        except (TypeError, ValueError, OverflowError):
            return 1
    if kind == "float":
        try:
            return float(value) + 0.5
        except (TypeError, ValueError, OverflowError):
            return 0.5
    if kind == "list":
        return [value]
    if kind == "dict":
        return {"0": value}
    if kind == "bool":
        return not value
    return None


def place(doc: Any, picks: Sequence[int | str]) -> list[str | int]:
    """The keys and indices that ``picks`` lead to in ``doc`` (empty: the root)."""
    path: list[str | int] = []
    node = doc
    for pick in picks:
        if isinstance(pick, str):
            if not (isinstance(node, dict) and pick in node):
                break
            key = pick
        elif isinstance(node, dict) and node:
            key = sorted(node)[pick % len(node)]
        elif isinstance(node, list) and node:
            key = pick % len(node)
        else:
            break
        path.append(key)
        node = node[key]
    return path


def apply_mutation(doc: Any, mutation: Mutation) -> Any:
    """A damaged copy of ``doc`` (``doc`` itself is left as it was)."""
    doc = copy.deepcopy(doc)
    path = place(doc, mutation.picks)
    if not path:  # the root itself: nothing holds it, so delete means "null"
        if mutation.action == "replace":
            return mutation.value
        return None if mutation.action == "delete" else _retype(doc, mutation.value)
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    if mutation.action == "delete":
        del parent[key]
    elif mutation.action == "replace":
        parent[key] = copy.deepcopy(mutation.value)
    else:
        parent[key] = _retype(parent[key], mutation.value)
    return doc


def mutated_text(doc: Any, mutations: Iterable[Mutation]) -> str:
    """The JSON text of ``doc`` after ``mutations`` in turn, NaN and Infinity written as
    bare words (as a careless writer would)."""
    for m in mutations:
        doc = apply_mutation(doc, m)
    return json.dumps(doc, indent=1, allow_nan=True)
