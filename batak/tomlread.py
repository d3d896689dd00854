"""One reader for batak's TOML files: each file's schema is data, checked into frozen dataclasses.

The rig, protocol and subject loaders declare their tables with the kinds below (``Number``,
``OneOf``, ``Text``, ``List``, ``Table``, ``Tagged``, ``AnyKeys``) and call ``load`` or
``check``; so does any new section (a ``Table`` placed in its parent's fields). Every fault,
in every file, is one ``ConfigError`` line in one wording::

    <file>: key '<dotted.key>': expected <kind, range, unit>, got <value>
    <file>: key '<dotted.key>': missing; expected <kind, range, unit>
    <file>: key '<dotted.key>': not a known key; allowed: <keys>
    <file>: key '<dotted.key>': <a loader's own rule, e.g. must not exceed loop.rate_hz (1000)>

and a command's option checked by the same kind (``option``) reads alike::

    batak subject add: option '--forearm': expected a number in [0.22, 0.45] m, got 0.5

List items are named by their place from 1 (``linkage.joint[2].axis``, ``robot.control.kp[3]``).
A loader's rule between fields is a ``check`` of the table that holds them, raising
``InvalidValue(why, key)``; a rule across files (unique subject codes) calls ``fault``.

A new section joins a file as a ``Table`` its own module declares, placed among the fields
of the file's schema (a key a schema does not hold is refused, so it must be placed there):
``BUS = Table({"port": Text(), "baud": Number(9600, 4_000_000, "baud", integer=True)},
into=BusConfig)`` in its module, ``"bus": List(BUS, default=())`` in the rig's ``robot``
table, and the loader hands the tuple of ``BusConfig`` on; its faults read as all others.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from batak.errors import ConfigError, InvalidValue
from batak.textfile import config_text

REQUIRED: Any = type("Required", (), {"__repr__": lambda self: "REQUIRED"})()
"""A field's default when the key must be there."""

Key = tuple[str | int, ...]


def expected(what: str, got: Any) -> str:
    """The wording of a value of the wrong kind or out of range."""
    return f"expected {what}, got {shown(got)}"


def shown(value: Any) -> str:
    """A value as the error line shows it: its TOML-ish repr, or its shape when that is long."""
    text = repr(value)
    if len(text) <= 60:
        return text
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    return text[:57] + "..."


def fault(source: str | Path, key: str | Key, why: str, what: str = "key") -> ConfigError:
    """The one-line error for ``key`` (dotted, or a tuple of keys and list places) in ``source``;
    ``what`` says what the key is ("option": a command's, ``source`` the command)."""
    return ConfigError(f"{source}: {what} '{key if isinstance(key, str) else dotted(key)}': "
                       f"{why}")


def option(command: str, name: str, field: Field, value: Any) -> Any:
    """A command-line option's value checked by the kind a file's key has (``field``), its
    fault in the files' wording: ``<command>: option '<name>': expected ..., got ...``."""
    try:
        return field.check(value)
    except InvalidValue as exc:
        raise fault(command, name, str(exc), "option") from None


def dotted(key: Key) -> str:
    out = ""
    for part in key:
        out += f"[{part + 1}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _n(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


@dataclass(frozen=True, kw_only=True)
class Field:
    """One value's kind; ``default`` is used when the key is absent (REQUIRED: it must be there),
    ``to`` names the dataclass field it fills when that is not the TOML key, ``hint`` is said
    after the kind (why the rule is what it is)."""

    default: Any = REQUIRED
    to: str | None = None
    hint: str = ""

    def describe(self) -> str:
        return self.kind() + (f" ({self.hint})" if self.hint else "")

    def kind(self) -> str:
        raise NotImplementedError

    def check(self, value: Any) -> Any:
        """The value as the dataclass holds it; ``InvalidValue`` if it is not of this kind."""
        raise NotImplementedError

    def _wrong(self, value: Any) -> InvalidValue:
        return InvalidValue(expected(self.describe(), value))


@dataclass(frozen=True)
class Number(Field):
    """A finite number in [lo, hi] (in ``unit``); ``integer``: a TOML integer; ``scale``: the
    factor to the unit the dataclass holds (``DEG`` for a key in degrees held in radians)."""

    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    integer: bool = False
    scale: float = 1.0

    def kind(self) -> str:
        what = "an integer" if self.integer else "a number"
        if self.lo > -math.inf and self.hi < math.inf:
            what += f" in [{_n(self.lo)}, {_n(self.hi)}]"
        elif self.lo > -math.inf:
            what += f" >= {_n(self.lo)}"
        elif self.hi < math.inf:
            what += f" <= {_n(self.hi)}"
        return what + (f" {self.unit}" if self.unit else "")

    def check(self, value: Any) -> Any:
        kinds = int if self.integer else (int, float)
        if (isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value)
                or not self.lo <= value <= self.hi):
            raise self._wrong(value)
        if self.integer:
            return value
        return float(value) * self.scale if self.scale != 1.0 else float(value)


DEG = math.pi / 180.0
"""``Number(scale=DEG)``: a key in degrees held in radians."""


@dataclass(frozen=True)
class OneOf(Field):
    """One of a few allowed values (names, or numbers such as a sign 1 / -1)."""

    choices: tuple = ()

    def kind(self) -> str:
        return "one of " + ", ".join(_n(c) if isinstance(c, float) else repr(c)
                                     for c in self.choices)

    def check(self, value: Any) -> Any:
        for c in self.choices:
            if (type(value) is type(c) or (isinstance(c, float) and type(value) is int)) \
                    and value == c:
                return c
        raise self._wrong(value)


