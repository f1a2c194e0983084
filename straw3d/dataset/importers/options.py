"""import-annotations' settings, each declared once: type, default, range or choices, help.

The crop's size and margin are the render stage's too (``render.image_size``,
``render.crop_margin``: straw3d.render.config takes its declarations from here), so a real and a
rendered crop frame a berry alike and the two cannot disagree on what is allowed. ``ImportOptions``
holds the rest of what ``straw3d import-annotations`` takes as flags (built from these fields by
``straw3d.commands.options_cli``); the inputs themselves (files, format, key point labels,
folders) are the command's arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

from straw3d.config_file import check_value, flag, rng, text

FORMATS = ("coco", "labelme", "yolo")


def crop_size_setting():
    return rng(16, 4096, 256, integer=True, help="side of the square crops in pixels")


def crop_margin_setting():
    return rng(0.0, 1.0, 0.08, help="crop margin each side, fraction of the berry's extent")


@dataclass
class CropSettings:
    """How a berry's square crop is cut (render.image_size / render.crop_margin, --image-size / --margin)."""

    image_size: int = crop_size_setting()
    crop_margin: float = crop_margin_setting()


@dataclass
class ImportOptions:
    """import-annotations' flags that are settings of the import, not its inputs."""

    calyx_label: str = text("calyx", help="outlines with this label are cut out of their berry")
    skip_bad: bool = flag(False, help="leave out bad berries/photos (counted, with reasons, in the manifest) instead "
                                      "of stopping")
    overwrite: bool = flag(False, help="replace the dataset folder")
    licence: str = text("", help="the photos' licence, recorded per photo")
    attribution: str = text("", help="the photos' attribution, recorded per photo")
    note: str = text("", help="a note recorded in the manifest and shown in evaluation reports")


def check_crop(image_size, margin) -> None:
    """Refuse a crop size or margin outside the declarations, named by their flags."""
    check_value(CropSettings, "image_size", image_size, None, "--image-size")
    check_value(CropSettings, "crop_margin", margin, None, "--margin")
