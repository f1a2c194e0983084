"""The choices ``synth-berries --version 2`` leaves to its user (issue 22): which ripeness stages
and shape families are drawn, how the achenes and the skin look, how glossy the skin is.

Declared once here, with their allowed names: the command line (``--ripeness ripe=0.8,turning=0.2``),
the config's ``build.synthetic`` section (``ripeness: {ripe: 0.8, turning: 0.2}``) and the Python
call (``synth_berries(..., options=SynthOptions(...))``) read them through :func:`synth_options`,
which names the option and the allowed names when a name is unknown. Every option left unset keeps
version 2's own draw, so a berry made without options is byte for byte the berry made before they
existed; a berry made with them records them in ``berry.yaml`` (``synth.options``).

``look="field"`` is a preset calibrated on real ripe fruit (docs/berry_asset.md "Field-like
berries"): the skin and seed colours measured on the YCB 012 scan's texture, the seed contrast
matched to that scan's, a matte skin, and the ripeness and shape mix of a greenhouse picking set
(all ripe; conic, heart-shaped and wider-than-long fruit). Each option given beside it wins.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from straw3d.berries.synth_skin import STAGES
from straw3d.config_file import rng
from straw3d.errors import InputError

# Version 2's own families (drawn uniformly when --shapes is not given: the order is part of the
# seeded draw, so it never changes) and the families only --shapes draws.
DEFAULT_FAMILIES = ("conic", "wedge", "globose", "elongated")
SHAPE_FAMILIES = DEFAULT_FAMILIES + ("heart", "wide")
RIPENESS_STAGES = tuple(STAGES)
LOOKS = ("field",)

# The "field" preset (docs/berry_asset.md "Field-like berries"): colours and seed contrast measured
# on samples/ycb_012_strawberry/texture_map.jpg (straw3d.berries.skin_stats); gloss chosen (a
# texture cannot measure it); the mix of issue 22's real set (36 of 36 ripe, conic, heart or wide).
FIELD_LOOK = {"ripeness": {"ripe": 1.0}, "shapes": {"conic": 1.0, "heart": 1.0, "wide": 1.0},
              "skin": "field", "achene_contrast": 0.8, "roughness": 0.6, "specular": 0.3}


def _weights_dataclass(name: str, names: tuple[str, ...]):
    """A dataclass with one weight field per name, for config_file.overrides: the config section
    refuses an unknown name (listing the known ones) and a negative weight by the field's name."""
    return dataclasses.make_dataclass(name, [(n, float, rng(0.0, 1e6, 0.0)) for n in names])


RipenessWeights = _weights_dataclass("RipenessWeights", RIPENESS_STAGES)
ShapeWeights = _weights_dataclass("ShapeWeights", SHAPE_FAMILIES)


