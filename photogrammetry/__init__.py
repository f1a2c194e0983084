"""Photos of a berry -> a berry asset (docs/photogrammetry.md); and a virtual turntable capture."""

from straw3d import public_api

__all__ = public_api(globals(), {
    "add_berry": "photogrammetry.photos_to_berry",  # photos -> berries/<id>/ (reconstruct, scale, assemble)
    "AddBerryOptions": "photogrammetry.options",
    "SfmOptions": "photogrammetry.sfm",
    "capture": "photogrammetry.rig_capture",  # a mesh -> photos with exact ground truth (Blender)
})
