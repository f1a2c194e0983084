"""What every annotation reader produces: photos, their berries, and what could not be read.

A reader (``coco.py``, ``labelme.py``, ``yolo.py``) turns the files a labelling tool wrote into
:class:`PhotoRecord` objects in Straw3D's coordinates -- key points in photo pixel-centre
coordinates, outlines and boxes in corner coordinates -- so the crop and the shards are written by
one piece of code whatever the format. A berry or photo that cannot be used becomes a
:class:`Problem` (file, annotation, reason) instead of an exception, so that ``--skip-bad`` can
count and record it, and without ``--skip-bad`` the command can list every problem at once.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from straw3d.errors import InputError


@dataclass
class Problem:
    """One thing that could not be imported: ``where`` (file), ``annotation`` (which), ``reason``."""

    where: str
    annotation: str
    reason: str

    def __str__(self) -> str:
        return f"{self.where}: {self.annotation}: {self.reason}"

    def to_dict(self) -> dict:
        return {"file": self.where, "annotation": self.annotation, "reason": self.reason}


@dataclass
class BerryRecord:
    """One annotated berry. ``top``/``tip``: (u, v, visible) in photo pixel-centre coordinates, or
    None when the annotation leaves that point out (COCO/YOLO ``v = 0``, LabelMe: no point of that
    label in the berry). An unlabelled point is data -- the annotator saw no tip -- so the berry is
    kept with the point marked absent rather than dropped; a berry with neither point is a problem."""

    annotation: str
    top: tuple[float, float, int] | None
    tip: tuple[float, float, int] | None
    box: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1, corner coordinates
    polygons: list[np.ndarray] = field(default_factory=list)  # fruit outlines, corner coordinates
    holes: list[np.ndarray] = field(default_factory=list)  # calyx outlines to cut out
    mask: np.ndarray | None = None  # full-photo bool mask (RLE, mask file)
    mask_source: str | None = None  # "polygon", "rle", "mask file <path>", "labelme mask"
    # What a Straw3D COCO export of a scene sample adds (kept in the crop's ``source``): the
    # picking point (u, v, visible) in photo pixel-centre coordinates, and the annotation's
    # ``occlusion`` field (occluded_fraction, keypoint_status, occluded_by) as written.
    picking_point: tuple[float, float, int] | None = None
    occlusion: dict | None = None

    @property
    def masked(self) -> bool:
        return bool(self.polygons) or self.mask is not None

    def points(self) -> dict:
        """``{role: (u, v, visible)}`` of the key points the berry has (absent ones left out)."""
        return {r: p for r, p in (("top", self.top), ("tip", self.tip)) if p is not None}

    @property
    def absent(self) -> list[str]:
        return [r for r, p in (("top", self.top), ("tip", self.tip)) if p is None]

    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) corner coordinates of the outline (or box) and the key points it has."""
        pts = [np.asarray(p, float).reshape(-1, 2) for p in self.polygons]
        if self.mask is not None:
            ys, xs = np.nonzero(self.mask)
            if xs.size:
                pts.append(np.array([[xs.min(), ys.min()], [xs.max() + 1.0, ys.max() + 1.0]]))
        if not pts and self.box is not None:
            pts.append(np.array([self.box[:2], self.box[2:]], float))
        # Key points are pixel centres: the pixel they fall in spans +-0.5 around them.
        for u, v, _ in self.points().values():
            pts.append(np.array([[u, v], [u + 1.0, v + 1.0]]))
        allp = np.concatenate(pts)
        lo, hi = allp.min(0), allp.max(0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


@dataclass
class PhotoRecord:
    """One photo and the berries annotated on it; the image is read only when it is cropped."""

    annotation_file: Path
    image_path: Path | None = None
    image_bytes: bytes | None = None  # embedded (LabelMe imageData)
    declared_size: tuple[int, int] | None = None  # (W, H) the annotation file states
    berries: list[BerryRecord] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    name: str = ""  # the photo's file name, for its id

    @property
    def label(self) -> str:
        return str(self.image_path) if self.image_path is not None else f"{self.annotation_file} (embedded image)"

    def load_rgb(self) -> np.ndarray:
        """The photo as (H, W, 3) uint8 RGB, EXIF orientation applied (as LabelMe and CVAT show it)."""
        from PIL import Image, ImageOps, UnidentifiedImageError

        try:
            src = io.BytesIO(self.image_bytes) if self.image_bytes is not None else self.image_path
            with Image.open(src) as im:
                im = ImageOps.exif_transpose(im)
                return np.asarray(im.convert("RGB"))
        except (OSError, UnidentifiedImageError, ValueError) as e:
            raise InputError(self.label, f"not a readable image: {e}") from None


def oriented_size(src) -> tuple[int, int]:
    """(W, H) of an image (a path or its bytes) as shown, after its EXIF orientation; header only."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(src) if isinstance(src, bytes) else src) as im:
            w, h = im.size
            orientation = im.getexif().get(0x0112, 1)
    except (OSError, UnidentifiedImageError) as e:
        raise InputError(None if isinstance(src, bytes) else src, f"not a readable image: {e}") from None
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


def photo_id(name: str) -> str:
    """A berry-id-safe id (``[a-z0-9_-]+``) from a photo's file name, e.g. ``IMG 0042.JPG`` ->
    ``img-0042``. Runs of ``_`` collapse so the id never contains the key separator ``__``."""
    stem = Path(name).stem.lower()
    s = re.sub(r"[^a-z0-9_-]+", "-", stem).strip("-_")
    s = re.sub(r"_{2,}", "_", s)
    return s or "photo"


def resolve_image(name: str, candidates: list[Path]) -> Path | None:
    """The first existing file among ``candidate_dir / name`` and ``candidate_dir / basename``.

    ``name`` may be a Windows path (``C:\\data\\img.jpg``, ``..\\images\\a.jpg``), as LabelMe and
    CVAT write on Windows.
    """
    from pathlib import PureWindowsPath

    posix = PureWindowsPath(name).as_posix() if "\\" in name else name
    rel = Path(posix)
    tries = []
    for d in candidates:
        if d is None:
            continue
        if not rel.is_absolute() and not re.match(r"^[a-zA-Z]:", posix):
            tries.append(Path(d) / rel)
        tries.append(Path(d) / rel.name)
    if rel.is_absolute():
        tries.insert(0, rel)
    for p in tries:
        if p.is_file():
            return p
    return None


def in_image(u: float, v: float, size: tuple[int, int]) -> bool:
    """Whether a pixel-centre point lies on a W x H image (its outer edge is at -0.5, W - 0.5)."""
    w, h = size
    return -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5


# ``--top index:2``: the point's 0-based index, written out. A bare ``--top 2`` is a *name* in LabelMe
# and COCO, where real files label their points "1".."5" and reading "2" as an index silently
# takes the wrong point of every berry (issue 21); YOLO-pose is positional, so there a bare number
# that is not one of the YAML's ``kpt_names`` is still an index.
INDEX_PREFIX = "index:"


@dataclass(frozen=True)
class KeypointMapping:
    """Which annotated points are the top and the tip: a label name, or ``index:N`` (0-based)."""

    top: str
    tip: str

    def specs(self) -> tuple[tuple[str, str], tuple[str, str]]:
        return ("top", self.top), ("tip", self.tip)

    @staticmethod
    def index_of(spec: str, role: str = "top") -> int | None:
        """N of an explicit ``index:N``; None for a name. A malformed ``index:...`` is an InputError."""
        s = str(spec).strip()
        if not s.lower().startswith(INDEX_PREFIX):
            return None
        n = s[len(INDEX_PREFIX):].strip()
        if not re.fullmatch(r"\d+", n):
            raise InputError(None, f"--{role} {spec!r}: an index is written index:N with N a 0-based whole "
                                   f"number, e.g. --{role} index:0", field=f"--{role}")
        return int(n)

    def indices(self, names: list[str] | None, n_points: int, where, positional: bool = False) -> tuple[int, int]:
        """(top index, tip index) among ``n_points`` points called ``names`` (None: unnamed).

        A spec is a name of ``names`` first (a label "2" is the label, not the third point), else an
        explicit ``index:N``; with ``positional`` (YOLO-pose, whose points have no names of their
        own) a bare number that names no point is an index too. Raises InputError ("unknown label
        mapping") naming the names or the count available and the option to pass.
        """
        out = []
        for role, spec in self.specs():
            i = self.index_of(spec, role)
            if i is None:
                if names and spec in names:
                    i = list(names).index(spec)
                elif positional and re.fullmatch(r"\d+", spec.strip()):
                    i = int(spec)
                else:
                    known = f"the key points are named {list(names)}" if names else "the key points have no names"
                    hint = (f"pass --{role} with one of those names, e.g. --{role} {names[0]}, or --{role} index:N "
                            f"(0-based)" if names else f"pass --{role} index:N (0-based, N < {n_points})")
                    raise InputError(where, f"unknown label mapping: --{role} {spec!r} is not a key point name "
                                            f"({known}); {hint}", field=f"--{role}")
            if not 0 <= i < n_points:
                raise InputError(where, f"unknown label mapping: --{role} {spec} is outside the {n_points} key "
                                        f"points (0-based: index:0..index:{n_points - 1})", field=f"--{role}")
            out.append(i)
        if out[0] == out[1]:
            raise InputError(where, f"--top and --tip both name key point {out[0]}", field="--tip")
        return out[0], out[1]
