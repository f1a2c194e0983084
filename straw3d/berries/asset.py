"""The berry asset: ``berries/<id>/`` with a canonical mesh and ``berry.yaml`` (docs/berry_asset.md).

Every later stage reads berries through :func:`load_berry`, so the checks live here once.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from straw3d import atomic
from straw3d.config_file import reject_unknown
from straw3d.errors import InputError

BERRY_ID_RE = re.compile(r"^[a-z0-9_-]+$")
BERRY_YAML = "berry.yaml"
MESH_SUFFIXES = (".obj", ".ply", ".glb")
RIPENESS = ("ripe", "unripe", "unknown")
SCHEMA_VERSION = 1


def validate_id(berry_id: str, source=None) -> str:
    """An id is a folder name, never a path: ``[a-z0-9_-]+``."""
    if not isinstance(berry_id, str) or not BERRY_ID_RE.match(berry_id):
        raise InputError(
            source, f"berry id {berry_id!r} is not valid: use lower-case letters, digits, '_' and '-'",
            field="id",
        )
    return berry_id


# berry.yaml's records, by the tool that writes them (BerryAsset.extra): import-mesh, synth-berries,
# every asset's mesh statistics, add-berry.
RECORDS = ("import", "synth", "stats", "photogrammetry")


@dataclass
class BerryAsset:
    """A loaded ``berry.yaml`` plus the folder it lives in. Coordinates: the berry frame, metres."""

    root: Path
    id: str
    mesh: str
    keypoints_3d: dict[str, np.ndarray]
    units: str = "m"
    calyx_faces: str | None = None
    cultivar: str = "unknown"
    ripeness: str = "unknown"
    source: str = ""
    licence: str = ""
    attribution: str = ""
    content_hash: str = ""
    extra: dict = field(default_factory=dict)
    texture_lowres: str | None = None  # a small copy of the texture for fast renders (optional)
    # Optional surface hints for the renderer (procedural berries): a tangent-space normal map
    # (achene pits) and subsurface scattering. None: the scanned texture alone, as always.
    material: dict | None = None

    @property
    def mesh_path(self) -> Path:
        return self.root / self.mesh

    @property
    def yaml_path(self) -> Path:
        return self.root / BERRY_YAML

    @property
    def top(self) -> np.ndarray:
        return self.keypoints_3d["top"]

    @property
    def tip(self) -> np.ndarray:
        return self.keypoints_3d["tip"]

    def calyx_face_indices(self) -> np.ndarray:
        """Indices (into the mesh's faces, in file order) of the faces to mask as calyx."""
        if not self.calyx_faces:
            return np.zeros(0, dtype=np.int64)
        return np.load(self.root / self.calyx_faces).astype(np.int64)

    def files(self) -> list[Path]:
        """Every file the asset consists of (mesh, its material and textures, calyx labels)."""
        out = [self.yaml_path, self.mesh_path]
        if self.calyx_faces:
            out.append(self.root / self.calyx_faces)
        if self.texture_lowres:
            out.append(self.root / self.texture_lowres)
        if self.material and self.material.get("normal_map"):
            out.append(self.root / self.material["normal_map"])
        if self.mesh_path.suffix == ".obj":
            out += obj_side_files(self.mesh_path)
        return sorted(set(out))

    def to_yaml_dict(self) -> dict:
        d = {
            "schema_version": SCHEMA_VERSION,
            "id": self.id,
            "units": self.units,
            "mesh": self.mesh,
            "keypoints_3d": {k: [float(x) for x in v] for k, v in self.keypoints_3d.items()},
            "calyx_faces": self.calyx_faces,
            "texture_lowres": self.texture_lowres,
            "cultivar": self.cultivar,
            "ripeness": self.ripeness,
            "source": self.source,
            "licence": self.licence,
            "attribution": self.attribution,
        }
        if self.material:  # only when set, so older assets keep their content hash
            d["material"] = self.material
        d.update(self.extra)
        d["content_hash"] = self.content_hash
        return d


def obj_side_files(mesh_path: Path) -> list[Path]:
    """The .mtl files an OBJ names and the texture maps those name, that exist."""
    out = []
    root = mesh_path.parent
    for line in mesh_path.read_text(errors="replace").splitlines():
        if line.startswith("mtllib "):
            mtl = root / line.split(maxsplit=1)[1].strip()
            if mtl.exists():
                out.append(mtl)
                for mline in mtl.read_text(errors="replace").splitlines():
                    parts = mline.strip().split()
                    if parts and parts[0].startswith("map_") and len(parts) > 1:
                        tex = root / parts[-1]
                        if tex.exists():
                            out.append(tex)
    return out


def compute_content_hash(asset: BerryAsset) -> str:
    """sha256 over the asset's files (berry.yaml without its own hash) in a fixed order."""
    h = hashlib.sha256()
    meta = asset.to_yaml_dict()
    meta.pop("content_hash", None)
    h.update(yaml.safe_dump(meta, sort_keys=True).encode())
    for p in asset.files():
        if p.name == BERRY_YAML:
            continue
        h.update(p.relative_to(asset.root).as_posix().encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return "sha256:" + h.hexdigest()


def _keypoint(raw, name: str, path: Path) -> np.ndarray:
    try:
        v = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(path, f"expected [x, y, z] in metres, got {raw!r}", field=f"keypoints_3d.{name}")
    return v


MATERIAL_KEYS = {"normal_map", "normal_strength", "subsurface_weight", "subsurface_radius", "subsurface_scale_m",
                 "roughness", "specular"}


def _material(raw, root: Path, path: Path) -> dict | None:
    """The optional ``material`` section: normal map file, its strength, subsurface scattering,
    the skin's own roughness and specular level (synth-berries --roughness/--specular)."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - MATERIAL_KEYS:
        raise InputError(path, f"expected a mapping with keys among {sorted(MATERIAL_KEYS)}, got {raw!r}",
                         field="material")
    nm = raw.get("normal_map")
    if nm is not None and ("/" in str(nm) or not (root / str(nm)).is_file()):
        raise InputError(root / str(nm), "normal map named in berry.yaml is missing", field="material.normal_map")
    for key, lo, hi in (("normal_strength", 0.0, 10.0), ("subsurface_weight", 0.0, 1.0),
                        ("subsurface_scale_m", 0.0, 0.1), ("roughness", 0.0, 1.0), ("specular", 0.0, 1.0)):
        v = raw.get(key)
        if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi):
            raise InputError(path, f"expected a number in [{lo}, {hi}], got {v!r}", field=f"material.{key}")
    rad = raw.get("subsurface_radius")
    if rad is not None and not (isinstance(rad, list) and len(rad) == 3 and all(isinstance(x, (int, float)) and x >= 0
                                                                               for x in rad)):
        raise InputError(path, f"expected [r, g, b] >= 0, got {rad!r}", field="material.subsurface_radius")
    return dict(raw)


def load_berry(berry_dir, verify_hash: bool = True) -> BerryAsset:
    """Read and check ``berry_dir/berry.yaml``. Raises :class:`InputError` naming file and field."""
    root = Path(berry_dir)
    path = root / BERRY_YAML
    if not path.is_file():
        raise InputError(root, f"no {BERRY_YAML} here: is this a berry asset folder (berries/<id>/)?")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(path, f"not valid YAML: {e}") from None
    if not isinstance(d, dict):
        raise InputError(path, "expected a mapping of fields")
    for key in ("id", "mesh", "keypoints_3d"):
        if key not in d:
            raise InputError(path, "missing", field=key)
    validate_id(d["id"], path)
    if d.get("units", "m") != "m":
        raise InputError(path, f"units must be 'm' (metres), got {d.get('units')!r}", field="units")
    mesh = str(d["mesh"])
    if Path(mesh).suffix.lower() not in MESH_SUFFIXES or "/" in mesh or "\\" in mesh:
        raise InputError(path, f"expected a file name ending in {', '.join(MESH_SUFFIXES)}, got {mesh!r}", field="mesh")
    if not (root / mesh).is_file():
        raise InputError(root / mesh, "mesh file named in berry.yaml is missing", field="mesh")
    kp = d["keypoints_3d"]
    if not isinstance(kp, dict) or set(kp) != {"top", "tip"}:
        raise InputError(path, "expected {top: [x, y, z], tip: [x, y, z]}", field="keypoints_3d")
    keypoints = {k: _keypoint(kp[k], k, path) for k in ("top", "tip")}
    ripeness = d.get("ripeness", "unknown")
    if ripeness not in RIPENESS:
        raise InputError(path, f"expected one of {RIPENESS}, got {ripeness!r}", field="ripeness")
    calyx = d.get("calyx_faces")
    if calyx and not (root / calyx).is_file():
        raise InputError(root / str(calyx), "calyx face list named in berry.yaml is missing", field="calyx_faces")
    lowres = d.get("texture_lowres")
    if lowres and ("/" in str(lowres) or not (root / str(lowres)).is_file()):
        raise InputError(root / str(lowres), "low-resolution texture named in berry.yaml is missing",
                         field="texture_lowres")
    material = _material(d.get("material"), root, path)
    known = {"schema_version", "id", "units", "mesh", "keypoints_3d", "calyx_faces", "texture_lowres", "cultivar",
             "ripeness", "source", "licence", "attribution", "content_hash", "material"}
    # The records a tool writes (docs/berry_asset.md) are kept as they are; any other key is a
    # misspelling or another tool's, refused by name as every Straw3D file refuses one.
    reject_unknown(d, known | set(RECORDS), path, kind="field")
    asset = BerryAsset(
        root=root, id=d["id"], mesh=mesh, keypoints_3d=keypoints, units="m", calyx_faces=calyx,
        cultivar=str(d.get("cultivar", "unknown")), ripeness=ripeness, source=str(d.get("source", "")),
        licence=str(d.get("licence", "")), attribution=str(d.get("attribution", "")),
        content_hash=str(d.get("content_hash", "")), extra={k: v for k, v in d.items() if k not in known},
        texture_lowres=str(lowres) if lowres else None, material=material,
    )
    if verify_hash and asset.content_hash:
        actual = compute_content_hash(asset)
        if actual != asset.content_hash:
            raise InputError(path, f"content hash mismatch (files changed since the asset was written): "
                             f"recorded {asset.content_hash}, actual {actual}", field="content_hash")
    return asset


def write_berry_yaml(asset: BerryAsset) -> BerryAsset:
    """Fill in ``content_hash`` and write ``berry.yaml`` atomically; returns the asset."""
    validate_id(asset.id, asset.root)
    asset.content_hash = compute_content_hash(asset)
    atomic.write_text(asset.yaml_path, yaml.safe_dump(asset.to_yaml_dict(), sort_keys=False))
    return asset


def find_berries(root) -> list[Path]:
    """Berry folders (those with a berry.yaml) directly under ``root``, sorted by name."""
    root = Path(root)
    if (root / BERRY_YAML).is_file():
        return [root]
    return sorted(p for p in root.iterdir() if (p / BERRY_YAML).is_file()) if root.is_dir() else []
