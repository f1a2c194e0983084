"""A ChArUco calibration board on the turntable (OpenCV ``cv2.aruco``): every photo's pose and the
metric scale, with no scale guess.

The board lies on the turntable under the fruit and turns with it, so in the fruit's frame it is
fixed: each photo in which it is found gives that camera's pose in the board's frame, in metres
(the squares' printed size). :func:`detect_boards` finds it in the photos; ``photogrammetry.sfm``
uses the poses for the scale and for photos structure from motion did not register;
:func:`board_mask` gives the board's pixels so that they stay out of the fruit's mask.

The board frame is OpenCV's: origin at the outer corner of square (0, 0), x along the squares'
columns, y along their rows, z = x cross y, pointing *into* the table (the camera looks along +z at
a board lying face up), so "up" is -z.

A board is named by a spec string ``squares=12x12,square=15,marker=11,dict=DICT_4X4_100`` (square
and marker sides in millimetres) or a YAML file with the same keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from straw3d.errors import InputError

MIN_BOARD_CORNERS = 8  # ChArUco corners for a pose: fewer leave the pose of a small board ill-posed
MAX_BOARD_REPROJ_PX = 1.0  # mean over the inliers: worse than this is a misdetection
RESIDUAL_PX = 1.0  # a corner further than this from the board's pose is dropped
# Photos with a board pose needed for the board to give the scale: enough that one bad pose
# cannot bias the similarity between the SfM frame and the board's.
MIN_BOARD_PHOTOS = 5


@dataclass(frozen=True)
class BoardSpec:
    # The rig's board (photogrammetry.rig_capture): 18 cm square, 72 markers.
    squares_x: int = 12
    squares_y: int = 12
    square_m: float = 0.015
    marker_m: float = 0.011
    dictionary: str = "DICT_4X4_100"

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def describe(self) -> str:
        return (f"squares={self.squares_x}x{self.squares_y},square={self.square_m * 1000:g},"
                f"marker={self.marker_m * 1000:g},dict={self.dictionary}")

    def to_dict(self) -> dict:
        return {"squares": [self.squares_x, self.squares_y], "square_mm": self.square_m * 1000,
                "marker_mm": self.marker_m * 1000, "dictionary": self.dictionary}

    def cv_board(self):
        if not hasattr(cv2.aruco, self.dictionary):
            raise InputError(None, f"--board dict={self.dictionary}: not an OpenCV ArUco dictionary (e.g. "
                             f"DICT_4X4_50, DICT_5X5_100)", field="board")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)


def parse_board(text: str | None) -> BoardSpec | None:
    """``--board`` as given: None, a spec string (module docstring) or a YAML file's path."""
    if text is None or text == "":
        return None
    doc: dict
    path = Path(text)
    if path.suffix.lower() in (".yaml", ".yml") or path.is_file():
        import yaml

        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as e:
            raise InputError(path, f"--board: cannot read this board file ({e})", field="board") from None
        if not isinstance(doc, dict):
            raise InputError(path, "--board: expected a mapping squares/square/marker/dict", field="board")
        doc = {str(k): str(v) for k, v in doc.items()}
    else:
        doc = {}
        for part in text.split(","):
            if "=" not in part:
                raise InputError(None, f"--board {text!r}: expected key=value pairs, e.g. "
                                 f"{BoardSpec().describe()}", field="board")
            k, v = part.split("=", 1)
            doc[k.strip()] = v.strip()
    unknown = sorted(set(doc) - {"squares", "square", "marker", "dict"})
    if unknown:
        raise InputError(None, f"--board: unknown key(s) {', '.join(unknown)}; keys are squares, square, marker "
                         f"(millimetres), dict", field="board")
    base = BoardSpec()
    try:
        sx, sy = ((int(x) for x in doc["squares"].lower().split("x")) if "squares" in doc
                  else (base.squares_x, base.squares_y))
        square = float(doc["square"]) / 1000.0 if "square" in doc else base.square_m
        marker = float(doc["marker"]) / 1000.0 if "marker" in doc else base.marker_m
    except ValueError:
        raise InputError(None, f"--board {text!r}: squares is COLSxROWS, square and marker are millimetres, e.g. "
                         f"{base.describe()}", field="board") from None
    spec = BoardSpec(sx, sy, square, marker, doc.get("dict", base.dictionary))
    if sx < 3 or sy < 3 or not 0 < marker < square:
        raise InputError(None, f"--board {spec.describe()}: need at least 3x3 squares and 0 < marker < square",
                         field="board")
    spec.cv_board()  # the dictionary exists and holds enough markers
    n_markers = (sx * sy) // 2
    dict_size = int(spec.dictionary.rsplit("_", 1)[-1]) if spec.dictionary.rsplit("_", 1)[-1].isdigit() else None
    if dict_size is not None and n_markers > dict_size:
        raise InputError(None, f"--board {spec.describe()}: {n_markers} markers do not fit {spec.dictionary}",
                         field="board")
    return spec


