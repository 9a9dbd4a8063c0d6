"""JSON documents checked once at the boundary: strict parsing and a small schema validator.

Every JSON file geotrack reads (CityJSON and CityJSONSeq, GeoJSON target
tracks, mesh sidecars) is parsed by :func:`load_json` (standard JSON only:
``NaN`` and ``Infinity`` are refused, as is a number too large for a double)
and checked against a schema of the parts geotrack reads by :func:`validate`,
before any of it is used. A document that does not fit is refused with one
:class:`~geotrack.errors.InputError` naming the file, the key (a path such as
``CityObjects.b1.geometry[0].boundaries[0][2]``) and what was expected, so
the readers behind it never see a wrong type.

Why not :mod:`jsonschema`: it dispatches every node of the document through
its keyword machinery in Python (0.75 s for the 3,670 vertices and 161
geometries of the Zürich sample of ``../shared/data``, about a minute for a
real city tile), while the documents geotrack reads are mostly long arrays of
numbers and of nested vertex indices: :class:`Points` and :class:`Nested`
check those in one pass each (NumPy for the vertices), and the schemas below
stay small, readable Python values.

Examples
--------
>>> schema = Obj({"name": Str(), "size": Num(low=0)}, required=("name",))
>>> validate({"name": "a", "size": 3}, schema, "doc.json")
>>> validate({"size": -1}, schema, "doc.json")
Traceback (most recent call last):
...
geotrack.errors.InputError: doc.json: name: missing (expected a string)
>>> validate({"name": "a", "size": "3"}, schema, "doc.json")
Traceback (most recent call last):
...
geotrack.errors.InputError: doc.json: size: expected a number >= 0, got a string ('3')
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from geotrack.errors import InputError

Path_ = tuple[str | int, ...]
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


class Invalid(Exception):
    """A value that does not fit its schema, at ``path`` (keys and list positions)."""

    def __init__(self, path: Path_, message: str) -> None:
        super().__init__(message)
        self.path = path
        self.message = message


def where(path: Path_) -> str:
    """A path as text: keys after dots (quoted when they are not names), positions in brackets.

    >>> where(("CityObjects", "b1", "geometry", 0, "boundaries", 2))
    'CityObjects.b1.geometry[0].boundaries[2]'
    >>> where(("CityObjects", "NL.1", "type"))
    'CityObjects["NL.1"].type'
    >>> where(())
    'the document'
    """
    text = ""
    for key in path:
        if isinstance(key, int):
            text += f"[{key}]"
        elif _IDENTIFIER.match(key):
            text += f".{key}" if text else key
        else:
            text += f"[{json.dumps(key)}]"
    return text or "the document"


def describe(value: object) -> str:
    """What a JSON value is, for messages: ``a string ('abc')``, ``an array``, ``null``.

    >>> describe([1, 2]), describe("x"), describe(None), describe(1.5), describe(True)
    ('an array', "a string ('x')", 'null', 'a number (1.5)', 'a boolean (true)')
    """
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int | float):
        return f"a number ({value!r})" if math.isfinite(value) else f"a non-finite number ({value})"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"a string ({shown!r})"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


class Node:
    """A schema: :meth:`check` raises :class:`Invalid` where a value does not fit."""

    expected = "a value"

    def check(self, value: object, path: Path_) -> None:
        """Check ``value`` found at ``path``; raise :class:`Invalid` if it does not fit."""
        raise NotImplementedError

    def fail(self, value: object, path: Path_, expected: str | None = None) -> None:
        """Raise the refusal ``expected ..., got ...`` at ``path``."""
        raise Invalid(path, f"expected {expected or self.expected}, got {describe(value)}")


class Any(Node):
    """Anything (a part geotrack does not read)."""

    def check(self, value: object, path: Path_) -> None:
        """Accept ``value``."""


class Str(Node):
    """A string, optionally one of ``choices``."""

    def __init__(self, choices: Sequence[str] | None = None) -> None:
        self.choices = tuple(choices) if choices is not None else None
        self.expected = "a string"
        if self.choices is not None:
            self.expected = "one of " + ", ".join(map(repr, self.choices))

    def check(self, value: object, path: Path_) -> None:
        """A ``str`` (in ``choices`` when given)."""
        if not isinstance(value, str) or (self.choices is not None and value not in self.choices):
            self.fail(value, path)


class Num(Node):
    """A finite number (not a boolean), optionally an integer and bounded below."""

    def __init__(self, *, integer: bool = False, low: float | None = None,
                 low_open: bool = False) -> None:  # fmt: skip
        self.integer = integer
        self.low = low
        self.low_open = low_open
        kind = "an integer" if integer else "a number"
        if low is not None:
            kind += f" {'>' if low_open else '>='} {low:g}"
        self.expected = kind

    def check(self, value: object, path: Path_) -> None:
        """A finite ``int`` or ``float`` within the bounds."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(value, path)
        assert isinstance(value, int | float)
        if self.integer and not isinstance(value, int):
            self.fail(value, path)
        if not math.isfinite(value):
            self.fail(value, path)
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            self.fail(value, path)


