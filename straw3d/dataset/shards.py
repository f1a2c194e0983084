"""WebDataset tar shards: a streaming, atomic writer and a plain reader that never unpickles.

A shard is an ordinary POSIX tar whose members ``<key>.<ext>`` are grouped by key, one record
after another (what WebDataset expects). The writer streams into a temporary file beside the
target and renames it only when the shard is complete, so a crash leaves no ``.tar`` behind.
Member headers are normalised (mtime 0, owner 0, mode 0644) so the same samples always give the
same bytes and the same sha256.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import tarfile
import tempfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from straw3d.dataset.codec import MEMBERS, decode_members, encode_sample
from straw3d.dataset.sample import Sample
from straw3d.errors import InputError

SHARD_SUFFIX = ".tar"
_MEMBER_RE = re.compile(r"^(?P<key>[a-z0-9_-]+__\d+)\.(?P<ext>[a-z0-9.]+)$")


def shard_name(berry_id: str, index: int) -> str:
    return f"{berry_id}-{int(index):06d}{SHARD_SUFFIX}"


def berry_shard_re(berry_id: str) -> re.Pattern:
    """Matches exactly the shard names of ``berry_id`` (not those of a berry whose id extends it)."""
    return re.compile(rf"^{re.escape(berry_id)}-(\d{{6}}){re.escape(SHARD_SUFFIX)}$")


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


@dataclass
class ShardInfo:
    """What a finished shard holds; ``path`` is where it was written."""

    name: str
    path: Path
    sha256: str
    n_samples: int
    keys: list[str] = field(default_factory=list)
    berry_id: str = ""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["path"] = str(self.path)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ShardInfo:
        return cls(name=d["name"], path=Path(d["path"]), sha256=d["sha256"], n_samples=int(d["n_samples"]),
                   keys=list(d.get("keys", [])), berry_id=d.get("berry_id", ""))


class ShardWriter:
    """Write samples to one shard, streaming; ``close()`` renames it into place.

    Use as a context manager: an exception inside the ``with`` block removes the temporary file
    and leaves no shard (nor any earlier version of it) half-replaced.
    """

    def __init__(self, path, berry_id: str = ""):
        self.path = Path(path)
        if self.path.suffix != SHARD_SUFFIX:
            raise InputError(self.path, f"a shard name must end in {SHARD_SUFFIX}")
        self.berry_id = berry_id
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self._tar = tarfile.open(self._tmp, "w", format=tarfile.USTAR_FORMAT)
        self.keys: list[str] = []
        self._seen: set[str] = set()
        self.info: ShardInfo | None = None

    def write(self, sample: Sample) -> None:
        if self._tar is None:
            raise RuntimeError(f"shard {self.path} is already closed")
        if sample.key in self._seen:
            raise InputError(self.path, f"sample {sample.key} written twice")
        members = encode_sample(sample)
        for ext in MEMBERS:
            if ext not in members:
                continue
            data = members[ext]
            ti = tarfile.TarInfo(f"{sample.key}.{ext}")
            ti.size, ti.mtime, ti.mode, ti.uid, ti.gid = len(data), 0, 0o644, 0, 0
            ti.uname = ti.gname = ""
            self._tar.addfile(ti, io.BytesIO(data))
        self._seen.add(sample.key)
        self.keys.append(sample.key)

    def close(self) -> ShardInfo:
        """Finish the tar, fsync, rename it into place; returns its :class:`ShardInfo`."""
        if self.info is not None:
            return self.info
        self._tar.close()
        self._tar = None
        with open(self._tmp, "rb") as f:
            os.fsync(f.fileno())
        digest = sha256_file(self._tmp)
        os.replace(self._tmp, self.path)
        self.info = ShardInfo(self.path.name, self.path, digest, len(self.keys), list(self.keys), self.berry_id)
        return self.info

    def abort(self) -> None:
        if self._tar is not None:
            self._tar.close()
            self._tar = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def iter_records(path) -> Iterator[tuple[str, dict[str, bytes]]]:
    """``(key, {ext: bytes})`` for each record of a shard, in order.

    Only regular-file members named ``<berry_id>__<view>.<ext>`` are accepted (no paths, links or
    devices), and a record's members must be contiguous, as WebDataset requires.
    """
    path = Path(path)
    try:
        tar = tarfile.open(path, "r:")
    except (OSError, tarfile.TarError) as e:
        raise InputError(path, f"not a readable tar shard: {e}") from None
    done: set[str] = set()
    key, members = None, {}
    with tar:
        try:
            for ti in tar:
                m = _MEMBER_RE.match(ti.name)
                if not ti.isfile() or m is None:
                    raise InputError(path, f"unexpected member {ti.name!r}: expected a file <berry_id>__<view>.<ext>")
                k, ext = m["key"], m["ext"]
                if k != key:
                    if key is not None:
                        done.add(key)
                        yield key, members
                    if k in done:
                        raise InputError(path, f"sample {k} appears twice (or its members are not contiguous)")
                    key, members = k, {}
                if ext in members:
                    raise InputError(path, f"member {ti.name!r} appears twice")
                members[ext] = tar.extractfile(ti).read()
        except (tarfile.TarError, OSError, EOFError) as e:
            raise InputError(path, f"corrupt tar shard: {e}") from None
    if key is not None:
        yield key, members


def read_shard_info(path, berry_id: str = "") -> ShardInfo:
    """The :class:`ShardInfo` of an existing shard (keys and sha256 read back from the file), so an
    incremental run can index shards it did not write in this process."""
    path = Path(path)
    keys = [key for key, _ in iter_records(path)]
    return ShardInfo(path.name, path, sha256_file(path), len(keys), keys, berry_id)


def iter_shard(path) -> Iterator[Sample]:
    """The samples of a shard, decoded (plain tarfile + PNG/JSON/npy; nothing is unpickled)."""
    for key, members in iter_records(path):
        yield decode_members(key, members, source=path)