def board_image(spec: BoardSpec, px_per_square: int = 64) -> np.ndarray:
    """The printed board as a greyscale image (row 0 = the board's y = 0 edge), for the rig."""
    b = spec.cv_board()
    return b.generateImage((spec.squares_x * px_per_square, spec.squares_y * px_per_square), marginSize=0,
                           borderBits=1)


@dataclass
class BoardPose:
    """One photo's camera in the board frame (metres): x_cam = R x_board + t."""

    R: np.ndarray
    t: np.ndarray
    corners: int
    reproj_px: float

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t


def detect_board(rgb: np.ndarray, spec: BoardSpec, K: np.ndarray) -> BoardPose | None:
    """The camera's pose from the board in one photo (pinhole ``K``, Straw3D pixel centres), or
    None when too few ChArUco corners are found or the pose does not explain them."""
    board = spec.cv_board()
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    # At 640x480 a board seen at 30-50 deg elevation decodes only a third of its markers, and
    # OpenCV's default (a corner needs both neighbouring markers) then interpolated 1-5 corners per
    # photo of the rig; given the camera matrix, one marker suffices (the corners are predicted from
    # the markers' pose and refined): 13-25 corners in every photo of the same capture.
    cp = cv2.aruco.CharucoParameters()
    cp.cameraMatrix, cp.distCoeffs, cp.minMarkers = np.asarray(K, np.float64), np.zeros(5), 1
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board, cp).detectBoard(grey)
    if ids is None or len(ids) < MIN_BOARD_CORNERS:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    obj, img = obj.reshape(-1, 3).astype(np.float64), img.reshape(-1, 2).astype(np.float64)
    if len(obj) < MIN_BOARD_CORNERS or board.checkCharucoCornersCollinear(ids):
        return None
    # Corners next to the fruit's outline are predicted from the markers but can be misplaced by
    # the occlusion (residuals of 2-10 px in the rig's photos against < 1 px for the rest): fit,
    # drop what is off by more than RESIDUAL_PX (or 3x the median), refit. No random sampling
    # (OpenCV's solvePnPRansac with IPPE found no pose in these photos).
    keep = np.ones(len(obj), bool)
    for _ in range(4):
        if keep.sum() < MIN_BOARD_CORNERS:
            return None
        ok, rvec, tvec = cv2.solvePnP(obj[keep], img[keep], K, None, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(obj[keep], img[keep], K, None, rvec, tvec)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
        res = np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)
        new_keep = res < max(RESIDUAL_PX, 3.0 * float(np.median(res[keep])))
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    if keep.sum() < MIN_BOARD_CORNERS:
        return None
    err = float(res[keep].mean())
    if err > MAX_BOARD_REPROJ_PX:
        return None
    obj = obj[keep]
    return BoardPose(R=cv2.Rodrigues(rvec)[0], t=np.asarray(tvec, float).reshape(3), corners=len(obj), reproj_px=err)


def detect_boards(paths: list[Path], spec: BoardSpec, K: np.ndarray) -> dict[str, BoardPose]:
    """Board poses of the photos it is found in, by photo name."""
    from photogrammetry.masks import read_rgb

    out = {}
    for p in paths:
        pose = detect_board(read_rgb(p), spec, K)
        if pose is not None:
            out[p.name] = pose
    return out


def board_mask(pose: BoardPose, spec: BoardSpec, K: np.ndarray, shape: tuple[int, int],
               margin_m: float = 0.004) -> np.ndarray:
    """uint8 mask (255) of the board's quad, grown by ``margin_m``, as the photo's camera sees it."""
    w, h = spec.size_m
    quad = np.array([[-margin_m, -margin_m, 0], [w + margin_m, -margin_m, 0], [w + margin_m, h + margin_m, 0],
                     [-margin_m, h + margin_m, 0]], float)
    cam = quad @ pose.R.T + pose.t
    out = np.zeros(shape, np.uint8)
    if (cam[:, 2] <= 1e-6).any():
        return out
    uv = cam[:, :2] / cam[:, 2:] @ K[:2, :2].T + K[:2, 2]
    cv2.fillConvexPoly(out, np.round(uv * 16).astype(np.int32), 255, shift=4)
    return out