class Nullable(Node):
    """``null`` or what ``node`` accepts."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.expected = f"{node.expected} or null"

    def check(self, value: object, path: Path_) -> None:
        """``None`` or a value ``node`` accepts."""
        if value is not None:
            self.node.check(value, path)


class Either(Node):
    """What the first of ``nodes`` that accepts the value accepts."""

    def __init__(self, *nodes: Node) -> None:
        self.nodes = nodes
        self.expected = " or ".join(n.expected for n in nodes)

    def check(self, value: object, path: Path_) -> None:
        """A value one of ``nodes`` accepts."""
        for node in self.nodes:
            try:
                node.check(value, path)
                return
            except Invalid:
                continue
        self.fail(value, path)


class Arr(Node):
    """An array of ``min_items`` to ``max_items`` items, each fitting ``items``."""

    def __init__(self, items: Node | None = None, *, min_items: int = 0,
                 max_items: int | None = None, what: str | None = None) -> None:  # fmt: skip
        self.items = items
        self.min_items = min_items
        self.max_items = max_items
        self.expected = what or "an array"

    def check(self, value: object, path: Path_) -> None:
        """A ``list`` of the right length whose items fit."""
        if not isinstance(value, list):
            self.fail(value, path)
        assert isinstance(value, list)
        n = len(value)
        if n < self.min_items or (self.max_items is not None and n > self.max_items):
            size = (
                f"{self.min_items}" if self.max_items == self.min_items
                else f"at least {self.min_items}" if self.max_items is None
                else f"{self.min_items} to {self.max_items}"
            )  # fmt: skip
            raise Invalid(path, f"expected {size} items, got {n}")
        if self.items is not None:
            for i, item in enumerate(value):
                self.items.check(item, (*path, i))


class Obj(Node):
    """An object: known ``fields`` (others are not read), or every value fitting ``values``.

    Parameters
    ----------
    fields : mapping of key to Node
        The keys geotrack reads; a key present with the value ``null`` must
        be accepted by its node (use :class:`Nullable`).
    required : sequence of str
        Keys that must be present.
    values : Node, optional
        The schema of every value (an object used as a mapping, such as
        ``CityObjects``).
    check : callable, optional
        ``check(value, path)``: a rule across fields (run once they fit),
        raising :class:`Invalid`.
    """

    expected = "an object"

    def __init__(self, fields: Mapping[str, Node] | None = None, *, required: Sequence[str] = (),
                 values: Node | None = None,
                 check: Callable[[dict, Path_], None] | None = None) -> None:  # fmt: skip
        self.fields = dict(fields or {})
        self.required = tuple(required)
        self.values = values
        self.rule = check

    def check(self, value: object, path: Path_) -> None:
        """A ``dict`` with the required keys whose values fit."""
        if not isinstance(value, dict):
            self.fail(value, path)
        assert isinstance(value, dict)
        for key in self.required:
            if key not in value:
                node = self.fields.get(key)
                expected = f" (expected {node.expected})" if node is not None else ""
                raise Invalid((*path, key), f"missing{expected}")
        for key, node in self.fields.items():
            if key in value:
                node.check(value[key], (*path, key))
        if self.values is not None:
            for key, item in value.items():
                self.values.check(item, (*path, key))
        if self.rule is not None:
            self.rule(value, path)


class Tagged(Node):
    """An object checked by the schema its ``key`` (a string) chooses; ``default`` otherwise."""

    expected = "an object"

    def __init__(self, key: str, cases: Mapping[str, Node], default: Node) -> None:
        self.key = key
        self.cases = dict(cases)
        self.default = default

    def check(self, value: object, path: Path_) -> None:
        """The case of ``value[key]``, or ``default``."""
        if not isinstance(value, dict):
            self.fail(value, path)
        assert isinstance(value, dict)
        tag = value.get(self.key)
        node = self.cases.get(tag, self.default) if isinstance(tag, str) else self.default
        node.check(value, path)


class Nested(Node):
    """Arrays nested ``depth`` levels deep, their innermost items fitting ``leaf``.

    The innermost arrays are checked in one pass each (the long rings of
    vertex indices of a city model); ``leaf`` is asked only to name the
    culprit.
    """

    def __init__(self, depth: int, leaf: Num | Nullable, *, min_items: int = 0,
                 what: str | None = None) -> None:  # fmt: skip
        self.depth = depth
        self.leaf = leaf
        self.min_items = min_items
        self.expected = what or f"arrays nested {depth} deep of {leaf.expected}"
        nullable = isinstance(leaf, Nullable)
        inner = leaf.node if isinstance(leaf, Nullable) else leaf
        assert isinstance(inner, Num) and inner.integer and inner.low == 0 and not inner.low_open
        self._ok: Callable[[list], bool] = (
            (lambda items: all(i is None or (type(i) is int and i >= 0) for i in items))
            if nullable
            else (lambda items: all(type(i) is int and i >= 0 for i in items))
        )

    def check(self, value: object, path: Path_) -> None:
        """Nested ``list`` s of the right depth with fitting leaves."""
        self._walk(value, path, self.depth)

    def _walk(self, value: object, path: Path_, depth: int) -> None:
        if not isinstance(value, list):
            self.fail(value, path, "an array")
        assert isinstance(value, list)
        if depth == 1:
            if len(value) < self.min_items:
                raise Invalid(path, f"expected at least {self.min_items} items, got {len(value)}")
            if not self._ok(value):
                for i, item in enumerate(value):
                    self.leaf.check(item, (*path, i))
            return
        for i, item in enumerate(value):
            self._walk(item, (*path, i), depth - 1)


class Points(Node):
    """An array of points: each an array of ``dim`` finite numbers (integers if ``integer``).

    Checked with NumPy in one pass; the first culprit is looked for only when
    the array does not fit.
    """

    def __init__(self, dim: int = 3, *, integer: bool = False) -> None:
        self.dim = dim
        self.integer = integer
        self.point = Arr(Num(integer=integer), min_items=dim, max_items=dim)
        kind = "integers" if integer else "numbers"
        self.expected = f"an array of [{', '.join('xyz'[:dim])}] {kind}"

    def check(self, value: object, path: Path_) -> None:
        """A list of ``dim``-lists of numbers, all finite."""
        if not isinstance(value, list):
            self.fail(value, path)
        assert isinstance(value, list)
        if not value:
            return
        try:
            a = np.array(value)
        except (ValueError, TypeError):  # ragged
            a = None
        if a is not None and a.ndim == 2 and a.shape[1] == self.dim:
            if a.dtype.kind in "iu" or (
                a.dtype.kind == "f" and not self.integer and bool(np.isfinite(a).all())
            ):
                return
        for i, point in enumerate(value):  # find the culprit (an error is certain)
            self.point.check(point, (*path, i))
        raise Invalid(path, f"expected {self.expected}")  # pragma: no cover - numpy's oddities


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def load_json(path: str | os.PathLike, what: str) -> object:
    """Parse a JSON file strictly (no ``NaN`` / ``Infinity``, no number beyond a double).

    Parameters
    ----------
    path : path-like
        The file.
    what : str
        What the file should be, for messages (``"a CityJSON file"``).

    Returns
    -------
    object
        The document.

    Raises
    ------
    InputError
        An unreadable file, or not valid JSON (with the line and column).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read {what} ({exc})") from None
    return parse_json(text, p, what)


