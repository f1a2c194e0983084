"""PyTorch datasets over Straw3D shards (issue 3, "a PyTorch streaming dataset").

Shards are plain tar files (docs/dataset_format.md): PNG and JSON members only, decoded with
the dataset stage's reader (straw3d.dataset.shards) -- nothing is ever unpickled. Two datasets share one encoder:

* :class:`ShardStream` (``IterableDataset``): streams shards, split across DataLoader workers,
  with a seeded shuffle of the shard order and a seeded shuffle buffer; for datasets that do
  not fit in memory (the paper preset).
* :class:`SampleTensors` (map-style): decodes a small set once and keeps it in memory (the
  cpu-small preset and the tests).

Each item is a dict of tensors: ``image`` (3, S, S) float in [0, 1], ``keypoints`` (2, 2)
(u, v) of (top, tip) in pixels of the stored image (256 px), ``image_size`` (that size),
``visible`` (2,) (1 = seen in the image: status "visible"), ``present`` (2,) (1 = annotated; 0 for a
photo's key point left unlabelled, whose ``keypoints`` row is NaN), ``angles`` (phi, theta) degrees,
``direction`` (3,) unit V, and ``key`` (str).
Targets a model needs beyond these are made by a ``transform`` (item -> item) the training
stage passes in, e.g. the key point detector's heatmaps (straw3d.train.heatmaps.HeatmapTargets):
the loader knows the dataset format, not any one model. A key-points-only sample (a crop of an annotated photo, docs/real_images.md) has no
pose: its ``angles`` and ``direction`` are NaN -- never invented numbers -- and ``pose_known`` is
0 (1 for rendered samples); training a pose model on such a set is refused upstream.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from straw3d.berries.keypoints import KEYPOINT_NAMES
from straw3d.dataset.manifest import MANIFEST
from straw3d.dataset.sample import Sample, is_keypoints_only, keypoint_status
from straw3d.dataset.shards import iter_shard
from straw3d.errors import InputError
from straw3d.seeds import derive_seed

Transform = Callable[[dict], dict]  # an item's tensors -> the item with what a model needs added


# ---- dataset files --------------------------------------------------------------------------
def manifest_hash(dataset_dir) -> str:
    """sha256 of manifest.json: it lists every shard's sha256, so it pins the whole dataset."""
    path = Path(dataset_dir) / MANIFEST
    if not path.exists():
        raise InputError(path, f"no {MANIFEST}: is this a Straw3D dataset folder (`straw3d render`)?")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def shard_paths(dataset_dir, berry_ids: Iterable[str] | None = None) -> list[Path]:
    """The dataset's shards, optionally only those of ``berry_ids`` (shards are per berry)."""
    root = Path(dataset_dir) / "shards"
    paths = sorted(root.glob("*.tar"))
    if not paths:
        raise InputError(root, "no shards (*.tar) found")
    if berry_ids is None:
        return paths
    wanted = set(berry_ids)
    chosen = [p for p in paths if p.name.rsplit("-", 1)[0] in wanted]
    missing = wanted - {p.name.rsplit("-", 1)[0] for p in chosen}
    if missing:
        raise InputError(root, f"no shards for berries {sorted(missing)}")
    return chosen


def iter_samples(dataset_dir, berry_ids: Iterable[str] | None = None,
                 keys: Iterable[str] | None = None) -> Iterator[Sample]:
    """The samples of ``berry_ids`` (all berries if None), only those in ``keys`` when given
    (a split by image selects views, not berries)."""
    wanted = None if berry_ids is None else set(berry_ids)
    keys = None if keys is None else set(keys)
    for path in shard_paths(dataset_dir, wanted):
        for s in iter_shard(path):
            if (wanted is None or s.meta.get("berry_id") in wanted) and (keys is None or s.key in keys):
                yield s


# ---- one sample -> tensors ------------------------------------------------------------------
def sample_targets(sample: Sample, where="") -> dict:
    """Key points (2, 2) px, visibility (2,), (phi, theta) deg and V of a sample, checked."""
    meta = sample.meta
    src = where or sample.key
    pose = not is_keypoints_only(meta)
    try:
        # An absent key point of a photo crop ([null, null, 0]: not labelled) is NaN, never a
        # made-up position; ``present`` says which are there, for losses and metrics to mask.
        raw = [meta["keypoints"][n] for n in KEYPOINT_NAMES]
        present = np.array([kp[0] is not None for kp in raw], dtype=np.float32)
        kp = np.array([kp[:2] if kp[0] is not None else [np.nan, np.nan] for kp in raw], dtype=np.float32)
        # 1 = seen in the image: hidden by an occluder counts as hidden, whatever the self-occlusion flag.
        status = keypoint_status(meta)
        vis = np.array([status[n] == "visible" for n in KEYPOINT_NAMES], dtype=np.float32)
        if pose:
            angles = np.array([meta["angles_deg"]["phi"], meta["angles_deg"]["theta"]], dtype=np.float32)
            direction = np.asarray(meta["direction_cam"], dtype=np.float32).reshape(3)
        else:
            angles, direction = np.full(2, np.nan, np.float32), np.full(3, np.nan, np.float32)
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise InputError(src, f"annotation incomplete ({e!r}); see docs/dataset_format.md", field="json") from None
    return {"keypoints": kp, "visible": vis, "present": present, "angles": angles, "direction": direction,
            "pose_known": np.array(pose, np.float32)}


