"""The focal length (and the radial term ``k`` where the photos support it) from the photos
themselves, when EXIF does not give them (pycolmap).

Mapping runs with the intrinsics held fixed (``photogrammetry.sfm``: freeing them per image
through a ~22 deg field of view registered 2 of 28 photos), so a wrong starting focal length
stays wrong unless something moves it afterwards. :func:`refine_focal` does that once, after
mapping, on the whole model, with the principal point fixed at the image centre and a Cauchy loss
(1 px scale). Which parameters it frees is chosen by what the photos support (issue 23), not by a
rule: one 3D point in :data:`HOLDOUT_EVERY` is held out, three candidates -- the focal length
alone (``k`` held at its value), then ``k`` alone, and the focal length and ``k`` jointly -- are
bundle-adjusted on the rest, each held-out point is triangulated with each candidate's cameras and
scored by its reprojection error, and a candidate with more parameters replaces the simpler one
only when it beats it on those points by a paired Wilcoxon signed-rank test at :data:`TEST_ALPHA`
and lowers their mean squared error by :data:`MIN_HELD_OUT_GAIN` (a gain that matters, not only
one that is there).

On the close-up rig's views in a room (``tests/test_photogrammetry_lens.py``, seeds 0-4, features
out to the frame's corners): through k1 = -0.1 the joint candidate wins every time, k -0.0998 ..
-0.1046, focal length -0.05..+0.28 %; the rule before it (the focal length first with k = 0, then
k alone when it lowered the mean reprojection error by 5 %) ended at the focal length -2.9..-3.1 %
with k -0.034..-0.052: the focal length, freed first, absorbs part of the distortion. Through a
pinhole the focal length alone wins 5 of 5 (on the Wilcoxon test alone, k alone won the fourth seed
at p 0.023 with k = +0.0019, a 0.1 % gain: hence :data:`MIN_HELD_OUT_GAIN`).

How the candidates behaved before the held-out choice (``benchmarks/intrinsics_bench.py``, run file
``benchmarks/results/runs/intrinsics-20261215T092023Z.json``: the virtual rig's 30 views at 640x480
of the YCB berry, true f 1665 px, and the Middlebury temple, 16 real views, calibrated f 1523 px;
starts at 46-120 % of the truth):

* focal length alone, Cauchy loss: ends -1.66..-0.83 % (rig) and -0.51..+0.26 % (temple), and the
  cameras improve with it (rig centre error 1.1-1.7 % as mapped, 8.6 % from the 46 % start,
  -> 0.45-0.62 % of the ring radius);
* focal length alone, squared loss: -1.40..+3.54 % (rig: +3.2 % and +3.5 % from high starts),
  -2.05..+0.06 % (temple);
* focal length and k together (Cauchy): -2.42..+3.01 % with k = -0.47..+0.15 (rig, true k 0)
  and +1.41..+2.02 % with k = -0.23..-0.30 (temple, whose calibration has none); with a squared
  loss an earlier run drifted f 23 % and k to -2.8. A berry fills the middle of the frame, where
  ``r^2`` is small, so k trades off against f instead of being measured;
* k alone after the focal length: -0.024..+0.009 (rig), -0.15..-0.10 (temple), lowering the mean
  reprojection error by under 1 % (then kept at 0 by the 5 % rule of that time).

A search over fixed focal lengths scored by reprojection error was not pursued: in an exploratory
run on the rig (no run file) the mean error changed by only 3 % between 0.8 f and 1.3 f.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

CAUCHY_SCALE_PX = 1.0


def bundle_adjust(rec, focal: bool, extra: bool, num_threads: int) -> None:
    """Bundle-adjust ``rec`` in place (Cauchy loss of :data:`CAUCHY_SCALE_PX`, principal point held),
    freeing the focal length and/or the extra (distortion) parameters as asked."""
    import pycolmap

    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length = focal
    o.refine_extra_params = extra
    o.refine_principal_point = False
    o.print_summary = False
    o.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
    o.ceres.loss_function_scale = CAUCHY_SCALE_PX
    o.ceres.solver_options.num_threads = int(num_threads)
    pycolmap.bundle_adjustment(rec, o)


def _only_camera(rec):
    if len(rec.cameras) != 1:
        raise ValueError(f"expected one shared camera (CameraMode.SINGLE), got {len(rec.cameras)}")
    return next(iter(rec.cameras.values()))


def held_out_points(rec, every: int) -> dict[int, list[tuple[int, np.ndarray]]]:
    """Every ``every``-th 3D point (by id) with its observations ``(image_id, xy)``: held out of the
    bundle adjustments that choose the intrinsics, to score them."""
    out = {}
    for pid in sorted(rec.points3D.keys())[::every]:
        obs = [(int(el.image_id), np.asarray(rec.image(el.image_id).points2D[el.point2D_idx].xy, float))
               for el in rec.points3D[pid].track.elements]
        if len(obs) >= 3:  # two views fit any camera exactly along the baseline: no test
            out[int(pid)] = obs
    return out


def held_out_errors(rec, held: dict) -> np.ndarray:
    """Per held-out point, the RMS reprojection error (px) of its observations once it is
    triangulated (linear, from its undistorted observations) with ``rec``'s cameras and projected
    back through them: how well the cameras predict points their bundle adjustment never saw (inf
    for a point that lands behind a camera). In ``held``'s order."""
    poses = {}
    out = []
    for obs in held.values():
        rows, views = [], []
        for image_id, xy in obs:
            if image_id not in poses:
                im = rec.image(image_id)
                pose = im.cam_from_world()
                poses[image_id] = (rec.camera(im.camera_id), np.array(pose.rotation.matrix()),
                                   np.array(pose.translation))
            cam, R, t = poses[image_id]
            n = np.asarray(cam.cam_from_img(xy[None]), float)[0]
            P = np.c_[R, t]
            rows += [n[0] * P[2] - P[0], n[1] * P[2] - P[1]]
            views.append((cam, R, t, xy))
        Xh = np.linalg.svd(np.asarray(rows))[2][-1]
        if abs(Xh[3]) < 1e-12:
            out.append(np.inf)
            continue
        X = Xh[:3] / Xh[3]
        sq = []
        for cam, R, t, xy in views:
            Xc = R @ X + t
            sq.append(np.inf if Xc[2] <= 0 else float(np.sum((np.asarray(cam.img_from_cam(Xc[None]))[0] - xy) ** 2)))
        out.append(float(np.sqrt(np.mean(sq))))
    return np.asarray(out, float)