def parse_json(text: str, path: str | os.PathLike, what: str, line: int | None = None) -> object:
    """:func:`load_json` of a text already read (``line``: its line number in a JSON-lines file)."""
    at = f" (line {line})" if line is not None else ""
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        where_ = f"line {line if line is not None else exc.lineno} column {exc.colno}"
        raise InputError(f"{path}: not {what}: invalid JSON at {where_} ({exc.msg})") from None
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{path}: not {what}: {exc}{at}") from None
    return doc


def validate(
    doc: object, schema: Node, name: str | os.PathLike, *, prefix: str | None = None
) -> None:
    """Check ``doc`` against ``schema``; refuse it in one line naming ``name`` and the key.

    Parameters
    ----------
    doc : object
        A parsed JSON document.
    schema : Node
        Its schema.
    name : str or path-like
        The file, for the message.
    prefix : str, optional
        What ``doc`` is within the file (``"line 3"`` of a JSON-lines file).

    Raises
    ------
    InputError
        ``"<name>: <key>: expected ..., got ..."``.
    """
    try:
        schema.check(doc, ())
    except Invalid as exc:
        at = where(exc.path)
        if prefix:
            at = prefix if not exc.path else f"{prefix}: {at}"
        raise InputError(f"{name}: {at}: {exc.message}") from None
    except RecursionError:
        raise InputError(f"{name}: nested too deeply") from None
