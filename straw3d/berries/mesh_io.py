"""Reading textured scans (.obj/.ply/.glb via trimesh) and writing the asset's OBJ + MTL.

Face order matters: ``calyx_faces.npy`` indexes the written mesh's faces as
``trimesh.load(path, process=False)`` returns them, so the writer emits one ``vt`` per ``v`` (the
same index) and faces in the order given; loading it back reproduces the arrays exactly.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from straw3d.errors import InputError

SCAN_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")


@dataclass
class Scan:
    """A textured triangle mesh: vertices (N, 3), faces (F, 3), uv (N, 2) per vertex, texture."""

    path: Path
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    image: object  # PIL.Image
    texture_file: Path | None  # the original texture file, when it is a file we can copy


def _texture_image(material):
    for attr in ("image", "baseColorTexture"):
        img = getattr(material, attr, None)
        if img is not None:
            return img
    return None


def _obj_texture_file(path: Path) -> Path | None:
    """The single diffuse map an OBJ's material library names, when there is exactly one."""
    maps = []
    for line in path.read_text(errors="replace").splitlines():
        if line.startswith("mtllib "):
            mtl = path.parent / line.split(maxsplit=1)[1].strip()
            if mtl.is_file():
                for mline in mtl.read_text(errors="replace").splitlines():
                    parts = mline.strip().split()
                    if parts and parts[0] == "map_Kd" and len(parts) > 1:
                        maps.append(mtl.parent / parts[-1])
    maps = [m for m in dict.fromkeys(maps) if m.is_file()]
    return maps[0] if len(maps) == 1 else None


def _ply_texture_file(path: Path) -> Path | None:
    """The ``comment TextureFile <name>`` of a PLY header (the convention of MeshLab and others)."""
    with open(path, "rb") as f:
        header = f.read(65536).split(b"end_header", 1)[0].decode("latin-1")
    for line in header.splitlines():
        parts = line.split(maxsplit=2)
        if len(parts) == 3 and parts[0] == "comment" and parts[1] == "TextureFile":
            return path.parent / parts[2].strip()
    return None


def load_scan(path) -> Scan:
    """Load a textured scan, keeping its face order. Raises InputError naming the file."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "mesh file not found")
    if path.suffix.lower() not in SCAN_SUFFIXES:
        raise InputError(path, f"unsupported mesh format {path.suffix!r}: use one of {', '.join(SCAN_SUFFIXES)}")
    try:
        # Not maintain_order: for OBJ it keeps one uv per position and scrambles seams.
        loaded = trimesh.load(path, process=False)
    except Exception as e:  # trimesh raises many types for a corrupt file
        raise InputError(path, f"cannot read mesh: {type(e).__name__}: {e}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise InputError(path, "file contains no triangle mesh")
        # Several textured parts are packed into one atlas by trimesh; a single part keeps its own.
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(path, "file contains no triangle faces")
    visual = loaded.visual
    uv = getattr(visual, "uv", None)
    if uv is None or len(uv) != len(loaded.vertices):
        raise InputError(path, "mesh has no texture coordinates (UVs): a textured scan is needed so that "
                         "the renderer can colour it and the calyx can be found")
    image = _texture_image(getattr(visual, "material", None))
    suffix = path.suffix.lower()
    texture_file = None
    if suffix == ".obj":
        texture_file = _obj_texture_file(path)
    elif suffix == ".ply":
        texture_file = _ply_texture_file(path)
        if texture_file is None or not texture_file.is_file():
            image = None  # trimesh substitutes a 2x2 grey placeholder for a PLY without a texture
    if image is None:
        raise InputError(path, "mesh has no texture image (check the .mtl's map_Kd, or the PLY's "
                         "'comment TextureFile', and that the image file is beside it)")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.all(np.isfinite(vertices)):
        raise InputError(path, "mesh has non-finite vertex coordinates")
    return Scan(path=path, vertices=vertices, faces=np.asarray(loaded.faces, dtype=np.int64),
                uv=np.asarray(uv, dtype=np.float64), image=image, texture_file=texture_file)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, shared across seam duplicates so shading has no seams."""
    from straw3d.berries.frame import merge_positions

    merged, inv = merge_positions(vertices)
    f = inv[faces]
    tri = merged[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    n = np.zeros_like(merged)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return n[inv]


def write_obj(out_dir: Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray,
              texture_name: str, normals: np.ndarray | None = None, name: str = "mesh") -> Path:
    """Write ``name.obj`` + ``name.mtl`` (one material whose diffuse map is ``texture_name``)."""
    out_dir = Path(out_dir)
    mtl = out_dir / f"{name}.mtl"
    mtl.write_text("# Straw3D berry asset material\nnewmtl berry\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\n"
                   f"Ns 10\nillum 1\nmap_Kd {texture_name}\n")
    lines = ["# Straw3D berry asset: berry frame, metres (docs/berry_asset.md)", f"mtllib {name}.mtl", "o berry"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in vertices]
    lines += [f"vt {u:.7f} {v:.7f}" for u, v in uv]
    if normals is not None:
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    lines.append("usemtl berry")
    f1 = np.asarray(faces) + 1
    if normals is not None:
        lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in f1]
    else:
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f1]
    path = out_dir / f"{name}.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_texture(out_dir: Path, scan: Scan, lowres_px: int = 1024) -> tuple[str, str | None]:
    """Write ``texture.<ext>`` (the original file's bytes when there is one, else lossless PNG)
    and, when the texture is larger than ``lowres_px``, a ``texture_<px>`` copy for fast renders.
    Returns (full name, low-res name or None)."""
    from PIL import Image

    out_dir = Path(out_dir)
    src = scan.texture_file
    ext = src.suffix.lower() if src is not None else ".png"
    if ext == ".jpeg":
        ext = ".jpg"
    if src is not None and ext in (".jpg", ".png"):
        name = f"texture{ext}"
        shutil.copyfile(src, out_dir / name)
    else:
        ext = ".png"
        name = "texture.png"
        scan.image.convert("RGB").save(out_dir / name)
    img = scan.image
    low = None
    if max(img.size) > lowres_px:
        low = f"texture_{lowres_px}{ext}"
        small = img.convert("RGB").resize((lowres_px, lowres_px), Image.Resampling.LANCZOS)
        small.save(out_dir / low, **({"quality": 92} if ext == ".jpg" else {}))
    return name, low
