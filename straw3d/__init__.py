"""Straw3D: multi-view photos of strawberries -> a labelled fruit-pose dataset, and its models.

Importing this package never imports ``bpy``: Blender runs in worker processes (see
``docs/conventions.md``, "Processes").
"""

from pathlib import Path

__version__ = "0.1.0"
# The checkout (an editable install): where blender_scripts/, configs/ and samples/ live, and
# where worker processes start so that ``python -m blender_scripts...`` resolves.
REPO_ROOT = Path(__file__).resolve().parents[1]
