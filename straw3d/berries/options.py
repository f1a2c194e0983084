"""The procedural berries' settings, each declared once: type, default, range or choices, help.

:class:`SyntheticConfig` is what ``straw3d synth-berries`` takes (its flags are built from these
fields by ``straw3d.commands.options_cli``, N and the two mixes excepted: N is positional and a
mix is written ``ripe=0.8,turning=0.2`` on the command line) and what a build's ``synthetic:``
section sets; :func:`straw3d.berries.synth.synth_berries` and
:func:`straw3d.berries.synth_options.synth_options` check their arguments against these same
declarations (:func:`check`). Light to import: numpy-free.
"""

from __future__ import annotations

from dataclasses import dataclass

from straw3d.berries.synth_options import LOOKS, RipenessWeights, ShapeWeights
from straw3d.berries.synth_skin import SKINS
from straw3d.config_file import check_value, choice, overrides as weights_of, rng
from straw3d.seeds import SEED_RANGE

VERSIONS = (1, 2)


@dataclass
class SyntheticConfig:
    """``n`` procedural berries generated with ``seed`` (straw3d.berries.synth.synth_berries); the
    version-2 options (straw3d.berries.synth_options, docs/berry_asset.md), unset: v2's own draw."""

    n: int = rng(1, 100000, 127, integer=True, help="how many berries")
    seed: int = rng(*SEED_RANGE, 0, integer=True, help="population seed (recorded in each berry.yaml)")
    faces: int = rng(300, 200000, 4000, integer=True, help="approximate faces per berry (fruit body + calyx)")
    texture_px: int = rng(64, 8192, 512, integer=True, help="texture image size")
    version: int = choice(VERSIONS, 1, help=(
        "1: the original generator (same files for the same seed); 2: shape families (conic, wedge, globose, "
        "elongated), ripeness stages, achene pits (normal map), subsurface scattering, ids synth2_s<seed>_<i>"))
    ripeness: dict = weights_of(RipenessWeights)  # {stage: weight}, e.g. {ripe: 0.8, turning: 0.2}
    shapes: dict = weights_of(ShapeWeights)  # {family: weight}, e.g. {conic: 1, heart: 1, wide: 1}
    achene_contrast: float | None = rng(0.0, 1.0, None, optional=True, help=(
        "achenes as low-contrast dimples: seed colour and pit shade blended into the skin with this weight "
        "(default: v2's painted seeds and pits)"))
    skin: str | None = choice(SKINS, None, optional=True, help=(
        "skin colours (field: the ripe stage's colours measured on a real ripe berry; default v2)"))
    roughness: float | None = rng(0.0, 1.0, None, optional=True, help=(
        "the skin's own Principled roughness (berry.yaml material.roughness; higher is less glossy; default: the "
        "render config's)"))
    specular: float | None = rng(0.0, 1.0, None, optional=True, help=(
        "the skin's Specular IOR Level (material.specular; lower is less waxy; default 0.5)"))
    look: str | None = choice(LOOKS, None, optional=True, help=(
        "a preset (field: ripe only; conic, heart and wide; the field skin; contrast, roughness and specular of "
        "real fruit); options given beside it win"))

    def options(self, source=None, prefix: str = "build.synthetic"):
        """The :class:`~straw3d.berries.synth_options.SynthOptions` these fields set, checked as
        synth-berries checks them (names and ranges are checked when the file is read; a mix
        with no positive weight, or options with version 1, here: before the build makes a berry)."""
        from straw3d.berries.synth_options import synth_options
        from straw3d.errors import InputError

        opts = synth_options(self.ripeness, self.shapes, self.achene_contrast, self.skin, self.roughness,
                             self.specular, self.look, prefix=prefix, source=source)
        if self.version == 1 and not opts.is_default():
            raise InputError(source, f"{sorted(opts.record())} need version: 2 (version 1 has no options)",
                             field=f"{prefix}.version")
        return opts


def check(name: str, value, source=None, field: str | None = None) -> None:
    """Raise the InputError :class:`SyntheticConfig`'s declaration of ``name`` gives for ``value``
    (named ``field``, default ``name``); nothing when it is allowed."""
    check_value(SyntheticConfig, name, value, source, field or name)