@dataclass(frozen=True)
class Text(Field):
    """A string with something in it besides white space (``blank``: or without)."""

    blank: bool = False

    def kind(self) -> str:
        return "a string" if self.blank else "a non-empty string"

    def check(self, value: Any) -> Any:
        if not isinstance(value, str) or not (self.blank or value.strip()):
            raise self._wrong(value)
        return value


@dataclass(frozen=True)
class List(Field):
    """A list of ``item``s, held as a tuple: exactly ``n`` of them, or at least ``min_len``;
    ``unique``: none twice. An item's fault names the item (``key[2]``)."""

    item: Field = Field()
    n: int | None = None
    min_len: int = 0
    unique: bool = False

    def kind(self) -> str:
        count = f"{self.n}" if self.n is not None else f"at least {self.min_len}"
        return f"a list of {count} items, each {self.item.describe()}" + (
            ", none twice" if self.unique else "")

    def check(self, value: Any) -> Any:
        if not isinstance(value, list) or (len(value) != self.n if self.n is not None
                                           else len(value) < self.min_len):
            raise self._wrong(value)
        out = tuple(_checked(self.item, v, i) for i, v in enumerate(value))
        if self.unique:
            for i, v in enumerate(out):
                if v in out[:i]:
                    raise InvalidValue(f"lists {v!r} twice: {shown(value)}")
        return out


@dataclass(frozen=True)
class Table(Field):
    """A TOML table of known keys, each its own field; other keys are refused. ``into`` builds
    the held object from the fields' values by keyword (a frozen dataclass; None: a dict),
    ``checks`` are the rules between fields (each takes the values, raises ``InvalidValue``)."""

    fields: Mapping[str, Field] = None  # type: ignore[assignment]
    into: Callable[..., Any] | None = None
    checks: tuple[Callable[[dict[str, Any]], None], ...] = ()

    def kind(self) -> str:
        return "a table"

    def check(self, value: Any) -> Any:
        if not isinstance(value, dict):
            raise self._wrong(value)
        return self.build(self.values(value))

    def values(self, value: dict) -> dict[str, Any]:
        """The checked values by TOML key, defaults filled in, the table's checks passed."""
        unknown = sorted(set(value) - set(self.fields))
        if unknown:
            raise InvalidValue(f"not a known key; allowed: {', '.join(sorted(self.fields))}",
                          unknown[0])
        out = {}
        for key, f in self.fields.items():
            if key in value:
                out[key] = _checked(f, value[key], key)
            elif f.default is REQUIRED:
                raise InvalidValue(f"missing; expected {f.describe()}", key)
            else:
                out[key] = f.default
        for rule in self.checks:
            rule(out)
        return out

    def build(self, values: dict[str, Any]) -> Any:
        if self.into is None:
            return values
        return self.into(**{self.fields[k].to or k: v for k, v in values.items()})


@dataclass(frozen=True)
class Tagged(Field):
    """A table whose ``tag`` key picks which table it is (``rule = "fixed"`` or ``"stable"``)."""

    tag: str = ""
    tables: Mapping[str, Table] = None  # type: ignore[assignment]

    def kind(self) -> str:
        return f"a table with {self.tag} = " + " or ".join(repr(t) for t in self.tables)

    def check(self, value: Any) -> Any:
        if not isinstance(value, dict):
            raise self._wrong(value)
        if self.tag not in value:
            raise InvalidValue(f"missing; expected {OneOf(choices=tuple(self.tables)).describe()}",
                          self.tag)
        which = _checked(OneOf(choices=tuple(self.tables)), value[self.tag], self.tag)
        return self.tables[which].check(value)


@dataclass(frozen=True)
class AnyKeys(Field):
    """A table whose keys are the user's own (a questionnaire's), each value a ``value``."""

    value: Field = Field()

    def kind(self) -> str:
        return f"a table, each value {self.value.describe()}"

    def check(self, value: Any) -> Any:
        if not isinstance(value, dict):
            raise self._wrong(value)
        return {k: _checked(self.value, v, k) for k, v in value.items()}


def _checked(f: Field, value: Any, key: str | int) -> Any:
    try:
        return f.check(value)
    except InvalidValue as exc:
        exc.key = (key, *exc.key)
        raise


def check(data: Any, schema: Field, source: str | Path, key: Key = ()) -> Any:
    """``data`` (decoded TOML, or the part of it at ``key``) checked against ``schema``."""
    try:
        return schema.check(data)
    except InvalidValue as exc:
        where = (*key, *exc.key)
        if not where:
            raise ConfigError(f"{source}: {exc!s}") from None
        raise fault(source, where, str(exc)) from None


def parse(text: str, source: str | Path) -> dict[str, Any]:
    """TOML text decoded (a byte-order mark dropped); bad TOML is a ConfigError naming the file."""
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc


def read(path: str | Path, what: str) -> str:
    """A config file's text (UTF-8); an unreadable file is one line naming it and ``what`` it is."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: {what} file not found") from exc
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} file ({exc.strerror})") from exc
    return config_text(raw, str(path))


def load(path: str | Path, schema: Field, what: str) -> Any:
    """Read, decode and check one file: ``what`` names it in errors ('rig', 'subject')."""
    return check(parse(read(path, what), path), schema, path)