# A held-out point that cannot be triangulated, or lands behind a camera, scores this many pixels:
# the worst a prediction can be counted, so a model that loses points is charged for each one
# (dropping them instead would reward it) and one such point cannot outweigh the rest of a mean.
HELD_OUT_CAP_PX = 100.0


def capped(errors: np.ndarray) -> np.ndarray:
    """Held-out errors with inf / nan (and anything larger) counted at :data:`HELD_OUT_CAP_PX`."""
    e = np.asarray(errors, float)
    return np.minimum(np.nan_to_num(e, nan=HELD_OUT_CAP_PX, posinf=HELD_OUT_CAP_PX), HELD_OUT_CAP_PX)


def better(errors: np.ndarray, than: np.ndarray, alpha: float) -> tuple[bool, float]:
    """Whether per-point ``errors`` beat ``than`` on the same held-out points: a one-sided Wilcoxon
    signed-rank test of the paired differences at level ``alpha`` (a paired test: a consistent gain
    counts, a lucky median does not; ranks, so a few points with large errors cannot decide it).
    A point lost by one side counts at :data:`HELD_OUT_CAP_PX` for it (:func:`capped`).
    (verdict, p-value)."""
    from scipy.stats import wilcoxon

    a, b = capped(errors), capped(than)
    ok = a != b
    if ok.sum() < 10:  # too few to say anything
        return False, 1.0
    p = float(wilcoxon(a[ok], b[ok], alternative="less").pvalue)
    return p < alpha, p


# The parameter sets tried, simplest first; each is a sequence of bundle adjustments (focal, extra).
CANDIDATES = {"focal": ((True, False),),
              "focal_then_k": ((True, False), (False, True)),
              "focal_k": ((True, False), (True, True))}
HOLDOUT_EVERY = 3  # one 3D point in 3 held out of the adjustments that choose the intrinsics
TEST_ALPHA = 0.05  # a candidate with more parameters must beat the kept one at this level
# ... and lower the held-out points' mean squared error by this fraction: what k buys through a lens
# that distorts is large (rig, k1 = -0.1: 29-50 %), what it buys on photos without distortion is
# not (rig pinhole: under 0.5 %; the Middlebury temple, calibrated pinhole: 0.6 % with k alone at
# k -0.14 and 0.9 % jointly at f +1.9 %, k -0.29, both significant at p 0.03, and its cameras
# worse with k: rotations max 1.04 -> 1.17 deg, centres 0.24 -> 0.36 % of the ring radius).
MIN_HELD_OUT_GAIN = 0.02


