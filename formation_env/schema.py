"""The config schema: typed, validated, documented frozen dataclasses from one field description.

A section is a frozen dataclass decorated with :func:`section` whose fields are declared with
:func:`number`, :func:`integer`, :func:`vector`, :func:`flag`, :func:`choice`, :func:`text` or
:func:`subsection`. Each declaration holds the field's default, its allowed range and unit and a
one-line meaning; from it come

* validation on construction (a bad value raises :class:`FieldError`, a ``ValueError`` naming the
  field by its full path, e.g. ``scenario.follower.mass``, the allowed range and the value), with
  the value normalised (numbers to float, sequences to tuples);
* the dict round trip with strict keys (:meth:`Section.from_dict`, :meth:`Section.to_dict`);
* the documentation table (:meth:`Section.table`, appended to the class docstring and written to
  docs/config.md, which a test holds equal to it).

The physics parameters (:mod:`formation_env.dynamics.params`) and the environment configuration
(:mod:`formation_env.config`) are both written this way, so each default and range exists once.
Only numpy is imported: the physics package stays importable without Gymnasium.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import ClassVar

import numpy as np


class FieldError(ValueError):
    """A bad configuration value: ``<section>.<field> <requirement>``.

    ``section`` is the path of the section that holds the field; :meth:`Section.from_dict`
    sets it to where the section sits in the whole configuration. ``{where}`` in ``text`` is
    replaced by that path and a dot (to name another field of the same section).
    """

    def __init__(self, field: str, text: str, section: str = ""):
        super().__init__(field, text, section)
        self.field, self.text, self.section = field, text, section

    def __str__(self):
        where = f"{self.section}." if self.section else ""
        return f"{where}{self.field} {self.text.replace('{where}', where)}"


# --- checks: one per kind of field ------------------------------------------------------------
def _interval(lo, hi, lo_open, unit):
    lb, hb = ("(" if lo_open else "["), "]"
    return f"{lb}{lo:g}, {hi:g}{hb}{(' ' + unit) if unit else ''}"


@dataclasses.dataclass(frozen=True)
class Number:
    """A real number in [lo, hi] (or (lo, hi] when ``lo_open``), in ``unit``."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    unit: str = ""

    def allowed(self, with_unit=True):
        return _interval(self.lo, self.hi, self.lo_open, self.unit if with_unit else "")

    def __call__(self, name, value):
        rng = self.allowed()
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise FieldError(name, f"must be a number in {rng}, got {value!r}")
        v = float(value)
        if not math.isfinite(v) and (self.lo == -math.inf or self.hi == math.inf):
            raise FieldError(name, f"must be a finite number in {rng}, got {value!r}")
        below = not math.isfinite(v) or (v <= self.lo if self.lo_open else v < self.lo)
        if below:
            rel = ">" if self.lo_open else ">="
            unit = f" {self.unit}" if self.unit else ""
            raise FieldError(name, f"must be {rel} {self.lo:g}{unit} (in {rng}), got {value!r}")
        if v > self.hi:
            raise FieldError(name, f"must be in {rng}, got {value!r}")
        return v


@dataclasses.dataclass(frozen=True)
class Integer:
    """An integer in [lo, hi]."""

    lo: int
    hi: int
    unit: str = ""

    def allowed(self, with_unit=True):
        return f"integer in [{self.lo}, {self.hi}]"

    def __call__(self, name, value):
        if (isinstance(value, bool) or not isinstance(value, int | np.integer)
                or not self.lo <= int(value) <= self.hi):
            raise FieldError(name, f"must be an integer in [{self.lo}, {self.hi}], got {value!r}")
        return int(value)


@dataclasses.dataclass(frozen=True)
class Vector:
    """``n`` real numbers, each checked by ``element``."""

    n: int
    element: Number

    @property
    def unit(self):
        return self.element.unit

    def allowed(self, with_unit=True):
        return f"{self.n} numbers, each in {self.element.allowed(with_unit)}"

    def __call__(self, name, value):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise FieldError(name, f"must be {self.n} finite numbers, got {value!r}") from None
        if arr.shape != (self.n,):
            raise FieldError(name, f"must be {self.n} finite numbers, got {value!r}")
        return tuple(self.element(f"{name}[{k}]", float(v)) for k, v in enumerate(arr))


