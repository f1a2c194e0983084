"""Pure-numpy geometry: rotations and angles, cameras and projections, contours.

Nothing here imports Blender; every convention is the one written in docs/conventions.md.
"""