def _fit(rec, steps, num_threads: int):
    out = pycolmap_copy(rec)
    for focal, extra in steps:
        bundle_adjust(out, focal=focal, extra=extra, num_threads=num_threads)
    return out


def pycolmap_copy(rec):
    import pycolmap

    return pycolmap.Reconstruction(rec)


PROFILE_STEP = 0.02  # the focal length moved by +-2 % for its profile (focal_determination)
INLIER_PX = 4.0  # observations scored by the profile: those within COLMAP's 4 px filter at the optimum
# Below this rise (%) of the mean squared reprojection error at +-PROFILE_STEP, add-berry warns that
# the focal length is weakly determined. Simulated rig models (tests/test_photogrammetry_lens.py's
# generator, k1 = 0, seeds 0-2): the close-up rig's two rings 6.3-7.4 %, one ring at 30 deg
# 5.5-6.4 %, one ring through a 3x longer lens at 3x the distance 0.72-0.80 %.
WEAK_FOCAL_RISE_PCT = 2.0


def _squared_residuals(rec, keep=None) -> tuple[np.ndarray, list]:
    """Squared reprojection error (px^2) of every observation ``(point id, image id, keypoint
    index)`` of ``rec`` (or of those in ``keep``, in its order; inf where the point is gone or
    behind the camera): the 3D point projected through its image's camera."""
    if keep is None:
        keep = [(int(pid), int(el.image_id), int(el.point2D_idx))
                for pid, pt in rec.points3D.items() for el in pt.track.elements]
    by_image: dict[int, list[int]] = {}
    for n, (pid, image_id, _) in enumerate(keep):
        if rec.exists_point3D(pid):
            by_image.setdefault(image_id, []).append(n)
    out = np.full(len(keep), np.inf)
    for image_id, rows in by_image.items():
        im = rec.image(image_id)
        cam = rec.camera(im.camera_id)
        pose = im.cam_from_world()
        R, t = np.array(pose.rotation.matrix()), np.array(pose.translation)
        X = np.array([rec.points3D[keep[n][0]].xyz for n in rows], float) @ R.T + t
        xy = np.array([im.points2D[keep[n][2]].xy for n in rows], float)
        front = X[:, 2] > 0
        d = np.full(len(rows), np.inf)
        if front.any():
            d[front] = np.sum((np.asarray(cam.img_from_cam(X[front]), float) - xy[front]) ** 2, axis=1)
        out[rows] = d
    return out, keep


def focal_determination(rec, num_threads: int = -1, step: float = PROFILE_STEP) -> dict:
    """How well the photos determine the focal length of ``rec`` (a refined model): its profile.

    The focal length is moved to (1 - ``step``) and (1 + ``step``) times its value and held there
    while the cameras and points are bundle-adjusted again (k held); the rise of the sum of squared
    reprojection errors over the observations within :data:`INLIER_PX` at the optimum gives the
    curvature of the cost along the focal length with everything else free to compensate -- the
    focal-distance trade-off included. ``sigma_pct`` is the profile's one-sigma width (the focal
    length change that raises the sum by the noise variance estimated from the optimum's residuals,
    delta chi^2 = 1), a lower bound on the real uncertainty (residuals are not independent); ``rise_pct``
    the mean squared error's rise at +-``step``, which does not assume a noise model.
    """
    sq0, keys = _squared_residuals(rec)
    inl = np.isfinite(sq0) & (sq0 < INLIER_PX ** 2)
    keys = [k for k, i in zip(keys, inl) if i]
    sq0 = sq0[inl]
    if len(sq0) < 20:
        return {"observations": int(len(sq0)), "sigma_pct": None, "rise_pct": None, "step_pct": 100 * step}
    cam = _only_camera(rec)
    f_idx = list(cam.focal_length_idxs())
    ssr0 = float(np.sum(sq0))
    rises = []
    for s in (1.0 - step, 1.0 + step):
        trial = pycolmap_copy(rec)
        c = _only_camera(trial)
        p = np.array(c.params)
        p[f_idx] = p[f_idx] * s
        c.params = p
        bundle_adjust(trial, focal=False, extra=False, num_threads=num_threads)
        sq, _ = _squared_residuals(trial, keys)
        # a point the adjustment dropped or turned behind a camera counts at twice the filter's limit
        # (2 * INLIER_PX = 8 px, squared)
        rises.append(float(np.sum(np.minimum(sq, 4 * INLIER_PX ** 2))) - ssr0)
    rise = max(float(np.mean(rises)), 1e-12)
    noise = ssr0 / max(2 * len(sq0) - 1, 1)  # per coordinate
    return {"observations": int(len(sq0)), "step_pct": 100 * step,
            "rise_pct": 100 * rise / ssr0, "sigma_pct": float(100 * step * np.sqrt(noise / rise))}


