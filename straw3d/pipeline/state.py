"""What a dataset folder already holds, per berry: ``DATASET/state/<berry_id>.json``.

A record is written (atomically) only after the berry's shards are in ``shards/``, and names the
input hash they were made from and each shard's sha256. So after a crash at any moment a berry is
either fully recorded with intact shards (kept), or not (rendered again, its stray shards
replaced). Shards no record claims are removed before the manifest is written, so every sample
ends up in the dataset exactly once.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from straw3d import atomic
from straw3d.errors import Straw3DError
from straw3d.dataset.shards import ShardInfo, berry_shard_re, sha256_file

STATE_DIR = "state"
SHARDS_DIR = "shards"
STAGING_DIR = ".staging"
LOCK_FILE = ".build.lock"


@dataclass
class BerryRecord:
    berry_id: str
    input_hash: str
    shards: dict[str, str]  # shard file name -> sha256 (hex)
    n_samples: int
    shard_infos: list[dict] = field(default_factory=list)  # ShardInfo.to_dict(), path relative to shards/
    written_at: str = ""
    device: str = ""  # what rendered it (CPU, OPTIX, ...): "auto" may resolve differently per machine
    node: str = ""  # where: the Ray node id, or local:<hostname>


def shard_infos(dataset_dir, record: BerryRecord) -> list[ShardInfo]:
    """The record's shards as the dataset writer's ShardInfo, at their place in ``shards/``."""
    shards = Path(dataset_dir) / SHARDS_DIR
    return [ShardInfo.from_dict(dict(d, path=str(shards / d["name"]))) for d in record.shard_infos]


def record_path(dataset_dir, berry_id: str) -> Path:
    return Path(dataset_dir) / STATE_DIR / f"{berry_id}.json"


def load_record(dataset_dir, berry_id: str) -> BerryRecord | None:
    """The berry's record, or None when absent or unreadable (then the berry is simply redone)."""
    path = record_path(dataset_dir, berry_id)
    try:
        return BerryRecord(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        return None


def is_current(dataset_dir, record: BerryRecord | None, input_hash: str) -> bool:
    """True when the record matches ``input_hash`` and all its shards are present and intact."""
    if record is None or record.input_hash != input_hash or not record.shards:
        return False
    shards = Path(dataset_dir) / SHARDS_DIR
    for name, sha in record.shards.items():
        p = shards / name
        if not p.is_file() or sha256_file(p) != sha:
            return False
    return True


def berry_shard_files(dataset_dir, berry_id: str) -> list[Path]:
    """Shards in ``shards/`` that belong to ``berry_id`` (``<id>-NNNNNN.tar``, not ``<id>-x-...``)."""
    pattern = berry_shard_re(berry_id)
    d = Path(dataset_dir) / SHARDS_DIR
    return sorted(p for p in d.glob("*.tar") if pattern.match(p.name)) if d.is_dir() else []


def staging_dir(dataset_dir, berry_id: str, attempt: int) -> Path:
    """A fresh folder for one attempt's shards; unique so a killed attempt never collides."""
    return Path(dataset_dir) / STAGING_DIR / f"{berry_id}.{os.getpid()}.{attempt}.{time.time_ns()}"


def commit_berry(dataset_dir, berry_id: str, staged: Path, input_hash: str, shard_infos: list[dict],
                 device: str = "", node: str = "") -> BerryRecord:
    """Move the staged shards of one berry into ``shards/`` and record them.

    Order matters for crash safety: the old record goes first (so a crash leaves the berry
    unrecorded, never recorded with the wrong shards), then old shards, then the new ones, then
    the new record.
    """
    dataset_dir = Path(dataset_dir)
    staged_files = sorted(Path(staged).glob("*.tar"))
    if not staged_files:
        raise Straw3DError(f"berry '{berry_id}': the render job wrote no shards into {staged}")
    digests = {f.name: sha256_file(f) for f in staged_files}
    if digests != {d["name"]: d["sha256"] for d in shard_infos}:
        raise Straw3DError(f"berry '{berry_id}': the staged shards in {staged} differ from those the job reported")
    infos = [dict(d, path=d["name"]) for d in shard_infos]  # relative: the dataset folder may move
    record_path(dataset_dir, berry_id).unlink(missing_ok=True)
    for old in berry_shard_files(dataset_dir, berry_id):
        old.unlink()
    shards_dir = dataset_dir / SHARDS_DIR
    shards_dir.mkdir(parents=True, exist_ok=True)
    for f in staged_files:
        os.replace(f, shards_dir / f.name)
    n = sum(int(i["n_samples"]) for i in infos)
    rec = BerryRecord(berry_id, input_hash, digests, n, infos, time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      str(device or ""), str(node or ""))
    atomic.write_json(record_path(dataset_dir, berry_id), asdict(rec))
    shutil.rmtree(staged, ignore_errors=True)
    return rec


def prune(dataset_dir, keep: set[str]) -> list[Path]:
    """Remove records of berries not in ``keep`` and every shard no kept record names."""
    dataset_dir = Path(dataset_dir)
    removed = []
    state = dataset_dir / STATE_DIR
    claimed = set()
    for p in sorted(state.glob("*.json")) if state.is_dir() else []:
        rec = load_record(dataset_dir, p.stem)
        if p.stem not in keep or rec is None:
            p.unlink()
            removed.append(p)
        else:
            claimed |= set(rec.shards)
    shards = dataset_dir / SHARDS_DIR
    for p in sorted(shards.glob("*")) if shards.is_dir() else []:
        if p.name not in claimed:
            p.unlink()
            removed.append(p)
    return removed


def clear_staging(dataset_dir) -> None:
    shutil.rmtree(Path(dataset_dir) / STAGING_DIR, ignore_errors=True)


@contextlib.contextmanager
def build_lock(dataset_dir):
    """One build per dataset folder at a time. flock is released by the kernel on kill -9."""
    dataset_dir = Path(dataset_dir)
    dataset_dir.mkdir(parents=True, exist_ok=True)
    with open(dataset_dir / LOCK_FILE, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise Straw3DError(f"{dataset_dir}: another straw3d build is running on this dataset folder") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
