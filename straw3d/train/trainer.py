"""Train one model on one fold: checkpoints every epoch, exact resume, a run record.

A run folder holds ``run.json`` (kind, preset, config, seed, fold and its berries, the dataset's
manifest hash, the initial weights, versions, per-epoch losses), ``checkpoint.pt`` (model +
optimiser + epoch, written atomically after every epoch) and ``model.pt`` (final weights).
All randomness is drawn per epoch from the run seed (``straw3d.seeds.derive_seed``): the weight
initialisation, the batch order and the key point jitter, so a resumed run continues exactly as
an uninterrupted one would.
"""

from __future__ import annotations

import dataclasses

import json
import logging
import platform
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from straw3d import __version__, atomic
from straw3d.dataset import splits as splits_mod
from straw3d.dataset.torch_data import SampleTensors, ShardStream, collate, manifest_hash
from straw3d.errors import InputError
from straw3d.seeds import derive_seed
from straw3d.train import augment
from straw3d.train.heatmaps import HeatmapTargets
from straw3d.train.hourglass import StackedHourglass, heatmap_loss, visibility_loss
from straw3d.train.presets import KINDS, model_config, run_config
from straw3d.train.vgg import DirectionRegressor, ThetaRegressor, load_imagenet_features

log = logging.getLogger(__name__)
RUN_VERSION = 1
_EXTENDABLE = ("epochs", "max_train_s")
def build_model(kind: str, cfg) -> torch.nn.Module:
    """The untrained model of ``kind`` for its typed config (presets.model_config / run_config)."""
    if kind == "keypoints":
        return StackedHourglass(cfg.n_stacks, cfg.channels, cfg.depth,
                                visibility_head=cfg.visibility_weight > 0,
                                detach_visibility=cfg.visibility_detach)
    if kind == "theta":
        return ThetaRegressor(cfg.width, cfg.hidden, cfg.grid)
    if kind == "baseline":
        return DirectionRegressor(cfg.width, cfg.hidden, cfg.grid)
    raise InputError(None, f"unknown model kind {kind!r}; expected one of {KINDS}", field="kind")


def _make_data(kind, cfg, data_dir, fold_info, seed):
    # Only the key point detector learns from heatmaps; the regressors take key points as they are.
    targets = HeatmapTargets(cfg.heatmap_size, cfg.sigma) if kind == "keypoints" else None
    berries, keys = fold_info["train_berries"], fold_info.get("train_keys")  # keys: a split by image
    if cfg.in_memory:
        return SampleTensors(data_dir, berries, cfg.input_size, progress=True, keys=keys, transform=targets)
    return ShardStream(data_dir, berries, cfg.input_size, seed=seed, shuffle=True, buffer=cfg.shuffle_buffer,
                       keys=keys, transform=targets)


def _loader(ds, cfg, seed, epoch):
    if isinstance(ds, ShardStream):
        ds.set_epoch(epoch)
        return DataLoader(ds, batch_size=cfg.batch_size, num_workers=cfg.workers, collate_fn=collate)
    g = torch.Generator().manual_seed(derive_seed(seed, "batches", epoch))
    return DataLoader(ds, batch_size=cfg.batch_size, shuffle=True, generator=g, collate_fn=collate,
                      num_workers=cfg.workers, drop_last=len(ds) > cfg.batch_size)


