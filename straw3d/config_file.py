"""Reading a Straw3D config file, shared by its sections' parsers (render, build).

One place for the checks every section makes, so a bad file or an unknown key reads the same
whichever section finds it: an :class:`~straw3d.errors.InputError` naming the file and the field.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from straw3d.errors import InputError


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


def reject_unknown(d: dict, known, source, prefix: str | None = None, kind: str = "setting") -> None:
    """Raise naming the first key of ``d`` not in ``known`` (as ``prefix.key``), and all of them."""
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise InputError(source, f"unknown {kind}(s) {unknown}; known: {sorted(known)}",
                         field=f"{prefix}.{unknown[0]}" if prefix else unknown[0])
