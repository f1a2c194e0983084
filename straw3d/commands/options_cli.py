"""Command-line flags built from an options dataclass's declarations (``straw3d.config_file``).

A setting is declared once, as a field with its check (range or choices), default and help; the
flag's type, default, choices and help text are read from there, so a flag cannot drift from the
setting it sets. Only the spelling is the command's (``flags``: field -> ``--flag``; the default is
the field's name with dashes). A flag field whose default is true becomes ``--no-<flag>``.
"""

from __future__ import annotations

import argparse
import dataclasses

from straw3d.config_file import check_of, default_of, settings_of


def help_text(check, default) -> str | None:
    """A flag's help: the declaration's, with the default and the range it declares."""
    if not check.help:
        return None
    notes = []
    if check.kind == "number":
        lo, hi = (int(x) if check.integer and abs(x) != float("inf") else x for x in (check.lo, check.hi))
        notes.append(f"{'(' if check.lo_open else '['}{lo}, {hi}]")
    if check.kind != "flag" and default not in (None, ""):
        notes.append(f"default {default}")
    return check.help + (f" ({'; '.join(notes)})" if notes else "")


def add_options(parser: argparse.ArgumentParser, cls, flags: dict | None = None, skip=(), metavars: dict | None = None):
    """Add one flag per field of the dataclass ``cls`` (sections and ``skip`` left out), each with
    the type, default, choices and help its declaration gives. Returns {field name: flag}."""
    flags, metavars = flags or {}, metavars or {}
    out = {}
    for name in settings_of(cls):
        if name in skip:
            continue
        f = next(f for f in dataclasses.fields(cls) if f.name == name)
        c = check_of(cls, f.name)
        default = default_of(cls, f.name)
        dashed = f.name.replace("_", "-")
        spelling = flags.get(f.name) or (f"--no-{dashed}" if c.kind == "flag" and default else f"--{dashed}")
        kw = {"dest": f.name, "help": help_text(c, default),
              "metavar": metavars.get(f.name, spelling.lstrip("-").upper().replace("-", "_"))}
        if c.kind == "flag":
            kw["action"] = "store_false" if default else "store_true"
            kw.pop("metavar", None)
        elif c.kind == "choice":
            kw.update(choices=list(c.options), default=default)
            if c.options and not isinstance(c.options[0], str):
                kw["type"] = type(c.options[0])  # --version 2: the declared choices are numbers
        elif c.kind == "number":
            kw.update(type=int if c.integer else float, default=default)
        elif c.kind == "text":
            kw.update(default=default)
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: a {c.kind} setting has no flag form")
        if c.kind == "choice":
            kw.pop("metavar")  # argparse shows the choices
        parser.add_argument(spelling, **kw)
        out[f.name] = spelling
    return out


def options_from_args(cls, args: argparse.Namespace, fields, **extra):
    """``cls`` built from the parsed flags of ``fields`` (what :func:`add_options` returned) and ``extra``."""
    return cls(**{name: getattr(args, name) for name in fields}, **extra)
