"""What a config or a command may set the physical camera to (``straw3d.geometry.camera.Rig``).

The geometry layer imports no config code, so ``Rig`` cannot declare its own checks; they are
declared here once, for the two settings that hold a ``Rig``: ``render.camera`` (the rig the crops
are cut from) and ``straw3d capture``'s camera (``photogrammetry.options.CaptureOptions``).
"""

from __future__ import annotations

from straw3d.config_file import rng

RIG_CHECKS = dict(
    focal_mm=rng(1.0, 2000.0, help="lens focal length, mm"),
    sensor_width_mm=rng(1.0, 100.0, help="sensor width, mm (Four Thirds: 17.3; a phone's main camera: about 6)"),
    width_px=rng(16, 100000, integer=True, help="image width, px"),
    height_px=rng(16, 100000, integer=True, help="image height, px"),
    distance_m=rng(0.02, 10.0, help="camera distance to the fruit, metres"),
)