@dataclasses.dataclass(frozen=True)
class Flag:
    """true or false."""

    unit: ClassVar[str] = ""

    def allowed(self, with_unit=True):
        return "true, false"

    def __call__(self, name, value):
        if not isinstance(value, bool | np.bool_):
            raise FieldError(name, f"must be true or false, got {value!r}")
        return bool(value)


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``options``."""

    options: tuple
    unit: ClassVar[str] = ""

    def allowed(self, with_unit=True):
        return ", ".join(self.options)

    def __call__(self, name, value):
        if value not in self.options:
            raise FieldError(name, f"must be one of {self.options}, got {value!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Text:
    """A string."""

    unit: ClassVar[str] = ""

    def allowed(self, with_unit=True):
        return "text"

    def __call__(self, name, value):
        if not isinstance(value, str):
            raise FieldError(name, f"must be a string, got {value!r}")
        return value


# --- field declarations -------------------------------------------------------------------------
def _field(default, check, doc, **kw):
    return dataclasses.field(default=default, metadata={"check": check, "doc": doc}, **kw)


def number(default, lo=-math.inf, hi=math.inf, *, lo_open=False, unit="", doc=""):
    """A float field in [lo, hi] ((lo, hi] with ``lo_open``)."""
    return _field(default, Number(lo, hi, lo_open, unit), doc)


def integer(default, lo, hi, *, unit="", doc=""):
    """An int field in [lo, hi]."""
    return _field(default, Integer(lo, hi, unit), doc)


def vector(default, n, lo=-math.inf, hi=math.inf, *, lo_open=False, unit="", doc=""):
    """A field of ``n`` floats, each in [lo, hi] ((lo, hi] with ``lo_open``), kept as a tuple."""
    return _field(tuple(default), Vector(n, Number(lo, hi, lo_open, unit)), doc)


def flag(default, *, doc=""):
    """A bool field."""
    return _field(default, Flag(), doc)


def choice(default, options, *, doc=""):
    """A field holding one of ``options`` (strings)."""
    return _field(default, Choice(tuple(options)), doc)


def text(default, *, doc=""):
    """A string field."""
    return _field(default, Text(), doc)


def custom(default, check, *, doc=""):
    """A field with its own check: a callable ``check(name, value) -> value`` with
    ``allowed(with_unit)`` and ``unit`` for the table."""
    return _field(default, check, doc)


def subsection(factory, *, doc=""):
    """A nested section; ``factory()`` gives its default."""
    cls = factory if isinstance(factory, type) else type(factory())
    return dataclasses.field(default_factory=factory, metadata={"section": cls, "doc": doc})


# --- sections -------------------------------------------------------------------------------------
def section(cls):
    """Class decorator: a frozen dataclass with the :class:`Section` behaviour, its field table
    appended to the docstring."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    cls.__doc__ = f"{cls.__doc__ or ''}\n\n{cls.table()}\n"
    return cls


class Section:
    """Shared behaviour of the schema dataclasses (see the module docstring)."""

    #: where the section sits in the whole configuration (error messages); "" at the top
    _path: ClassVar[str] = ""

    def _where(self) -> str:
        return self._path

    def __post_init__(self):
        try:
            for f in dataclasses.fields(self):
                value = getattr(self, f.name)
                if "check" in f.metadata:
                    new = f.metadata["check"](f.name, value)
                elif "section" in f.metadata:
                    new = value
                    if not isinstance(value, f.metadata["section"]):
                        raise FieldError(f.name, f"must be a {f.metadata['section'].__name__} "
                                                 f"or a mapping, got {value!r}")
                else:
                    continue
                if new is not value:
                    object.__setattr__(self, f.name, new)  # normalise the frozen field
            self._check()
        except FieldError as err:
            if not err.section:
                err.section = self._where()
            raise

    def _check(self):
        """Checks across fields (raise :class:`FieldError`); none by default."""

    @classmethod
    def schema_fields(cls):
        """The declared fields (those with a check or a nested section), in order."""
        return [f for f in dataclasses.fields(cls) if "check" in f.metadata
                or "section" in f.metadata]

    @classmethod
    def from_dict(cls, data, path=None):
        """Build from a mapping (nested sections may be mappings too); unknown keys are errors.
        ``path`` is where the section sits (error messages), by default ``cls._path``."""
        path = cls._path if path is None else path
        if isinstance(data, cls):
            return data
        if not isinstance(data, Mapping):
            raise ValueError(f"{path or 'config'} must be a mapping, got {data!r}")
        names = {f.name: f for f in cls.schema_fields()}
        unknown = sorted(set(data) - set(names))
        if unknown:
            where = f"{path}." if path else ""
            raise ValueError(
                f"unknown configuration key(s) {[where + k for k in unknown]}; "
                f"allowed in {path or 'the top level'}: {sorted(names)}"
            )
        kwargs = {}
        for key, value in data.items():
            sub = names[key].metadata.get("section")
            if sub is not None:
                value = sub.from_dict(value, f"{path}.{key}" if path else key)
            kwargs[key] = value
        try:
            return cls(**kwargs)
        except FieldError as err:
            err.section = path
            raise

    def to_dict(self):
        """A plain dict (tuples as lists) that :meth:`from_dict` turns back into ``self``."""
        out = {}
        for f in self.schema_fields():
            value = getattr(self, f.name)
            if isinstance(value, Section):
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[f.name] = value
        return out

    @classmethod
    def table(cls) -> str:
        """The markdown table of the fields: key, default, allowed values, unit, meaning."""
        rows = ["| Key | Default | Allowed | Unit | Meaning |", "|---|---|---|---|---|"]
        for f in cls.schema_fields():
            doc = f.metadata.get("doc", "")
            if "section" in f.metadata:
                sub = f.metadata["section"]
                rows.append(f"| `{f.name}` | | section `{sub.__name__}` | | {doc} |")
                continue
            check = f.metadata["check"]
            default = f.default
            if isinstance(default, tuple):
                default = [list(v) if isinstance(v, tuple) else v for v in default]
            if isinstance(default, bool):
                default = str(default).lower()
            rows.append(f"| `{f.name}` | {default} | {check.allowed(False)} | {check.unit} "
                        f"| {doc} |")
        return "\n".join(rows)
