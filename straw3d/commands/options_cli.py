"""Command-line flags built from an options dataclass's declarations (``straw3d.config_file``).

A setting is declared once, as a field with its check (range or choices), default and help; the
flag's type, default, choices and help text are read from there, so a flag cannot drift from the
setting it sets. Only the spelling is the command's (``flags``: field -> ``--flag``; the default is
the field's name with dashes). A flag field whose default is true becomes ``--no-<flag>``.
"""

from __future__ import annotations

import argparse
import dataclasses

from straw3d.config_file import check_of, default_of, section_checks, settings_of


def help_text(check, default, override: bool = False) -> str | None:
    """A flag's help: the declaration's, with the default and the range it declares (``override``:
    a flag over a config file's value, whose default is the config's)."""
    if not check.help:
        return None
    notes = []
    if check.kind == "number":
        lo, hi = (int(x) if check.integer and abs(x) != float("inf") else f"{x:g}" for x in (check.lo, check.hi))
        notes.append(f"{'(' if check.lo_open else '['}{lo}, {hi}]")
    if check.kind == "vector":
        notes.append(f"each in [{check.lo:g}, {check.hi:g}]")
    shown = ",".join(f"{x:g}" for x in default) if isinstance(default, (list, tuple)) else default
    if override:
        notes.append("default: the config's" + ("" if default in (None, "") or check.kind in ("folder", "flag")
                                                 else f", else {shown}"))
    elif check.kind != "flag" and default not in (None, ""):
        notes.append(f"default {shown}")
    return check.help + (f" ({'; '.join(notes)})" if notes else "")


def numbers_type(integer: bool):
    """argparse type of a list setting: comma-separated numbers (``10,30,50``)."""
    def parse(text: str) -> tuple:
        try:
            return tuple((int if integer else float)(x) for x in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    return parse


def _add_flag(parser, spelling: str, dest: str, c, default, metavar: str | None, where: str,
              override: bool = False) -> None:
    """One flag ``spelling`` setting ``dest`` as the check ``c`` and ``default`` declare it;
    ``override``: the flag overrides a config file's value, so it defaults to None (not given)."""
    kw = {"dest": dest, "help": help_text(c, default, override),
          "metavar": metavar or spelling.lstrip("-").upper().replace("-", "_")}
    if c.kind == "flag":
        kw["action"] = "store_false" if default else "store_true"
        kw.pop("metavar", None)
    elif c.kind == "choice":
        kw.update(choices=list(c.options), default=default)
        if c.options and not isinstance(c.options[0], str):
            kw["type"] = type(c.options[0])  # --version 2: the declared choices are numbers
        kw.pop("metavar")  # argparse shows the choices
    elif c.kind == "number":
        kw.update(type=int if c.integer else float, default=default)
    elif c.kind == "vector":  # --elevations 10,30,50; the length is validate's to check
        kw.update(type=numbers_type(c.integer), default=default)
    elif c.kind in ("text", "folder"):
        kw.update(default=default)
    else:
        raise TypeError(f"{where}: a {c.kind} setting has no flag form")
    if override:
        kw["default"] = None
    parser.add_argument(spelling, **kw)


def _spelling(name: str, c, default, flags: dict) -> str:
    dashed = name.replace("_", "-")
    return flags.get(name) or (f"--no-{dashed}" if c.kind == "flag" and default else f"--{dashed}")


def add_options(parser: argparse.ArgumentParser, cls, flags: dict | None = None, skip=(), metavars: dict | None = None):
    """Add one flag per field of the dataclass ``cls`` (sections and ``skip`` left out), each with
    the type, default, choices and help its declaration gives. Returns {field name: flag}."""
    flags, metavars = flags or {}, metavars or {}
    out = {}
    for name in settings_of(cls):
        if name in skip:
            continue
        c, default = check_of(cls, name), default_of(cls, name)
        spelling = _spelling(name, c, default, flags)
        _add_flag(parser, spelling, name, c, default, metavars.get(name), f"{cls.__name__}.{name}")
        out[name] = spelling
    return out


def add_overrides(parser: argparse.ArgumentParser, cls, names, flags: dict | None = None) -> dict:
    """Flags over a config file's settings ``names`` of ``cls`` (``straw3d build --workers 2``):
    type, choices and help from the declarations, default None (the file's value stands; the
    declaration checks the value with the file's). Returns {field name: flag}."""
    flags = flags or {}
    out = {}
    for name in names:
        c, default = check_of(cls, name), default_of(cls, name)
        spelling = _spelling(name, c, default, flags)
        _add_flag(parser, spelling, name, c, default, None, f"{cls.__name__}.{name}", override=True)
        out[name] = spelling
    return out


def add_section_options(parser: argparse.ArgumentParser, cls, section: str, flags: dict | None = None, skip=()):
    """Flags for the fields of ``cls``'s section ``section`` whose checks the section field declares
    (``section(Rig, fields=RIG_CHECKS)``), defaults from the section's default. Their dests are
    dotted (``camera.focal_mm``), which :func:`options_from_args` puts back in the section.
    Returns {dotted name: flag}."""
    flags = flags or {}
    held = default_of(cls, section)
    out = {}
    for name, c in section_checks(cls, section).items():
        if name in skip:
            continue
        default = getattr(held, name)
        spelling = _spelling(name, c, default, flags)
        _add_flag(parser, spelling, f"{section}.{name}", c, default, None, f"{cls.__name__}.{section}.{name}")
        out[f"{section}.{name}"] = spelling
    return out


def options_from_args(cls, args: argparse.Namespace, fields, **extra):
    """``cls`` built from the parsed flags of ``fields`` (what :func:`add_options` and
    :func:`add_section_options` returned) and ``extra``; a dotted field sets its section's field."""
    values, sections = {}, {}
    for name in fields:
        head, _, rest = name.partition(".")
        if rest:
            sections.setdefault(head, {})[rest] = getattr(args, name)
        else:
            values[name] = getattr(args, name)
    for head, sub in sections.items():
        values[head] = dataclasses.replace(default_of(cls, head), **sub)
    return cls(**values, **extra)