# The focal length known (EXIF): held, with only the radial term ``k`` a candidate. "fixed" is a
# bundle adjustment of poses and points alone, so that both candidates are adjusted on the same
# points (the mapped model saw the held-out points; a candidate that did not would be handicapped).
HELD_FOCAL_CANDIDATES = {"fixed": ((False, False),), "k": ((False, True),)}


def _choose(rec, names, candidates: dict, held: dict, num_threads: int, f_idx, k_idx) -> tuple[str, dict]:
    """Bundle-adjust each candidate on ``rec`` less the ``held`` points, in order; a candidate
    replaces the one kept so far only when it beats it on the held-out points by :func:`better`
    and lowers their mean squared error by :data:`MIN_HELD_OUT_GAIN`. Returns the one kept and,
    per candidate, what it measured."""
    base = pycolmap_copy(rec)
    for pid in held:
        base.delete_point3D(pid)
    kept, out = None, {}
    for name in names:
        trial = _fit(base, candidates[name], num_threads)
        c = _only_camera(trial)
        errs = held_out_errors(trial, held)
        msq = float(np.mean(np.square(capped(errs))))  # over every held-out point, lost ones capped
        rec_ = {"held_out_px": float(np.median(errs)), "held_out_mean_sq_px2": msq,
                "focal_px": float(np.mean([c.params[i] for i in f_idx])), "k": float(c.params[k_idx[0]])}
        if kept is None:
            kept = (name, errs, msq)
        else:
            significant, p = better(errs, kept[1], TEST_ALPHA)
            gain = 1.0 - msq / kept[2] if kept[2] > 0 else 0.0
            wins = significant and gain >= MIN_HELD_OUT_GAIN
            rec_.update(p_value=p, gain=gain, beats=kept[0], won=wins)
            if wins:
                kept = (name, errs, msq)
        out[name] = rec_
    return kept[0], out


def refine_k(rec, num_threads: int = -1):
    """The focal length known and held (EXIF): keep the radial term ``k`` only where the photos
    support it, chosen as :func:`refine_focal` chooses (held-out points, :data:`HELD_FOCAL_CANDIDATES`).
    A phone's or compact camera's EXIF gives the focal length, not the lens's distortion.

    Returns ``(reconstruction, report)``: ``rec`` itself when k is not kept (the model as mapped),
    else a new model with k refined; the report as refine_focal's (``chosen`` "fixed" or "k",
    ``candidates``, ``held_out_points``, ``k_kept``, ``distortion_k``, ``focal_px``), with
    ``focal_held`` true and no ``determination`` (the focal length is not estimated)."""
    cam = _only_camera(rec)
    f_idx, k_idx = list(cam.focal_length_idxs()), list(cam.extra_params_idxs())
    focal = float(np.mean([cam.params[i] for i in f_idx]))
    report = {"focal_held": True, "start_focal_px": focal, "focal_px": focal,
              "error_start_px": float(rec.compute_mean_reprojection_error()), "candidates": {}}
    held = held_out_points(rec, HOLDOUT_EVERY) if k_idx else {}
    chosen = "fixed"
    if held:
        chosen, report["candidates"] = _choose(rec, list(HELD_FOCAL_CANDIDATES), HELD_FOCAL_CANDIDATES, held,
                                               num_threads, f_idx, k_idx)
    out = rec if chosen == "fixed" else _fit(rec, HELD_FOCAL_CANDIDATES[chosen], num_threads)
    cam = _only_camera(out)
    report.update(held_out_points=len(held), chosen=chosen, k_kept=chosen == "k",
                  k_candidate=report["candidates"].get("k", {}).get("k"),
                  distortion_k=float(cam.params[k_idx[0]]) if k_idx else 0.0,
                  error_k_px=float(out.compute_mean_reprojection_error()) if chosen == "k" else None)
    log.info("focal length held at %.1f px; k %s on %d held-out points (k %.4f)", focal,
             "kept" if chosen == "k" else "not supported", len(held), report["distortion_k"])
    return out, report


