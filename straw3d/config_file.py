"""Reading a Straw3D config: the one way a setting is declared, read and checked.

A setting is a dataclass field declared with one of the helpers below (:func:`rng`, :func:`choice`,
:func:`interval`, :func:`vector`, :func:`flag`, :func:`text`, :func:`folder`, :func:`mapping`,
:func:`overrides`), which put its range or choices in the field's metadata; a field whose value is
a dataclass is a section (:func:`section`) and is walked in turn. :func:`validate` is the one check (every section, every field) and
:func:`load` reads a mapping into a dataclass (unknown keys refused, sections read recursively)
and validates it. Whichever section finds a problem, it reads the same: an
:class:`~straw3d.errors.InputError` naming the file and the dotted field (``render.scene.leaves.count``).

The geometry layer imports nothing of this, so a section may be a plain dataclass declared
elsewhere (``geometry.camera.Rig``): the field that holds it declares its fields' checks
(``section(fields={...})``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from straw3d.errors import InputError

_CHECK = "straw3d.check"  # the metadata key of a field's check
_FIELDS = "straw3d.fields"  # the checks a section field declares for the fields of its dataclass
_GIVEN = "straw3d.given"  # a field set by the section's holder, not read from the section


@dataclass(frozen=True)
class Check:
    """What a field may hold. ``kind``: number, choice, interval, vector, flag, text, folder, mapping,
    keyed or overrides."""

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False
    lo_open: bool = False  # the range is (lo, hi] rather than [lo, hi]
    options: tuple = ()
    n: int = 0  # vector length
    optional: bool = False  # None (YAML null) is allowed
    what: str = ""  # how the expected value reads in a message
    at_least: str | None = None  # a sibling field this one may not be below
    only_with: tuple | None = None  # (sibling, value): a set value needs sibling == value
    exists: bool = False  # folder: must exist (a directory)
    of: type | None = None  # overrides / keyed: the dataclass whose fields the mapping sets / holds
    help: str = ""  # what the setting does, for people: a command's --help is built from it


def _field(check: Check, default, **kw):
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata={_CHECK: check}, **kw)
    if default is dataclasses.MISSING:
        return field(metadata={_CHECK: check}, **kw)
    return field(default=default, metadata={_CHECK: check}, **kw)


def rng(lo, hi, default=dataclasses.MISSING, *, integer=False, lo_open=False, optional=False, at_least=None, help=""):
    """A number in [lo, hi] (``lo_open``: (lo, hi]); ``integer``: an int; ``at_least``: a sibling field."""
    return _field(Check("number", lo, hi, integer=integer, lo_open=lo_open, optional=optional, at_least=at_least,
                        help=help), default)


def choice(options, default=dataclasses.MISSING, *, optional=False, only_with=None, help=""):
    return _field(Check("choice", options=tuple(options), optional=optional, only_with=only_with, help=help), default)


def interval(lo, hi, default=dataclasses.MISSING, *, integer=False):
    """``[low, high]`` with lo <= low <= high <= hi (a range a value is drawn from)."""
    return _field(Check("interval", lo, hi, integer=integer), default)


def vector(n, lo, hi, default=dataclasses.MISSING, *, integer=False, what="", optional=False, help=""):
    """``n`` numbers in [lo, hi] (``n`` 0: one or more, a list such as a capture's camera heights);
    ``what`` says how the expected value reads (``[r, g, b] ...``)."""
    return _field(Check("vector", lo, hi, integer=integer, n=n, what=what, optional=optional, help=help), default)


def flag(default=dataclasses.MISSING, *, only_with=None, help=""):
    """true or false; ``only_with=(sibling, value)``: true needs the sibling at that value."""
    return _field(Check("flag", only_with=only_with, help=help), default)


def text(default=dataclasses.MISSING, *, optional=False, what="a string", only_with=None, help=""):
    return _field(Check("text", optional=optional, what=what, only_with=only_with, help=help), default)


def folder(default=dataclasses.MISSING, *, optional=False, what="a folder", exists=False, help=""):
    """A path (read as a ``Path``, ``~`` expanded); ``exists``: it must be a directory; ``what``
    names it in the message when it is missing."""
    return _field(Check("folder", optional=optional, what=what, exists=exists, help=help), default)


def mapping(*, what="a mapping"):
    """A mapping its user reads (``build.reconstruct``: add_berry's options, read in the job)."""
    return field(default_factory=dict, metadata={_CHECK: Check("mapping", what=what)})


def keyed(cls, *, what="a mapping of names to sections"):
    """A mapping of names (a berry id, say) to sections of the dataclass ``cls``, each read and
    checked as a section (``build.reconstruct.berries: {berry_a: {top: ...}}``)."""
    return field(default_factory=dict, metadata={_CHECK: Check("keyed", what=what, of=cls)})


def overrides(cls):
    """A mapping setting some fields of the dataclass ``cls``, each checked as ``cls`` declares it
    (a train preset's ``--set``-style overrides, ``train: {keypoints: {epochs: 5}}``)."""
    return field(default_factory=dict, metadata={_CHECK: Check("overrides", of=cls)})


def given(default=None, *, owner: bool = False):
    """A field its holder sets (``Straw3DConfig.source``, the file it was read from): not a key of
    the section, not checked there. ``owner``: a reference to the object holding this section
    (``BuildConfig.config``), left out of comparison and repr (they would go round in a circle)."""
    return field(default=default, metadata={_GIVEN: True}, compare=not owner, repr=not owner)


def section(cls=None, *, optional=False, fields: dict | None = None, default=dataclasses.MISSING):
    """A nested dataclass (``cls``'s defaults unless given); ``fields``: checks for the fields of
    a dataclass that cannot declare its own (``{"focal_mm": rng(1, 2000)}``, the helpers' fields)."""
    meta = {_FIELDS: {k: v.metadata[_CHECK] for k, v in (fields or {}).items()}} if fields else {}
    if default is not dataclasses.MISSING or optional:
        return field(default=None if default is dataclasses.MISSING else default, metadata=meta)
    return field(default_factory=cls, metadata=meta)


# ---- the validator ---------------------------------------------------------------------------------

def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _number_problem(c: Check, v) -> str | None:
    if not _is_number(v) or (c.integer and not isinstance(v, int)):
        return f"expected {'an integer' if c.integer else 'a number'}, got {v!r}"
    if not ((c.lo < v if c.lo_open else c.lo <= v) and v <= c.hi):
        return f"{v!r} is out of range {'(' if c.lo_open else '['}{_num(c.lo)}, {_num(c.hi)}]"
    return None


def _problem(c: Check, v, obj) -> str | None:
    """What is wrong with the value ``v`` of a field declared ``c`` of ``obj``, or None."""
    if v is None and c.optional:
        return None
    if c.kind == "number":
        bad = _number_problem(c, v)
        if bad is None and c.at_least is not None and obj is not None and v < getattr(obj, c.at_least):
            bad = f"{v!r} is below {c.at_least} {getattr(obj, c.at_least)!r}"
        return bad
    if c.kind == "choice":
        return None if v in c.options else f"expected one of {c.options}, got {v!r}"
    if c.kind == "flag":
        return None if isinstance(v, bool) else f"expected true or false, got {v!r}"
    if c.kind == "text":
        return None if isinstance(v, str) else f"expected {c.what}{' or null' if c.optional else ''}, got {v!r}"
    if c.kind == "mapping":
        return None if isinstance(v, dict) else f"expected {c.what}, got {v!r}"
    if c.kind == "folder":
        if v is None or v == "" or not isinstance(v, (str, Path)):
            return f"missing: {c.what} is required" if v in (None, "") else f"expected a folder path, got {v!r}"
        if c.exists and not Path(v).is_dir():
            return f"{v}: {c.what} does not exist"
        return None
    if c.kind == "interval":
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            return f"expected [low, high]{' integers' if c.integer else ''}, got {v!r}"
        bad = next((b for b in (_number_problem(c, x) for x in v) if b), None)
        return bad or (f"low {v[0]} is above high {v[1]}" if v[0] > v[1] else None)
    if c.kind == "vector":
        what = c.what or f"{c.n or 'one or more'} numbers in [{_num(c.lo)}, {_num(c.hi)}]"
        if not (isinstance(v, (list, tuple)) and (len(v) == c.n if c.n else len(v) >= 1)) or any(
                _number_problem(c, x) for x in v):
            return f"expected {what}, got {v!r}"
        return None
    raise ValueError(f"unknown check kind {c.kind!r}")


def _unset(c: Check, v) -> bool:
    return v is None or v is False or (c.kind == "folder" and v == "")


def validate(obj, source=None, prefix: str | None = None, checks: dict | None = None) -> None:
    """Check every declared field of the dataclass ``obj`` and of its sections, in field order;
    raise an InputError naming ``source`` and the first bad field as ``prefix.name``."""
    checks = checks or {}
    for f in dataclasses.fields(obj):
        if f.metadata.get(_GIVEN):
            continue
        name = _dotted(prefix, f.name)
        v = getattr(obj, f.name)
        c = checks.get(f.name) or f.metadata.get(_CHECK)
        if c is not None and c.kind == "overrides":
            _validate_overrides(c.of, v, source, name)
        elif c is not None and c.kind == "keyed":
            if not isinstance(v, dict):
                raise InputError(source, f"expected {c.what}, got {v!r}", field=name)
            for k, sub in v.items():
                validate(sub, source, _dotted(name, str(k)))
        elif c is not None:
            bad = _problem(c, v, obj)
            if bad is None and c.only_with and not _unset(c, v) and getattr(obj, c.only_with[0]) != c.only_with[1]:
                bad = f"{f.name} only makes sense with {c.only_with[0]}: {c.only_with[1]}"
            if bad:
                raise InputError(source, bad, field=name)
        elif dataclasses.is_dataclass(v):
            validate(v, source, name, f.metadata.get(_FIELDS))


def _validate_overrides(cls, d, source, prefix) -> None:
    if not isinstance(d, dict):
        raise InputError(source, f"expected a mapping, got {type(d).__name__}", field=prefix)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    reject_unknown(d, fields, source, prefix)
    for key, v in d.items():
        c = fields[key].metadata.get(_CHECK)
        bad = _problem(c, v, None) if c is not None else None
        if bad:
            raise InputError(source, bad, field=_dotted(prefix, key))


# ---- reading ---------------------------------------------------------------------------------------

def _dotted(prefix: str | None, key: str) -> str:
    if not prefix:
        return key
    return f"{prefix} {key}" if prefix.startswith("--") else f"{prefix}.{key}"


def reject_unknown(d: dict, known, source, prefix: str | None = None, kind: str = "setting") -> None:
    """Raise naming the first key of ``d`` not in ``known`` (as ``prefix.key``), and all of them."""
    unknown = sorted(set(d) - set(known), key=str)
    if unknown:
        raise InputError(source, f"unknown {kind}(s) {unknown}; known: {sorted(known)}",
                         field=_dotted(prefix, str(unknown[0])))


def _section_type(hint):
    """The dataclass a field annotated ``hint`` holds (``X`` or ``X | None``), or None."""
    if dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


def _read(cls, d, source, prefix):
    if not isinstance(d, dict):
        raise InputError(source, f"expected a mapping, got {type(d).__name__}", field=prefix)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.metadata.get(_GIVEN)}
    reject_unknown(d, fields, source, prefix, kind="setting" if prefix else "section")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in d.items():
        f, sub = fields[key], _section_type(hints[key])
        c = f.metadata.get(_CHECK)
        if sub is not None and value is None:
            # ``render:`` left empty in YAML (null): a section with defaults reads as its defaults,
            # as it did before one reader; an optional section stays unset.
            kwargs[key] = (None if f.default_factory is dataclasses.MISSING
                           else _read(sub, {}, source, _dotted(prefix, key)))
        elif sub is not None and not dataclasses.is_dataclass(value):
            kwargs[key] = _read(sub, value, source, _dotted(prefix, key))
        elif c is not None and c.kind == "keyed":
            if not isinstance(value, dict):
                raise InputError(source, f"expected {c.what}, got {value!r}", field=_dotted(prefix, key))
            kwargs[key] = {str(k): v if dataclasses.is_dataclass(v) else
                           _read(c.of, {} if v is None else v, source, _dotted(_dotted(prefix, key), str(k)))
                           for k, v in value.items()}
        elif c is not None and c.kind == "folder" and c.optional and value == "":
            kwargs[key] = None  # an optional folder left empty is not set (not the working directory)
        elif c is not None and c.kind == "folder" and isinstance(value, (str, Path)) and value != "":
            kwargs[key] = Path(os.path.expanduser(str(value)))
        else:
            kwargs[key] = list(value) if isinstance(value, tuple) else value
    for name, f in fields.items():
        if name not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            c = f.metadata.get(_CHECK)
            raise InputError(source, f"missing: {c.what if c else name} is required", field=_dotted(prefix, name))
    return cls(**kwargs)


def load(cls, d, source=None, prefix: str | None = None):
    """The dataclass ``cls`` read from the mapping ``d`` (None: defaults), validated: unknown keys,
    missing required fields and bad values raise an InputError naming ``source`` and ``prefix.field``."""
    obj = _read(cls, {} if d is None else d, source, prefix)
    validate(obj, source, prefix)
    return obj


def read_config_file(path, expected: str, empty_ok: bool = False) -> dict:
    """The top-level mapping of the YAML file ``path``; ``expected`` says what it should hold
    ("a mapping with ..."), ``empty_ok`` reads an empty file as ``{}``."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        raise InputError(path, f"cannot read config: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise InputError(path, f"not valid YAML: {e}") from None
    if doc is None and empty_ok:
        return {}
    if not isinstance(doc, dict):
        raise InputError(path, f"expected {expected}")
    return doc


def parse_set(item, option: str = "--set", dotted: bool = True,
              example: str = "render.lighting.randomise=false") -> tuple[list[str], object]:
    """One ``KEY=VALUE`` of a ``--set`` option: ``(KEY's dotted parts, VALUE)``, VALUE read as YAML
    (``false``, ``12``, ``[0, 90]``, ``{num: 5}``, ``null``; ``None`` also reads as null, and a number
    YAML 1.1 leaves a string, ``1e-3``, as the number). ``dotted`` false: KEY is one name. The one
    reader of every command's ``--set``; what the value may be is checked where it is read."""
    import json

    key, sep, value = str(item).partition("=")
    parts = key.strip().split(".") if dotted else [key.strip()]
    if not sep or not all(parts):
        raise InputError(None, f"expected {'SECTION.KEY' if dotted else 'KEY'}=VALUE, got {item!r} (e.g. {option} "
                               f"{example})", field=option)
    if value.strip() == "None":
        return parts, None
    try:
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError as e:
        raise InputError(None, f"{key}: {value!r} is not a YAML value ({e.problem})", field=option) from None
    if isinstance(parsed, str):
        try:
            number = json.loads(value)
        except json.JSONDecodeError:
            number = None
        if _is_number(number):
            parsed = number
    return parts, parsed


def apply_sets(doc: dict, items, option: str = "--set") -> dict:
    """A copy of the config mapping ``doc`` with each ``KEY=VALUE`` of ``items`` set, ``KEY`` dotted
    through the sections (``render.lighting.randomise=false``), ``VALUE`` read by :func:`parse_set`.
    Nothing is checked here beyond the syntax: the result is read like the file itself, so an
    unknown key or a bad value is refused by name."""
    import copy

    out = copy.deepcopy(doc)
    for item in items or ():
        parts, parsed = parse_set(item, option)
        key = ".".join(parts)
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            elif not isinstance(nxt, dict):
                raise InputError(None, f"{key}: {'.'.join(parts[:i + 1])} is {nxt!r}, not a section", field=option)
            node = nxt
        node[parts[-1]] = parsed
    return out


def sets_source(source, items) -> str | None:
    """How a config read with ``--set`` names itself in messages and in the manifest."""
    if not items:
        return None if source is None else str(source)
    return f"{source if source is not None else 'built-in defaults'} with --set {' '.join(map(str, items))}"


def settings_of(cls) -> list[str]:
    """The fields of the dataclass ``cls`` that declare a check (its settings; sections left out)."""
    return [f.name for f in dataclasses.fields(cls) if _CHECK in f.metadata]


def check_of(cls, name: str) -> Check:
    """The :class:`Check` the dataclass ``cls`` declares for its field ``name``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return f.metadata[_CHECK]


def check_value(cls, name: str, value, source=None, field: str | None = None) -> None:
    """Check one ``value`` against the declaration of the field ``name`` of the dataclass ``cls``
    (outside a whole config: a Python call's argument); raise the InputError the reader would,
    naming ``field`` (default ``name``)."""
    bad = _problem(check_of(cls, name), value, None)
    if bad:
        raise InputError(source, bad, field=field or name)


def set_fields(obj, base=None) -> dict:
    """The fields of the dataclass ``obj`` that differ from their declared defaults (or from the
    object ``base``'s), as plain data (sections walked in turn, each against the default its
    section field declares, left out when nothing in them is set): what a user gave."""
    out = {}
    for f in dataclasses.fields(obj):
        if f.metadata.get(_GIVEN) or not f.init:
            continue
        v = getattr(obj, f.name)
        default = getattr(base, f.name) if base is not None else default_of(type(obj), f.name)
        if dataclasses.is_dataclass(v):
            sub = set_fields(v, default if dataclasses.is_dataclass(default) else None)
            if sub:
                out[f.name] = sub
            continue
        if isinstance(v, dict):
            v = {k: set_fields(x) if dataclasses.is_dataclass(x) else x for k, x in v.items()}
        if v != default:
            out[f.name] = str(v) if isinstance(v, Path) else v
    return out


def section_checks(cls, name: str) -> dict:
    """The checks the dataclass ``cls``'s section field ``name`` declares for the fields of the
    dataclass it holds (``section(Rig, fields=...)``): {field: Check}."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return dict(f.metadata.get(_FIELDS, {}))


def default_of(cls, name: str):
    """The default the dataclass ``cls`` declares for its field ``name``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
