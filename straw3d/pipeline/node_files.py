"""What travels between the build's driver and a node that does not share its disk.

A job names its path arguments by role (:attr:`straw3d.pipeline.executors.Job.paths`):

- ``IN``: a file or folder the job reads (a berry asset, a photo set). The driver packs it into
  one gzipped tar, put into Ray's object store once per attempt; the node unpacks it into a
  fresh temporary folder and the job is given that folder's path instead.
- ``OUT``: a folder the job writes into (a berry's staged shards, the berries folder of a
  reconstruction). On the node it starts empty; what the job wrote comes back as one plain tar
  (shards are already-compressed PNGs) and the driver unpacks it beside its own folder, then
  renames each top-level entry into place whole, so a reader never sees half of one.
- ``LOG``: the job's log file. The node's copy is read while the job runs and its new bytes
  are streamed to the driver (:class:`LogTail` on the node, :class:`LogAssembler` on the
  driver), which appends them to the driver's log file: in order, each byte once.

Plain byte and file functions, no Ray: the executor (``ray_executor.py``) moves the bytes.
"""

from __future__ import annotations

import gzip
import io
import os
import shutil
import tarfile
import tempfile
from pathlib import Path

IN, OUT, LOG = "in", "out", "log"
ROLES = (IN, OUT, LOG)
INCOMING_PREFIX = ".straw3d-incoming-"


def pack(path, include: list[str] | None = None, compress: bool = True) -> bytes:
    """A tar of the file ``path``, or of the folder's files (``include``: only these relative
    paths), with names relative to ``path``'s parent so the unpacked copy keeps its name."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: nothing to send (it does not exist)")
    if path.is_dir():
        rels = sorted(include) if include is not None else _files_under(path)
        return _tar([(path / r, f"{path.name}/{r}") for r in rels], compress)
    return _tar([(path, path.name)], compress)


def pack_folder_contents(folder) -> bytes:
    """A plain tar of every file under ``folder``, names relative to it: what a job wrote."""
    folder = Path(folder)
    return _tar([(folder / r, r) for r in _files_under(folder)], compress=False)


def _files_under(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


def _tar(members: list[tuple[Path, str]], compress: bool) -> bytes:
    buf = io.BytesIO()
    # gzip level 1: mesh text shrinks severalfold at a fraction of the default level's time.
    raw = gzip.GzipFile(fileobj=buf, mode="wb", compresslevel=1, mtime=0) if compress else buf
    with tarfile.open(fileobj=raw, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for src, name in members:
            info = tar.gettarinfo(str(src), arcname=name)
            info.uid = info.gid = 0
            info.uname = info.gname = ""
            with open(src, "rb") as f:
                tar.addfile(info, f)
    if compress:
        raw.close()
    return buf.getvalue()


def unpack(data: bytes, dest) -> None:
    """Unpack a :func:`pack` or :func:`pack_folder_contents` archive into ``dest``. The "data"
    filter refuses absolute names, ``..`` and links out of ``dest``."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:*") as tar:
        tar.extractall(dest, filter="data")


def localise(kwargs: dict, paths: dict[str, str], inputs: dict[str, bytes], root) -> tuple[dict, dict[str, Path], Path]:
    """The job's keyword arguments with every path replaced by one under ``root`` (on the node).

    ``IN`` arguments are unpacked from ``inputs``; ``OUT`` arguments become empty folders;
    ``LOG`` arguments (and the job's own log) point at one local log file. Returns
    (kwargs, {OUT argument: local folder}, local log path).
    """
    root = Path(root)
    kwargs = dict(kwargs)
    outs: dict[str, Path] = {}
    log = root / "job.log"
    for key, role in sorted(paths.items()):
        if role not in ROLES:
            raise ValueError(f"argument {key!r}: unknown path role {role!r} (expected one of {ROLES})")
        if role == IN:
            where = root / IN / key
            unpack(inputs[key], where)
            kwargs[key] = str(where / Path(kwargs[key]).name)
        elif role == OUT:
            outs[key] = root / OUT / key
            outs[key].mkdir(parents=True)
            kwargs[key] = str(outs[key])
        else:
            kwargs[key] = str(log)
    return kwargs, outs, log


def install(data: bytes, dest) -> list[str]:
    """Unpack an ``OUT`` archive beside ``dest``'s contents, then rename each top-level entry
    into ``dest`` (a folder already there is replaced whole). Returns the entry names."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=INCOMING_PREFIX, dir=dest))
    try:
        unpack(data, tmp)
        names = sorted(p.name for p in tmp.iterdir())
        for name in names:
            target, old = dest / name, None
            if target.is_dir() and not target.is_symlink():
                old = dest / f"{INCOMING_PREFIX}old-{name}-{os.getpid()}"
                os.replace(target, old)
            os.replace(tmp / name, target)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return names
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class LogTail:
    """On the node: the bytes appended to a log file since the last call."""

    def __init__(self, path, max_chunk: int = 1 << 20):
        self.path = Path(path)
        self.offset = 0
        self.max_chunk = max_chunk

    def read_new(self) -> tuple[int, bytes]:
        """(offset of the returned bytes in the file, the bytes); empty when nothing is new."""
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read(self.max_chunk)
        except OSError:
            return self.offset, b""
        start = self.offset
        self.offset += len(data)
        return start, data


class LogAssembler:
    """On the driver: appends each remote attempt's log to the driver's log file, in order and
    each byte once, from streamed chunks and, at the end, the attempt's whole log."""

    def __init__(self):
        self._written: dict[str, int] = {}
        self._closed: set[str] = set()

    def chunk(self, key: str, path, offset: int, data: bytes) -> None:
        """Bytes ``offset..`` of attempt ``key``'s log. A chunk after a gap waits for the end."""
        if key in self._closed or not data:
            return
        done = self._written.get(key, 0)
        if offset > done or offset + len(data) <= done:
            return
        self._append(path, data[done - offset:])
        self._written[key] = offset + len(data)

    def finish(self, key: str, path, whole: bytes | None = None, note: str = "") -> None:
        """The attempt ended: append what the chunks missed of ``whole`` (its full log, when it
        came back) and a ``note`` line (e.g. that the attempt was lost with its node)."""
        if key in self._closed:
            return
        done = self._written.get(key, 0)
        if whole and len(whole) > done:
            self._append(path, whole[done:])
        if note:
            self._append(path, (note.rstrip("\n") + "\n").encode())
        self._closed.add(key)
        self._written.pop(key, None)

    @staticmethod
    def _append(path, data: bytes) -> None:
        if path is None:
            return
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab") as f:
            f.write(data)
