"""The turntable prior: one camera pose per ring, turned about one axis (pure numpy).

A turntable session (the paper's rig; any tripod-and-turntable capture; a camera gantry moving on
a ring, as Middlebury's) has far fewer degrees of freedom than free cameras. The tripod stands
still for each camera height, and the berry turns on the table, so relative to the berry every
photo of a ring is *the same* camera turned about the table's axis by that photo's angle:

    X_cam = R_r @ Rot(a, theta_i) @ (X - p) + t_r

with ``a`` the axis direction, ``p`` a point on it, ``(R_r, t_r)`` the pose of ring ``r`` and
``theta_i`` the turn of photo ``i``. Free structure from motion spends 6 parameters per photo;
this model spends 1 per photo plus 6 per ring.

Why it matters (measured on a 30-photo, 640x480 rig capture: benchmarks/sfm_stability_bench.py):
a 45 mm lens at 30 cm sees the berry nearly affinely, and between neighbouring photos 24 deg
apart only a few dozen achene matches survive the ratio test on the side where the berry shows
its tip. Free bundle adjustment leaves such a photo weakly determined -- its pose trades
rotation for translation almost for free -- so a tiny change in the features (a SIFT peak
threshold 5 % higher, or another CPU's floating-point path) moved one camera centre anywhere
from 3 % to 28 % of the ring radius. Constrained to its ring, the same photo is pinned by
every other photo of the ring.

:func:`fit_turntable` finds the rings and the axis from free SfM cameras, and
:func:`turntable_bundle_adjust` refines poses, angles and points by minimising the reprojection
error under the model (Levenberg-Marquardt, Schur complement on the points, Huber weights).
:func:`refine_with_turntable` runs both and decides whether the photos are a turntable session at
all: the model is accepted only if it explains the observations about as well as free cameras.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from photogrammetry.cameras import Camera
from straw3d.geometry.rotations import vector_angle_deg

log = logging.getLogger(__name__)

# Rings: the angle between a photo's optical axis and the turntable axis is the same for every
# photo of a ring; neighbouring rings of a session differ by 10 deg or more.
RING_GAP_DEG = 4.0
MIN_RING_PHOTOS = 3
# Accept the model when its mean reprojection error is within this of free SfM's: the constraint
# costs a tripod session a few hundredths of a pixel (measured: 0.354 -> 0.356 px on the rig);
# a hand-held session or a berry that moved on the table costs pixels.
ACCEPT_ERROR_RATIO = 1.5
ACCEPT_ERROR_SLACK_PX = 0.3
# Relative rotations within a ring are turns about the axis; a hand-held session's are not.
MAX_AXIS_SPREAD_DEG = 5.0
HUBER_PX = 2.0


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    v = np.asarray(v, float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def axis_rotation(axis: np.ndarray, theta) -> np.ndarray:
    """Rotations (N, 3, 3) by angles ``theta`` (N,) radians about the unit ``axis`` (Rodrigues)."""
    theta = np.atleast_1d(np.asarray(theta, float))
    K = _skew(np.asarray(axis, float))
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of rotation vectors (N, 3)."""
    w = np.atleast_2d(np.asarray(w, float))
    th = np.linalg.norm(w, axis=1)
    out = np.repeat(np.eye(3)[None], len(w), axis=0)
    nz = th > 1e-15
    if nz.any():
        out[nz] = np.stack([axis_rotation(w[i] / th[i], th[i])[0] for i in np.flatnonzero(nz)])
    return out


