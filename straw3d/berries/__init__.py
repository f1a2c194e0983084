"""Berry assets (docs/berry_asset.md): ``berries/<id>/`` with a mesh in the berry frame and berry.yaml.

asset.py (load, write, hash), import_mesh.py (a textured scan -> an asset), synth.py (procedural
berries), frame.py (centre of mass, frame, units), keypoints.py (top, tip, surface queries),
calyx.py (calyx from the texture), mesh_io.py (scan reading, OBJ writing), preview.py (a PNG).
"""
