"""The per-berry jobs, as run inside a fresh job process (``straw3d.pipeline.job_main``).

Arguments and return values are JSON data, so that the same job runs unchanged in a local
worker process or in a Ray task on another machine. Heavy imports happen here, in the worker,
never in the build's driver process.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path


def render_berry_job(berry_dir: str, render: dict, seed: int, staging: str, log_path: str | None = None,
                     threads: int = 0, view_indices: list[int] | None = None) -> dict:
    """Render one berry (only ``view_indices`` of its planned views, when given) and write its
    shards into ``staging`` (the driver moves them into place)."""
    from straw3d.berries.asset import load_berry
    from straw3d.dataset.writer import write_berry_shards
    from straw3d.pipeline.job_main import report_progress
    from straw3d.render.config import RenderConfig
    from straw3d.render.views import render_berry

    cfg = RenderConfig.from_dict(render)
    if threads and not cfg.threads:
        cfg.threads = int(threads)  # not part of the input hash: it changes speed, not pixels
    asset = load_berry(berry_dir)
    info: dict = {}
    samples = render_berry(asset, cfg, int(seed), device=cfg.device, view_indices=view_indices, log_path=log_path,
                           info=info, progress=report_progress)
    infos = write_berry_shards(samples, Path(staging), asset.id)
    return {
        "berry_id": asset.id,
        "n_samples": len(samples),
        "shard_infos": [i.to_dict() for i in infos],
        "render_s": float(info.get("total_s", 0.0)),
        "device": (info.get("device") or {}).get("device"),
        "peak_rss_mb": info.get("peak_rss_mb"),
    }


def reconstruct_berry_job(photos_dir: str, berry_id: str, berries_dir: str, options: dict | None = None,
                          overwrite: bool = False) -> dict:
    """Photos -> berry asset in ``berries_dir/<berry_id>`` (add_berry builds it in a temporary
    folder and renames it, so a killed job leaves no half-made asset). ``options``: the fields of
    photogrammetry.photos_to_berry.AddBerryOptions (``sfm`` as a mapping of SfmOptions fields), read and
    checked by straw3d.config_file.load."""
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry
    from straw3d.berries.asset import load_berry
    from straw3d.config_file import load

    # Read as the config is: an unknown or bad option names build.reconstruct.<key>.
    opt = load(AddBerryOptions, dict(options or {}), None, "build.reconstruct")
    opt = dataclasses.replace(opt, overwrite=bool(overwrite or opt.overwrite))
    qa = add_berry(Path(photos_dir), berry_id, Path(berries_dir), opt)
    asset = load_berry(Path(berries_dir) / berry_id)
    return {"berry_id": asset.id, "root": str(asset.root), "content_hash": asset.content_hash,
            "qa_keys": sorted(qa) if isinstance(qa, dict) else []}