def refine_focal(rec, num_threads: int = -1, refine_k: bool = True):
    """Refine the shared camera's focal length, and its radial term ``k`` where the photos support
    it, on a mapped model.

    The parameter set is chosen by what the photos support, not by a rule: one 3D point in
    :data:`HOLDOUT_EVERY` (with three or more observations) is held out; each candidate of
    :data:`CANDIDATES` (focal length alone; then ``k`` alone; then focal length and ``k`` jointly)
    is bundle-adjusted on the rest and scored per held-out point by :func:`held_out_errors`; going
    through them in that order, a candidate replaces the one kept so far only when it beats it by
    :func:`better` (a paired Wilcoxon signed-rank test at :data:`TEST_ALPHA`) and lowers the held-out
    mean squared error by :data:`MIN_HELD_OUT_GAIN`; the one kept is then adjusted on the whole model. Without ``k`` in the camera model (or ``refine_k`` false) only the focal length is refined.

    Returns ``(reconstruction, report)``: the refined model (a new object) and what happened:
    ``start_focal_px``, ``focal_px``, ``distortion_k``, ``chosen``, ``candidates`` (per candidate:
    the median ``held_out_px``, ``held_out_mean_sq_px2``, ``focal_px``, ``k``, and but for the first
    the test's ``p_value`` and the mean squared error's ``gain`` against the candidate it was compared
    with, ``beats``, and whether it ``won``),
    ``held_out_points``, ``k_candidate`` (k of the chosen candidate, or of the last one tried when
    none refining k was chosen; None when none was tried), ``k_kept``, and the mean reprojection
    errors ``error_start_px``, ``error_focal_px`` (focal length alone, whole model) and
    ``error_k_px`` (the chosen model's, when it refines ``k``), and ``determination``: how well the
    photos fix the focal length (:func:`focal_determination`).
    """
    cam = _only_camera(rec)
    f_idx = list(cam.focal_length_idxs())
    k_idx = list(cam.extra_params_idxs())
    start = float(np.mean([cam.params[i] for i in f_idx]))
    report = {"start_focal_px": start, "error_start_px": float(rec.compute_mean_reprojection_error())}
    names = list(CANDIDATES) if (refine_k and k_idx) else ["focal"]
    held = held_out_points(rec, HOLDOUT_EVERY) if len(names) > 1 else {}
    chosen = "focal"
    report["candidates"] = {}
    if len(names) > 1 and held:
        chosen, report["candidates"] = _choose(rec, names, CANDIDATES, held, num_threads, f_idx, k_idx)
    report["held_out_points"] = len(held)
    focal_only = _fit(rec, CANDIDATES["focal"], num_threads)
    report["error_focal_px"] = float(focal_only.compute_mean_reprojection_error())
    out = focal_only if chosen == "focal" else _fit(rec, CANDIDATES[chosen], num_threads)
    tried_k = [n for n in report["candidates"] if n != "focal"]
    report["k_candidate"] = (report["candidates"][chosen if chosen != "focal" else tried_k[-1]]["k"]
                             if tried_k else None)
    report["k_kept"] = chosen != "focal"
    report["error_k_px"] = float(out.compute_mean_reprojection_error()) if report["k_kept"] else None
    report["chosen"] = chosen
    cam = _only_camera(out)
    report["focal_px"] = float(np.mean([cam.params[i] for i in f_idx]))
    report["distortion_k"] = float(cam.params[k_idx[0]]) if k_idx else 0.0
    report["determination"] = focal_determination(out, num_threads)
    log.info("intrinsics refined by bundle adjustment (%s, chosen on %d held-out points): focal length %.1f -> "
             "%.1f px (%+.1f %%), k %.4f; reprojection error %.3f -> %.3f px", chosen, len(held), start,
             report["focal_px"], 100 * (report["focal_px"] / start - 1), report["distortion_k"],
             report["error_start_px"], float(out.compute_mean_reprojection_error()))
    return out, report