def rotation_angle_about(R: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle (radians) of the rotation ``R`` about ``axis`` (its component along the axis)."""
    c = (np.trace(R) - 1.0) / 2.0
    s = 0.5 * np.dot([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]], axis)
    return float(np.arctan2(s, c))


def _rotation_axis(R: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit axis and angle (radians) of a rotation matrix."""
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.linalg.norm(v) / 2.0
    angle = float(np.arctan2(s, (np.trace(R) - 1.0) / 2.0))
    if s < 1e-9:
        return np.array([0.0, 0.0, 1.0]), angle
    return v / (2.0 * s), angle


def _axis_from_pairs(Rs: list[np.ndarray], pairs, min_angle_deg: float = 5.0) -> tuple[np.ndarray | None, float]:
    """Principal axis of the relative rotations ``R_j^T R_i`` (world frame) of ``pairs``, and the
    median angle between each pair's own axis and it (degrees)."""
    axes = []
    for i, j in pairs:
        ax, ang = _rotation_axis(Rs[j].T @ Rs[i])
        if abs(ang) > np.deg2rad(min_angle_deg):
            axes.append(ax)
    if len(axes) < 2:
        return None, float("inf")
    A = np.array(axes)
    a = np.linalg.eigh(A.T @ A)[1][:, -1]
    spread = vector_angle_deg(A * np.where(A @ a < 0, -1.0, 1.0)[:, None], a)  # an axis and its opposite are one
    return a, float(np.median(spread))


def _split_at_gaps(values: np.ndarray, gap: float, circular: bool = False) -> np.ndarray:
    """Labels of 1-D values split wherever sorted neighbours are more than ``gap`` apart
    (``circular``: degrees on a circle, so 359 and 1 are neighbours)."""
    order = np.argsort(values, kind="stable")
    v = values[order]
    cuts = np.flatnonzero(np.diff(v) > gap)
    labels_sorted = np.searchsorted(cuts, np.arange(len(v)), side="left")
    if circular and len(cuts) and (v[0] + 360.0 - v[-1]) <= gap:
        labels_sorted[labels_sorted == labels_sorted[-1]] = 0  # the last run wraps onto the first
    labels = np.empty(len(v), int)
    labels[order] = labels_sorted
    return np.unique(labels, return_inverse=True)[1].reshape(-1)


def ring_features(cams: list[Camera], axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per photo, what is constant within a ring: the angle between the optical axis and the
    turntable axis, and the roll (the direction the axis points to in the image), degrees."""
    A = np.array([c.R @ axis for c in cams])  # the axis in each camera's frame
    view = vector_angle_deg(A, [0.0, 0.0, 1.0])
    roll = np.degrees(np.arctan2(A[:, 0], -A[:, 1])) % 360.0
    return view, roll


def _cluster_rings(view_deg: np.ndarray, roll_deg: np.ndarray, gap_deg: float,
                   roll_gap_deg: float = 20.0) -> np.ndarray:
    """Ring label per photo: photos of a ring share the view angle and the roll (a camera turned
    upside down, or into portrait, is another tripod set-up even at the same height). Split at
    gaps, then fold rings of fewer than MIN_RING_PHOTOS photos (a badly posed photo, not a ring)
    into the nearest ring."""
    labels = np.zeros(len(view_deg), int)
    for lv in np.unique(_split_at_gaps(view_deg, gap_deg)):
        idx = np.flatnonzero(_split_at_gaps(view_deg, gap_deg) == lv)
        sub = _split_at_gaps(roll_deg[idx], roll_gap_deg, circular=True)
        labels[idx] = labels.max() + 1 + sub
    labels = np.unique(labels, return_inverse=True)[1].reshape(-1)

    def dist(i, j):  # photo i to the members of ring j
        m = labels == j
        dr = np.abs((roll_deg[m] - roll_deg[i] + 180.0) % 360.0 - 180.0)
        return float(np.mean(np.abs(view_deg[m] - view_deg[i]) + dr))

    while True:
        counts = np.bincount(labels)
        small = [k for k in range(len(counts)) if 0 < counts[k] < MIN_RING_PHOTOS]
        if not small or (counts > 0).sum() == 1:
            break
        k = small[0]
        for i in np.flatnonzero(labels == k):
            others = [j for j in range(len(counts)) if counts[j] and j != k]
            labels[i] = min(others, key=lambda j: dist(i, j))
        labels = np.unique(labels, return_inverse=True)[1].reshape(-1)
    # Number the rings from the lowest camera up: a higher camera looks down more steeply, so
    # its optical axis makes a larger angle with the (upward) turntable axis.
    means = np.array([view_deg[labels == j].mean() for j in range(labels.max() + 1)])
    rank = np.argsort(means, kind="stable")
    return np.argsort(rank)[labels]


@dataclass
class TurntableModel:
    """Parameters of the turntable model (see the module docstring)."""

    axis: np.ndarray  # (3,) unit, pointing from the table up towards the cameras' side
    point: np.ndarray  # (3,) a point on the axis
    rings: np.ndarray  # (N,) ring index per photo
    ring_R: np.ndarray  # (n_rings, 3, 3)
    ring_t: np.ndarray  # (n_rings, 3)
    theta: np.ndarray  # (N,) radians
    axis_spread_deg: float = float("nan")

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World -> camera (R (N, 3, 3), t (N, 3)) of every photo."""
        Rv = self.ring_R[self.rings] @ axis_rotation(self.axis, self.theta)
        tv = self.ring_t[self.rings] - np.einsum("nij,j->ni", Rv, self.point)
        return Rv, tv

    def summary(self) -> dict:
        """What QA reports: rings, their sizes and the turns between neighbouring photos."""
        rings = []
        for r in range(len(self.ring_R)):
            th = np.sort(np.degrees(self.theta[self.rings == r]) % 360.0)
            steps = np.diff(np.r_[th, th[0] + 360.0]) if len(th) > 1 else np.zeros(0)
            z = self.ring_R[r][2]
            rings.append({"photos": int(len(th)),
                          "view_to_axis_deg": round(float(vector_angle_deg(z, self.axis)), 2),
                          "step_deg_median": round(float(np.median(steps)), 2) if len(steps) else None,
                          "step_deg_max": round(float(steps.max()), 2) if len(steps) else None})
        return {"rings": rings, "axis_spread_deg": round(float(self.axis_spread_deg), 3)}


def fit_turntable(cams: list[Camera], gap_deg: float = RING_GAP_DEG) -> TurntableModel:
    """The turntable model closest to free cameras: axis, rings, one pose per ring, angles.

    The axis is the common axis of the relative rotations between photos of a ring (first
    estimated from all pairs, then again from pairs within the rings found with it); each ring's
    photos share the angle between their optical axis and the table's axis; the axis point is
    the mean centre of the rings' camera circles; a photo's angle is its camera's azimuth about
    the axis; a ring's pose is the rotation mean of its photos' poses turned back by their angles.
    """
    n = len(cams)
    if n < MIN_RING_PHOTOS:
        raise ValueError(f"a turntable model needs at least {MIN_RING_PHOTOS} photos, got {n}")
    Rs = [c.R for c in cams]
    C = np.array([c.centre for c in cams])
    a, spread = _axis_from_pairs(Rs, [(i, j) for i in range(n) for j in range(i + 1, n)])
    if a is None:
        raise ValueError("the photos do not turn about any axis (all relative rotations under 5 deg)")
    rings = np.zeros(n, int)
    for _ in range(2):
        z = np.array([R[2] for R in Rs])
        if np.mean(z @ a) > 0:  # cameras look down onto the table: the axis points up, against them
            a = -a
        view, roll = ring_features(cams, a)
        rings = _cluster_rings(view, roll, gap_deg)
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if rings[i] == rings[j]]
        a2, spread = _axis_from_pairs(Rs, pairs)
        if a2 is None:
            break
        a = a2 if np.dot(a2, a) > 0 else -a2
    u = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(a, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    centres = []
    for r in range(rings.max() + 1):
        P = C[rings == r]
        xy = np.stack([P @ u, P @ v], 1)
        A = np.c_[2.0 * xy, np.ones(len(xy))]
        sol = np.linalg.lstsq(A, (xy ** 2).sum(1), rcond=None)[0]
        centres.append(sol[0] * u + sol[1] * v)
    p = np.mean(centres, axis=0)
    phi = np.arctan2((C - p) @ v, (C - p) @ u)
    theta = np.zeros(n)
    ring_R, ring_t = [], []
    for r in range(rings.max() + 1):
        idx = np.flatnonzero(rings == r)
        # The object turns by theta while the camera's azimuth about the axis turns by -theta.
        theta[idx] = -np.angle(np.exp(1j * (phi[idx] - phi[idx[0]])))
        M = sum(Rs[i] @ axis_rotation(a, theta[i])[0].T for i in idx)
        U, _, Vt = np.linalg.svd(M)
        Rb = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        ring_R.append(Rb)
        ring_t.append(np.mean([cams[i].t + Rs[i] @ p for i in idx], axis=0))
    return TurntableModel(axis=a, point=p, rings=rings, ring_R=np.array(ring_R), ring_t=np.array(ring_t),
                          theta=theta, axis_spread_deg=spread)


def _project(K: np.ndarray, Xc: np.ndarray) -> np.ndarray:
    return (Xc[:, :2] / Xc[:, 2:3]) * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]


def _residuals(model: TurntableModel, X: np.ndarray, K: np.ndarray, obs_cam, obs_pt, obs_uv) -> np.ndarray:
    Rv, tv = model.poses()
    Xc = np.einsum("nij,nj->ni", Rv[obs_cam], X[obs_pt]) + tv[obs_cam]
    return _project(K, Xc) - obs_uv


def _tangent(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(a, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _perturbed(model: TurntableModel, d: np.ndarray) -> TurntableModel:
    """The model moved by the step ``d`` = [axis (2), point (3), per ring (rotation 3, t 3), theta (N)]."""
    nr = len(model.ring_R)
    e1, e2 = _tangent(model.axis)
    a = model.axis + d[0] * e1 + d[1] * e2
    rings = d[5:5 + 6 * nr].reshape(nr, 6)
    return TurntableModel(axis=a / np.linalg.norm(a), point=model.point + d[2:5], rings=model.rings,
                          ring_R=so3_exp(rings[:, :3]) @ model.ring_R, ring_t=model.ring_t + rings[:, 3:],
                          theta=model.theta + d[5 + 6 * nr:], axis_spread_deg=model.axis_spread_deg)


def _jacobians(model: TurntableModel, X, K, obs_cam, obs_pt, obs_uv):
    """Residuals (M, 2), the camera-parameter Jacobian (sparse, 2M x nc) and the point blocks (M, 2, 3)."""
    nr, nv, M = len(model.ring_R), len(model.theta), len(obs_cam)
    nc = 5 + 6 * nr + nv
    Rt = axis_rotation(model.axis, model.theta)  # (nv, 3, 3)
    rr = model.rings[obs_cam]
    Y = np.einsum("nij,nj->ni", Rt[obs_cam], X[obs_pt] - model.point)  # turned, about the axis point
    V = np.einsum("nij,nj->ni", model.ring_R[rr], Y)
    Xc = V + model.ring_t[rr]
    x, y, z = Xc.T
    fx, fy = K[0, 0], K[1, 1]
    P = np.zeros((M, 2, 3))  # d(pixel)/d(X_cam)
    P[:, 0, 0], P[:, 0, 2] = fx / z, -fx * x / z ** 2
    P[:, 1, 1], P[:, 1, 2] = fy / z, -fy * y / z ** 2
    res = _project(K, Xc) - obs_uv
    RrRt = model.ring_R[rr] @ Rt[obs_cam]
    B = P @ RrRt  # d/dX
    J_p = -B  # d/dp
    J_w = P @ (-_skew(V))  # left-multiplied ring rotation
    J_tr = P  # ring translation
    J_th = np.einsum("nij,nj->ni", P @ model.ring_R[rr], np.cross(model.axis, Y))
    # The axis direction: central differences (two tangent directions; cheap and exact enough).
    J_a = np.zeros((M, 2, 2))
    h = 1e-6
    for k in range(2):
        d = np.zeros(nc)
        d[k] = h
        J_a[:, :, k] = (_residuals(_perturbed(model, d), X, K, obs_cam, obs_pt, obs_uv)
                        - _residuals(_perturbed(model, -d), X, K, obs_cam, obs_pt, obs_uv)) / (2 * h)
    cols = np.concatenate([np.tile(np.arange(5), (M, 1)),
                           5 + 6 * rr[:, None] + np.arange(6)[None],
                           (5 + 6 * nr + obs_cam)[:, None]], axis=1)  # (M, 12)
    vals = np.concatenate([J_a, J_p, J_w, J_tr, J_th[:, :, None]], axis=2)  # (M, 2, 12)
    rows = np.repeat(np.arange(2 * M).reshape(M, 2, 1), 12, axis=2)
    Jc = sp.csr_matrix((vals.ravel(), (rows.ravel(), np.repeat(cols[:, None, :], 2, axis=1).ravel())),
                       shape=(2 * M, nc))
    return res, Jc, B


@dataclass
class TurntableResult:
    model: TurntableModel
    points: np.ndarray
    cameras: list[Camera]
    reprojection_error_px: float  # mean over observations, after
    initial_error_px: float  # the model fitted to the free cameras, before refinement
    iterations: int
    history: list = field(default_factory=list)


def turntable_bundle_adjust(cams: list[Camera], points: np.ndarray, obs_cam, obs_pt, obs_uv,
                            model: TurntableModel | None = None, max_iterations: int = 50,
                            huber_px: float = HUBER_PX, tol: float = 1e-4) -> TurntableResult:
    """Refine the turntable model and the points to minimise the reprojection error.

    ``cams``: free cameras (one shared K is used: the first's); ``points`` (P, 3); observations:
    photo index, point index and pixel (Straw3D pixel centres) per row. Levenberg-Marquardt on the
    normal equations, with the points eliminated by their 3x3 blocks (Schur complement) so a step
    costs one small dense solve; Huber weights (``huber_px``) on each observation's pixel error.
    Deterministic: no randomness, a fixed order of operations.
    """
    obs_cam, obs_pt = np.asarray(obs_cam, int), np.asarray(obs_pt, int)
    obs_uv = np.asarray(obs_uv, float)
    K = cams[0].K
    model = model or fit_turntable(cams)
    X = np.asarray(points, float).copy()
    n_pts = len(X)
    nc = 5 + 6 * len(model.ring_R) + len(model.theta)

    def weights(res):
        e = np.linalg.norm(res, axis=1)
        return np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))

    def cost(res):
        e = np.linalg.norm(res, axis=1)
        return float(np.sum(np.where(e <= huber_px, 0.5 * e ** 2, huber_px * (e - 0.5 * huber_px))))

    res0 = _residuals(model, X, K, obs_cam, obs_pt, obs_uv)
    initial = float(np.linalg.norm(res0, axis=1).mean())
    cur = cost(res0)
    lam = 1e-3
    history = [cur]
    blk_rows = np.repeat(np.arange(3 * n_pts), 3)
    blk_cols = (3 * np.repeat(np.arange(n_pts), 3)[:, None] + np.arange(3)[None]).ravel()
    it = 0
    for it in range(1, max_iterations + 1):
        res, Jc, B = _jacobians(model, X, K, obs_cam, obs_pt, obs_uv)
        w = weights(res)
        W = sp.diags(np.repeat(w, 2))
        JcW = (W @ Jc).T.tocsr()  # (nc, 2M)
        Hcc = (JcW @ Jc).toarray()
        gc = JcW @ res.ravel()
        # Point blocks: Hpp_j = sum_o w B^T B, gp_j = sum_o w B^T r, Hcp (nc, 3P) = sum_o w A_o^T B_o.
        BtB = np.einsum("n,nki,nkj->nij", w, B, B)
        Btr = np.einsum("n,nki,nk->ni", w, B, res)
        Hpp = np.zeros((n_pts, 3, 3))
        np.add.at(Hpp, obs_pt, BtB)
        gp = np.zeros((n_pts, 3))
        np.add.at(gp, obs_pt, Btr)
        Bw = (B * w[:, None, None]).reshape(2 * len(obs_cam), 3)  # rows of w B, observation-major
        rows = np.repeat(np.arange(2 * len(obs_cam)), 3)
        colsP = (3 * np.repeat(obs_pt, 2)[:, None] + np.arange(3)[None]).ravel()
        JpW = sp.csr_matrix((Bw.ravel(), (rows, colsP)), shape=(2 * len(obs_cam), 3 * n_pts))
        Hcp = (Jc.T @ JpW).tocsr()  # (nc, 3P)
        improved = False
        for _ in range(10):
            Hd = Hpp + lam * np.einsum("nii->ni", Hpp)[:, :, None] * np.eye(3)[None] + 1e-12 * np.eye(3)[None]
            Hinv = np.linalg.inv(Hd)
            Hinv_sp = sp.csr_matrix((Hinv.ravel(), (blk_rows, blk_cols)), shape=(3 * n_pts, 3 * n_pts))
            E = Hcp @ Hinv_sp  # (nc, 3P)
            S = Hcc + lam * np.diag(np.diag(Hcc)) + 1e-12 * np.eye(nc) - (E @ Hcp.T).toarray()
            rhs = -(gc - E @ gp.ravel())
            try:
                dc = np.linalg.solve(S, rhs)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            dp = -np.einsum("nij,nj->ni", Hinv, gp + (Hcp.T @ dc).reshape(n_pts, 3))
            trial = _perturbed(model, dc)
            Xt = X + dp
            new = cost(_residuals(trial, Xt, K, obs_cam, obs_pt, obs_uv))
            if new < cur:
                rel = (cur - new) / max(cur, 1e-30)
                model, X, cur = trial, Xt, new
                lam = max(lam / 3.0, 1e-9)
                improved = True
                break
            lam *= 10.0
        history.append(cur)
        if not improved or rel < tol:
            break
    Rv, tv = model.poses()
    out = [Camera(K=c.K, R=Rv[i], t=tv[i], width=c.width, height=c.height, name=c.name) for i, c in enumerate(cams)]
    final = float(np.linalg.norm(_residuals(model, X, K, obs_cam, obs_pt, obs_uv), axis=1).mean())
    return TurntableResult(model=model, points=X, cameras=out, reprojection_error_px=final,
                           initial_error_px=initial, iterations=it, history=history)


@dataclass
class TurntableOutcome:
    accepted: bool
    reason: str
    result: TurntableResult | None
    free_error_px: float

    def summary(self) -> dict:
        d = {"accepted": self.accepted, "reason": self.reason, "free_reprojection_error_px": round(self.free_error_px, 4)}
        if self.result is not None:
            d.update(self.result.model.summary())
            d["reprojection_error_px"] = round(self.result.reprojection_error_px, 4)
            d["iterations"] = self.result.iterations
        return d


def refine_with_turntable(cams: list[Camera], points, obs_cam, obs_pt, obs_uv,
                          max_axis_spread_deg: float = MAX_AXIS_SPREAD_DEG) -> TurntableOutcome:
    """Fit and refine the turntable model; accept it only when the photos are a turntable session.

    Rejected (free cameras kept, with the reason) when the photos' relative rotations do not
    share an axis (hand-held), or when the refined model's mean reprojection error is more than
    ``ACCEPT_ERROR_RATIO`` x free SfM's + ``ACCEPT_ERROR_SLACK_PX`` (the berry moved on the table,
    the tripod was moved within a ring).
    """
    obs_cam, obs_pt = np.asarray(obs_cam, int), np.asarray(obs_pt, int)
    obs_uv = np.asarray(obs_uv, float)
    Rs = np.array([c.R for c in cams])
    ts = np.array([c.t for c in cams])
    Xc = np.einsum("nij,nj->ni", Rs[obs_cam], np.asarray(points)[obs_pt]) + ts[obs_cam]
    free = float(np.linalg.norm(_project(cams[0].K, Xc) - obs_uv, axis=1).mean())
    try:
        model = fit_turntable(cams)
    except ValueError as e:
        return TurntableOutcome(False, str(e), None, free)
    if model.axis_spread_deg > max_axis_spread_deg:
        return TurntableOutcome(False, f"the photos do not turn about one axis (relative rotations' axes spread "
                                       f"{model.axis_spread_deg:.1f} deg > {max_axis_spread_deg:g}): not a "
                                       f"turntable session", None, free)
    res = turntable_bundle_adjust(cams, points, obs_cam, obs_pt, obs_uv, model=model)
    limit = ACCEPT_ERROR_RATIO * free + ACCEPT_ERROR_SLACK_PX
    if not res.reprojection_error_px <= limit:
        return TurntableOutcome(False, f"the turntable model fits the photos worse than free cameras "
                                       f"({res.reprojection_error_px:.2f} px vs {free:.2f} px; limit {limit:.2f}): "
                                       f"the berry moved on the table, or the camera moved within a ring", res, free)
    return TurntableOutcome(True, f"{len(res.model.ring_R)} ring(s), {res.reprojection_error_px:.3f} px "
                                  f"(free cameras {free:.3f} px)", res, free)