@dataclass(frozen=True)
class SynthOptions:
    """Version-2 choices; None: version 2's own draw (what it did before these options)."""

    ripeness: dict | None = None  # stage -> weight (normalised to sum 1)
    shapes: dict | None = None  # family -> weight (normalised to sum 1)
    achene_contrast: float | None = None  # 1: v2's painted seeds and pits; 0: skin-coloured (pits only)
    skin: str | None = None  # synth_skin.SKINS: "field" = the ripe skin measured on a real scan
    roughness: float | None = None  # the skin's Principled roughness (material.roughness)
    specular: float | None = None  # its Specular IOR Level (material.specular)
    look: str | None = None  # the preset these came from, recorded for the reader

    def is_default(self) -> bool:
        return self.record() is None

    def record(self) -> dict | None:
        """What ``berry.yaml`` records (``synth.options``); None when nothing is set."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        return d or None


def _option_name(key: str, prefix: str | None) -> str:
    if prefix == "--":
        return "--" + key.replace("_", "-")
    return f"{prefix}.{key}" if prefix else key


def parse_weights(value, allowed: tuple[str, ...], option: str, what: str, source=None) -> dict:
    """``{name: weight}`` (sum 1, in ``allowed``'s order) from ``"a=0.8,b=0.2"`` (a bare name weighs
    1) or a mapping. An unknown name, a bad or negative weight, a name given twice or no positive
    weight is an InputError naming ``option`` (and, for a name, the allowed ones)."""
    if isinstance(value, str):
        items = []
        for part in (p.strip() for p in value.split(",")):
            if not part:
                continue
            name, sep, w = part.partition("=")
            name = name.strip()
            try:
                weight = float(w) if sep else 1.0
            except ValueError:
                raise InputError(source, f"weight of {name!r} is not a number: {w.strip()!r} "
                                         f"(expected NAME=WEIGHT,..., e.g. {allowed[0]}=0.8,{allowed[1]}=0.2)",
                                 field=option) from None
            items.append((name, weight))
    elif isinstance(value, dict):
        items = list(value.items())
    else:
        raise InputError(source, f"expected NAME=WEIGHT,... or a mapping of {what}s to weights, got {value!r}",
                         field=option)
    out: dict[str, float] = {}
    for name, weight in items:
        if name not in allowed:
            raise InputError(source, f"unknown {what} {name!r}; allowed: {', '.join(allowed)}", field=option)
        if name in out:
            raise InputError(source, f"{what} {name!r} given twice", field=option)
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) \
                or weight < 0:
            raise InputError(source, f"weight of {name!r} must be a number >= 0, got {weight!r}", field=option)
        out[name] = float(weight)
    total = sum(out.values())
    if total <= 0:
        raise InputError(source, f"no {what} has a positive weight (allowed: {', '.join(allowed)})", field=option)
    return {n: float(f"{out[n] / total:.6g}") for n in allowed if out.get(n, 0.0) > 0}


def synth_options(ripeness=None, shapes=None, achene_contrast=None, skin=None, roughness=None, specular=None,
                  look=None, *, prefix: str | None = None, source=None) -> SynthOptions:
    """Checked :class:`SynthOptions`; ``look`` fills the options left None. ``prefix`` says how
    an option is named in a message: ``"--"`` (``--achene-contrast``), a config section
    (``build.synthetic``: ``build.synthetic.achene_contrast``) or None (the Python keyword)."""
    from straw3d.berries.options import check  # the declarations (berries/options.py import this module)

    name = lambda key: _option_name(key, prefix)  # noqa: E731
    given = {"ripeness": ripeness, "shapes": shapes, "achene_contrast": achene_contrast, "skin": skin,
             "roughness": roughness, "specular": specular}
    given = {k: (None if v in ({}, "") else v) for k, v in given.items()}  # an empty mapping: not set
    if look is not None:
        check("look", look, source, name("look"))
        given = {k: (FIELD_LOOK[k] if v is None else v) for k, v in given.items()}
    out = dict(given)
    if given["ripeness"] is not None:
        out["ripeness"] = parse_weights(given["ripeness"], RIPENESS_STAGES, name("ripeness"), "ripeness stage", source)
    if given["shapes"] is not None:
        out["shapes"] = parse_weights(given["shapes"], SHAPE_FAMILIES, name("shapes"), "shape family", source)
    for key in ("skin", "achene_contrast", "roughness", "specular"):
        if given[key] is not None:
            check(key, given[key], source, name(key))
            out[key] = given[key] if key == "skin" else float(given[key])
    return SynthOptions(**out, look=look)


def as_options(options, source=None) -> SynthOptions:
    """``options`` as :class:`SynthOptions`: None (none set), a SynthOptions (checked again), or a
    mapping of :func:`synth_options` keywords (a config section's fields)."""
    if options is None:
        return SynthOptions()
    if isinstance(options, SynthOptions):
        d = {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
        look = d.pop("look")
        # Re-checking a preset's expansion is idempotent; the look is kept for the record.
        checked = synth_options(**d, source=source)
        return dataclasses.replace(checked, look=look)
    if isinstance(options, dict):
        return synth_options(**options, source=source)
    raise TypeError(f"options must be SynthOptions, a mapping or None, got {type(options).__name__}")