@dataclass
class BoardAlignment:
    """The similarity from the SfM frame to the board's metric frame, fitted on the photos that
    both registered and showed the board."""

    similarity: object  # photogrammetry.align.Similarity: x_board = s R x_sfm + t
    photos: list[str]  # the photos it was fitted on (outliers dropped)
    dropped: list[str]
    centre_rms_m: float
    rotation_rms_deg: float

    @property
    def metres_per_unit(self) -> float:
        return float(self.similarity.s)

    def camera_in_sfm(self, pose: BoardPose, like):
        """The camera of a photo SfM did not register, from its board pose, in the SfM frame
        (intrinsics and size of ``like``)."""
        from photogrammetry.cameras import Camera

        sim = self.similarity
        R = pose.R @ sim.R
        t = (pose.R @ sim.t + pose.t) / sim.s
        return Camera(K=like.K, R=R, t=t, width=like.width, height=like.height, name=like.name)

    def summary(self) -> dict:
        return {"photos_fitted": len(self.photos), "dropped": self.dropped,
                "metres_per_sfm_unit": self.metres_per_unit, "centre_rms_m": self.centre_rms_m,
                "rotation_rms_deg": self.rotation_rms_deg}


def align_to_board(cams, poses: dict[str, BoardPose], outlier_factor: float = 4.0) -> BoardAlignment | None:
    """Fit the SfM -> board similarity on the camera centres of the photos in both; photos whose
    centre is off by more than ``outlier_factor`` x the median residual (a misread board) are
    dropped and the fit repeated once. None with fewer than :data:`MIN_BOARD_PHOTOS` in common."""
    from photogrammetry.align import rotation_angle_deg, umeyama

    def fit(subset):
        src = np.array([c.centre for c in subset])
        dst = np.array([poses[c.name].centre for c in subset])
        sim = umeyama(src, dst)
        return sim, np.linalg.norm(sim.apply(src) - dst, axis=1)

    keep = [c for c in cams if c.name in poses]
    if len(keep) < MIN_BOARD_PHOTOS:
        return None
    sim, res = fit(keep)
    bad = res > outlier_factor * max(float(np.median(res)), 1e-4)
    dropped = [c.name for c, b in zip(keep, bad) if b]
    if dropped and len(keep) - len(dropped) >= MIN_BOARD_PHOTOS:
        keep = [c for c, b in zip(keep, bad) if not b]
        sim, res = fit(keep)
    else:
        dropped = []
    rot = [rotation_angle_deg(c.R @ sim.R.T, poses[c.name].R) for c in keep]
    return BoardAlignment(similarity=sim, photos=[c.name for c in keep], dropped=dropped,
                          centre_rms_m=float(np.sqrt(np.mean(res ** 2))),
                          rotation_rms_deg=float(np.sqrt(np.mean(np.square(rot)))))


# The board is printed black on white: under any light its pixels are grey, where a fruit's are
# coloured. Measured on 24 rig photos of the YCB orange (max - min of RGB): the board's pixels
# off the fruit 18-52 at their 99.9th percentile, the fruit's 59 and more at their 0.1th; the few
# board pixels above the threshold are isolated and go with the mask's opening. A grey or white
# fruit on a board is not separated by this.
BOARD_MAX_CHROMA = 40


def board_pixels(rgb: np.ndarray, pose: BoardPose, spec: BoardSpec, K: np.ndarray) -> np.ndarray:
    """bool mask of the board's own pixels in a photo: inside its (paper's) outline and grey.

    The fruit stands in front of the board, so the outline alone would cut it away; what is
    inside the outline and coloured stays a fruit candidate.
    """
    quad = board_mask(pose, spec, K, rgb.shape[:2], margin_m=spec.square_m / 2.0 + 0.002) > 0
    chroma = rgb.max(axis=2).astype(np.int16) - rgb.min(axis=2).astype(np.int16)
    return quad & (chroma < BOARD_MAX_CHROMA)