def _optimizer(model, cfg):
    if cfg.optimizer == "rmsprop":
        return torch.optim.RMSprop(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adam":
        return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    raise InputError(None, f"unknown optimizer {cfg.optimizer!r} (adam, rmsprop)", field="optimizer")


def resolve_device(device: str = "auto") -> torch.device:
    """``auto``: the GPU when torch sees one, else the CPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise InputError(None, "cuda asked for, but torch sees no GPU (use --device cpu or auto)", field="--device")
    return torch.device(device)


def describe_device(dev: torch.device) -> str:
    if dev.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(dev)}"
    return f"cpu: {torch.get_num_threads()} torch threads"


def _to(batch, dev):
    return {k: (v.to(dev, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}


def regressor_keypoints(batch, jitter_px: float, gen: torch.Generator | None) -> torch.Tensor:
    """(B, 4) key point input of the theta regressor, divided by the image size.

    Training uses ground-truth key points plus seeded Gaussian jitter of ``jitter_px`` pixels, so
    the regressor does not rely on exact points it will not get from the detector at test time
    (the paper does not say which it trained on).
    """
    kp = batch["keypoints"].reshape(-1, 4).clone()
    if jitter_px > 0 and gen is not None:
        # Drawn on the CPU generator so the jitter is the same on any device.
        kp += (torch.randn(kp.shape, generator=gen) * jitter_px).to(kp.device)
    return kp / batch["image_size"].view(-1, 1)


def step_loss(kind, model, batch, cfg, gen):
    if kind == "keypoints":
        present = batch.get("present")  # 0: a photo's key point left unlabelled, out of the loss
        if not cfg.visibility_weight:
            return heatmap_loss(model(batch["image"]), batch["heatmaps"], present)
        stacks, vis = model.forward_with_visibility(batch["image"])
        return (heatmap_loss(stacks, batch["heatmaps"], present)
                + cfg.visibility_weight * visibility_loss(vis, batch["visible"], present))
    # The paper's targets are folded (docs/conventions.md, "Folded theta"): a calyx-side view
    # (theta < 0) teaches |theta| and the direction mirrored onto the tip side (V_z <= 0), what the
    # metrics score (train/metrics.py); the identity on views with theta >= 0.
    if kind == "theta":
        theta = torch.deg2rad(batch["angles"][:, 1]).abs()
        pred = model(batch["image"], regressor_keypoints(batch, cfg.keypoint_jitter_px, gen))
        return torch.nn.functional.mse_loss(pred, theta)
    d = batch["direction"]
    return torch.nn.functional.mse_loss(model(batch["image"]), torch.cat([d[:, :2], -d[:, 2:].abs()], dim=1))


def _versions():
    return {"straw3d": __version__, "torch": torch.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def _fold_info(data_dir, fold, splits_file=None):
    """The fold as recorded in run.json: k, seed and hash of the splits, train and test berries
    (and views, for a split by image; the fold it validates, for validation splits)."""
    path = Path(splits_file) if splits_file else Path(data_dir) / "splits.json"
    if splits_file is None and not path.exists():
        n, k = len(splits_mod.dataset_berries(data_dir)), splits_mod.DEFAULT_FOLDS
        if n < k:
            raise InputError(path, f"missing, and the dataset's {n} berries cannot fill the default {k} folds: "
                                   f"run `straw3d splits {data_dir} --folds {max(2, n)}` (or fewer) first")
        log.info("no %s: writing the default %d-fold berry-grouped splits (seed 0)", path, k)
        splits_mod.write_splits(data_dir, k, seed=0)
    splits = splits_mod.load_splits(data_dir, path)
    info = {"fold": int(fold), "k": splits["k"], "split_seed": splits["seed"],
            "splits_sha256": splits_mod.splits_hash(splits), **splits_mod.fold_members(splits, fold)}
    # Recorded only when not the default, so run.json files of berry splits keep their layout.
    if splits.get("grouped_by", "berry") != "berry":
        info["grouped_by"] = splits["grouped_by"]
    if "validation_of" in splits:
        info["validation_of"] = splits["validation_of"]
    return info


def _check_ground_truth(kind: str, data_dir) -> None:
    """theta and baseline learn from the 3D pose; an imported photo set has none (key points only)."""
    from straw3d.dataset.manifest import is_keypoints_only_dataset, load_manifest

    if kind != "keypoints" and is_keypoints_only_dataset(load_manifest(data_dir)):
        raise InputError(data_dir, f"`train {kind}` needs the 3D pose (theta, V) and this dataset has key points only "
                                   "(imported photos): train `keypoints` on it, and the numerical method needs no "
                                   "3D labels (docs/real_images.md)", field="kind")


def train(kind: str, data_dir, fold: int, out_dir, preset: str = "paper", seed: int = 0,
          resume: bool = False, overrides: dict | None = None, imagenet_weights=None,
          progress: bool = True, device: str = "auto", splits_file=None) -> Path:
    """Train ``kind`` (keypoints | theta | baseline) on the training berries of ``fold``.

    Returns the run folder. ``resume`` continues from ``checkpoint.pt`` (the dataset's manifest
    hash and the config must match the recorded ones). ``imagenet_weights``: a local torchvision
    VGG16 state dict for the regressors; otherwise random initialisation, recorded as such.
    ``splits_file``: another splits file than ``DATASET/splits.json`` (e.g. validation splits).
    """
    from tqdm import tqdm

    data_dir, out = Path(data_dir), Path(out_dir)
    cfg = model_config(kind, preset, overrides)
    if imagenet_weights is not None:
        if kind == "keypoints":
            raise InputError(imagenet_weights, "ImageNet weights apply to theta/baseline (VGG16) only")
        cfg = dataclasses.replace(cfg, imagenet_weights=str(imagenet_weights))
    mhash = manifest_hash(data_dir)
    _check_ground_truth(kind, data_dir)
    fold_info = _fold_info(data_dir, fold, splits_file)
    run_path, ckpt_path = out / "run.json", out / "checkpoint.pt"

    torch.manual_seed(derive_seed(seed, "init", kind))
    model = build_model(kind, cfg)
    init = "random"
    if kind != "keypoints" and cfg.imagenet_weights:
        init = f"imagenet:{cfg.imagenet_weights} sha256:{load_imagenet_features(model.features, cfg.imagenet_weights)}"
    dev = resolve_device(device)
    model.to(dev)
    opt = _optimizer(model, cfg)

    start_epoch, history, elapsed = 0, [], 0.0
    if run_path.exists() or ckpt_path.exists():
        if not resume:
            raise InputError(out, "already holds a run; pass --resume to continue it or choose another --out")
        rec = json.loads(run_path.read_text())
        # epochs and the time limit may grow on resume (train longer); nothing else may change.
        same_cfg = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _EXTENDABLE}
        rec_cfg = {k: v for k, v in dataclasses.asdict(run_config(kind, rec.get("config", {}), run_path)).items()
                   if k not in _EXTENDABLE}
        for field, ours, theirs in (("kind", kind, rec.get("kind")), ("dataset_manifest_sha256", mhash, rec.get("dataset_manifest_sha256")),
                                    ("config", same_cfg, rec_cfg), ("seed", seed, rec.get("seed")),
                                    ("fold", fold_info, rec.get("fold"))):
            if theirs != ours:
                raise InputError(run_path, f"recorded {field} differs from this invocation; cannot resume", field=field)
        init = rec["init_weights"]
        if ckpt_path.exists():
            ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
            model.load_state_dict(ck["model"])
            model.to(dev)
            opt.load_state_dict(ck["optimizer"])
            start_epoch, history, elapsed = int(ck["epoch"]) + 1, rec.get("history", []), float(rec.get("train_s", 0))
    out.mkdir(parents=True, exist_ok=True)

    record = {"version": RUN_VERSION, "kind": kind, "preset": preset, "config": dataclasses.asdict(cfg), "seed": int(seed),
              "fold": fold_info, "dataset": str(data_dir.resolve()), "dataset_manifest_sha256": mhash,
              "init_weights": init, "augmentation": augment.describe(cfg), "versions": _versions(),
              "device": describe_device(dev),
              "history": history, "train_s": elapsed, "status": "training"}
    if start_epoch >= cfg.epochs:
        log.info("%s: already trained for %d epochs", out, start_epoch)
        record.update(status=rec.get("status", "done"), epochs_done=start_epoch)
        atomic.write_json(run_path, record)
        if not (out / "model.pt").exists():
            with atomic.atomic_path(out / "model.pt") as tmp:
                torch.save(model.state_dict(), tmp)
        return out
    atomic.write_json(run_path, record)

    ds = _make_data(kind, cfg, data_dir, fold_info, seed)
    status = "done"
    bar = tqdm(range(start_epoch, cfg.epochs), desc=f"train {kind}", unit="epoch", disable=not progress,
               initial=start_epoch, total=cfg.epochs)
    use_aug = augment.enabled(cfg)
    # only the key point detector's heatmaps follow the augmentation (regressors need no heatmap targets)
    heatmaps = {"heatmap_size": cfg.heatmap_size, "sigma": cfg.sigma} if kind == "keypoints" else {}
    for epoch in bar:
        t0 = time.perf_counter()
        model.train()
        gen = torch.Generator().manual_seed(derive_seed(seed, "jitter", epoch))
        aug_gen = torch.Generator().manual_seed(derive_seed(seed, "augment", epoch))
        losses = []
        for batch in _loader(ds, cfg, seed, epoch):
            batch = _to(batch, dev)
            if use_aug:
                batch = augment.augment_batch(batch, cfg, aug_gen, **heatmaps)
            loss = step_loss(kind, model, batch, cfg, gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        if not losses:
            raise InputError(data_dir, f"fold {fold}: no training samples")
        elapsed += time.perf_counter() - t0
        history.append({"epoch": epoch, "loss": float(np.mean(losses)), "elapsed_s": round(elapsed, 2)})
        bar.set_postfix(loss=f"{history[-1]['loss']:.4g}")
        with atomic.atomic_path(ckpt_path) as tmp:
            torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch}, tmp)
        record.update(history=history, train_s=round(elapsed, 2))
        atomic.write_json(run_path, record)
        # Stop before an epoch that would end past the limit (judged by the mean epoch so far),
        # so a run with a limit finishes within it rather than one epoch after.
        mean_epoch = elapsed / len(history)
        if cfg.max_train_s and elapsed + mean_epoch > cfg.max_train_s and epoch + 1 < cfg.epochs:
            status = f"stopped at the time limit ({cfg.max_train_s} s) after {epoch + 1} epochs"
            log.warning("%s: %s", out, status)
            break
    with atomic.atomic_path(out / "model.pt") as tmp:
        torch.save(model.state_dict(), tmp)
    record.update(status=status, epochs_done=len(history))
    atomic.write_json(run_path, record)
    return out
