"""Hashes of a berry's inputs: the key an incremental build compares to decide what to redo.

A berry's render output is up to date when the hash of (its asset's files, the render settings
that change pixels or annotations, the dataset seed, the code version) equals the one recorded
when its shards were written. Everything is sha256 over a canonical byte stream, never ``hash()``.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
from pathlib import Path

import straw3d
from straw3d.berries.asset import BerryAsset, compute_content_hash

# Settings that change how fast a render runs but not a byte of what it writes.
RENDER_KEYS_WITHOUT_EFFECT = ("threads", "worker_timeout_s")

# The code (folders, and single files) that decides what a berry's samples contain. A change here
# re-renders every berry. At least every module the render job reaches by import (the job function,
# the Blender worker it starts, and all they import: seeds, the config reader, the job schema ...);
# tests/test_pipeline_fingerprint.py walks those imports and names any module missing here.
_CODE_DIRS = ("straw3d/render", "straw3d/geometry", "straw3d/dataset", "straw3d/berries", "blender_scripts",
              "straw3d/blender_jobs.py", "straw3d/seeds.py", "straw3d/config_file.py", "straw3d/camera_settings.py",
              "straw3d/processes.py",
              "straw3d/atomic.py", "straw3d/errors.py", "straw3d/__init__.py",
              "straw3d/pipeline/jobs.py", "straw3d/pipeline/job_main.py")
_PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")


def sha256_json(obj) -> str:
    return "sha256:" + hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def render_settings(render_dict: dict) -> dict:
    return {k: v for k, v in render_dict.items() if k not in RENDER_KEYS_WITHOUT_EFFECT}


def code_files() -> list[str]:
    """The source files :func:`code_version` hashes (paths in the checkout), in hashing order."""
    root = straw3d.REPO_ROOT
    return [p.relative_to(root).as_posix() for d in _CODE_DIRS
            for p in ([root / d] if d.endswith(".py") else sorted((root / d).rglob("*.py")))]


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """straw3d's version, bpy's version and a hash of the source that shapes the samples."""
    h = hashlib.sha256()
    for rel in code_files():
        h.update(rel.encode() + b"\x00")
        h.update(hashlib.sha256((straw3d.REPO_ROOT / rel).read_bytes()).digest())
    try:
        bpy_version = importlib.metadata.version("bpy")
    except importlib.metadata.PackageNotFoundError:
        bpy_version = "absent"
    return f"straw3d-{straw3d.__version__}+bpy-{bpy_version}+src-{h.hexdigest()[:16]}"


def render_input_hash(asset: BerryAsset, render_dict: dict, seed: int, code: str | None = None,
                      view_indices: list[int] | None = None) -> str:
    """The key of one berry's rendered shards. The asset hash is recomputed from its files.
    ``view_indices`` (a subset of the planned views) enters only when given, so the key of a
    whole berry is the one it always was."""
    return sha256_json({
        "asset": compute_content_hash(asset),
        "render": render_settings(render_dict),
        "seed": int(seed),
        "code": code or code_version(),
        **({"views": [int(i) for i in view_indices]} if view_indices is not None else {}),
    })


def photo_files(photos_dir) -> list[Path]:
    """The photos of one berry, and any manual masks beside them (they change the reconstruction)."""
    root = Path(photos_dir)
    return sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in _PHOTO_SUFFIXES
                  and not any(part.startswith(".") for part in p.relative_to(root).parts))


def photos_hash(photos_dir, options: dict | None = None) -> str:
    """The key of a reconstruction: every photo's bytes and name, and the add_berry options."""
    root = Path(photos_dir)
    h = hashlib.sha256()
    for p in photo_files(root):
        h.update(p.relative_to(root).as_posix().encode() + b"\x00")
        with open(p, "rb") as f:
            h.update(hashlib.file_digest(f, "sha256").digest())
    h.update(json.dumps(options or {}, sort_keys=True).encode())
    return "sha256:" + h.hexdigest()