def encode_sample(sample: Sample, input_size: int, transform: Transform | None = None) -> dict:
    """Tensors for one sample, its image resized to ``input_size``; then ``transform(item)``."""
    import cv2

    rgb = sample.rgb
    size = rgb.shape[1]
    if rgb.shape[0] != size:
        raise InputError(sample.key, f"image is {rgb.shape[1]}x{rgb.shape[0]}, expected square", field="rgb.png")
    if size != input_size:
        rgb = cv2.resize(rgb, (input_size, input_size), interpolation=cv2.INTER_AREA)
    out = {k: torch.from_numpy(v) for k, v in sample_targets(sample).items()}
    out["image"] = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float().div_(255.0)
    out["image_size"] = torch.tensor(float(size))
    out["key"] = sample.key
    return transform(out) if transform is not None else out


# ---- datasets --------------------------------------------------------------------------------
class SampleTensors(Dataset):
    """All samples of ``berry_ids`` (only ``keys`` when given) decoded once, passed through
    ``transform`` and kept in memory."""

    def __init__(self, dataset_dir, berry_ids, input_size=256, progress: bool = False, keys=None,
                 transform: Transform | None = None):
        samples = iter_samples(dataset_dir, berry_ids, keys)
        if progress:
            from tqdm import tqdm

            samples = tqdm(samples, desc="decode", unit="img", leave=False)
        self.items = [encode_sample(s, input_size, transform) for s in samples]
        if not self.items:
            raise InputError(dataset_dir, f"no samples for berries {sorted(berry_ids)}")

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


class ShardStream(IterableDataset):
    """Streams the shards of ``berry_ids`` (only ``keys`` when given); call :meth:`set_epoch`
    before each epoch.

    Randomness (all from ``seed``, epoch and worker id via :func:`straw3d.seeds.derive_seed`):
    the shard order per epoch, and a shuffle buffer of ``buffer`` samples. With several DataLoader
    workers each reads a disjoint subset: whole shards when there are enough, else every n-th
    sample, so no sample is seen twice per epoch.
    """

    def __init__(self, dataset_dir, berry_ids, input_size=256, seed: int = 0, shuffle: bool = True,
                 buffer: int = 256, keys=None, transform: Transform | None = None):
        self.paths = shard_paths(dataset_dir, berry_ids)
        self.berry_ids = set(berry_ids)
        self.keys = None if keys is None else set(keys)
        self.input_size, self.transform = input_size, transform
        self.seed, self.shuffle, self.buffer = int(seed), shuffle, int(buffer)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _raw(self) -> Iterator[Sample]:
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info else (0, 1)
        paths = list(self.paths)
        if self.shuffle:
            # Same permutation in every worker (no worker id in the seed), so the split is disjoint.
            perm = np.random.default_rng(derive_seed(self.seed, "shards", self.epoch)).permutation(len(paths))
            paths = [paths[i] for i in perm]
        by_shard = len(paths) >= nw
        mine = paths[wid::nw] if by_shard else paths
        n = 0
        for p in mine:
            for s in iter_shard(p):
                if s.meta.get("berry_id") not in self.berry_ids or (self.keys is not None and s.key not in self.keys):
                    continue
                if by_shard or n % nw == wid:
                    yield s
                n += 1

    def __iter__(self):
        info = get_worker_info()
        wid = info.id if info else 0
        rng = np.random.default_rng(derive_seed(self.seed, "buffer", self.epoch, wid))
        enc = lambda s: encode_sample(s, self.input_size, self.transform)  # noqa: E731
        if not self.shuffle or self.buffer <= 1:
            for s in self._raw():
                yield enc(s)
            return
        buf: list[Sample] = []
        for s in self._raw():
            if len(buf) < self.buffer:
                buf.append(s)
                continue
            i = int(rng.integers(len(buf)))
            out, buf[i] = buf[i], s
            yield enc(out)
        rng.shuffle(buf)
        for s in buf:
            yield enc(s)


def collate(items: list[dict]) -> dict:
    """Stack tensors; keep keys as a list of str."""
    out = {k: torch.stack([it[k] for it in items]) for k in items[0] if k != "key"}
    out["key"] = [it["key"] for it in items]
    return out
