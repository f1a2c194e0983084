"""Straw3D: multi-view photos of strawberries -> a labelled fruit-pose dataset, and its models.

Importing this package never imports ``bpy``: Blender runs in worker processes (see
``docs/conventions.md``, "Processes").
"""

__version__ = "0.1.0"
