"""Fruit masks for photos whose background is not a clean sheet, seeded by structure from motion.

On a table, in a cluttered room or over a turntable, the photo's border says nothing about the
pixels next to the berry, so ``masks.segment`` (a backdrop fitted to the border) cannot work. The
background is, however, what helps SfM register the photos: so ``--background scene`` registers
the photos unmasked first (``sfm.run_sfm`` with whole-frame masks), and then segments each photo
with what the sparse model knows:

1. **The object** is the cluster of sparse points the cameras orbit: the point closest to every
   optical axis (least squares), then the points within a radius that starts at what the photos
   can frame (the shorter half-side of the image at the median camera distance) and shrinks to
   1.6 x the median distance of the points inside it, twice, re-centred on their median. A berry
   on picks is ~6 cm above its turntable; the table, the clutter and the picks' feet fall outside.
2. **Seeds per photo**: the keypoints observed in that photo whose 3D point is in the cluster are
   sure foreground; keypoints of points beyond ``BACKGROUND_RADIUS`` x the cluster radius, and the
   image border, are sure background (an observation is where the point is *seen*, so a table
   point hidden behind the berry seeds nothing). The convex hull of the foreground seeds, grown
   by a fraction of its size, is "probably foreground"; the rest "probably background".
3. **GrabCut** (``cv2.grabCut``, mask initialisation: colour GMMs and a graph cut) on a crop
   around the hull, then the picks are removed as for a sheet (``masks.remove_picks``: an opening
   sized to the fruit, the component that holds the seeds, grown back onto the outline).

4. **Across views**: every mask is cut to the visual hull of all the masks (``visual_hull`` with
   ``dense_surface.auto_outlier_views``: one bad mask carves nothing) projected back and grown by
   a few pixels. GrabCut sometimes takes in a flat-coloured patch of the background that touches
   the berry's outline and carries no keypoint; the other photos see another background there,
   so the hull does not hold it. When the hull cuts a median of more than 3 % off each mask the
   cameras and the masks contradict each other (a focal length far off, say): add-berry stops
   there, before the surface, with an error naming the remedies. The cut per photo is in
   ``qa/qa.json: masks.consensus``.

A photo's ``masks/<stem>.png`` still overrides (``masks.read_manual_mask``); a photo that did not
register has no seeds and gets an empty mask (it is not used downstream).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from photogrammetry.cameras import Camera
from photogrammetry.masks import read_manual_mask, read_rgb, remove_picks
from straw3d.errors import InputError

log = logging.getLogger(__name__)

# Keypoints of points farther than this many cluster radii from its centre seed the background:
# the berry's tip reaches ~1.3 radii (an elongated fruit), its picks' feet and turntable ~3.
BACKGROUND_RADIUS = 2.0
# The fruit cannot leave the cluster's sphere grown by this much (its tip, points not found on it).
BOUND_RADIUS = 1.3
MIN_OBJECT_POINTS = 30  # fewer sparse points on the object than this: not enough to seed masks
CONSENSUS_RESOLUTION = 64  # voxels along the sphere's box for agree_across_views
CONSENSUS_SLACK_PX = 3
# Above this median cut the cameras and the masks contradict each other (add-berry stops). Measured (benchmarks/backgrounds_bench.py,
# "consensus"): rig table 0.05 %, clutter 0.0 % (photo_010's bad mask: 30 %); the temple with its
# focal length held at the 768 px no-EXIF start (calibrated: 1523 px) 5.2 %.
CONSENSUS_MAX_MEDIAN_CUT = 0.03
MIN_SEEDS_PER_PHOTO = 6
HULL_GROWTH = 0.15  # the "probably foreground" hull grows by this fraction of its equivalent diameter
GRABCUT_ITERATIONS = 3
GRABCUT_MAX_PIXELS = 60_000  # larger crops are cut at a lower resolution, then upsampled
CROP_MARGIN = 0.3  # the crop around the loose hull, as a fraction of its larger side


@dataclass
class ObjectCluster:
    centre: np.ndarray  # SfM frame
    radius: float
    inside: np.ndarray  # bool per sparse point: on the object
    far: np.ndarray  # bool per sparse point: surely background
    camera_distance: float  # median distance of the cameras from the centre

    def summary(self) -> dict:
        return {"centre": self.centre.tolist(), "radius": float(self.radius),
                "object_points": int(self.inside.sum()), "background_points": int(self.far.sum()),
                "points": int(len(self.inside)), "camera_distance": float(self.camera_distance)}


def closest_point_to_axes(cams: list[Camera]) -> np.ndarray:
    """The point nearest (least squares) to every camera's optical axis: what the cameras orbit."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c in cams:
        d = c.R[2] / np.linalg.norm(c.R[2])
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c.centre
    return np.linalg.lstsq(A, b, rcond=None)[0]


def object_cluster(cams: list[Camera], points: np.ndarray, shrink: float = 1.6,
                   background_radius: float = BACKGROUND_RADIUS) -> ObjectCluster:
    """The sparse points on the object the cameras orbit (see the module docstring)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    centre = closest_point_to_axes(cams)
    dist_cam = float(np.median([np.linalg.norm(c.centre - centre) for c in cams]))
    c0 = cams[0]
    # What a photo can frame at the object: half the shorter side at the median distance.
    radius = dist_cam * 0.5 * min(c0.width, c0.height) / float(c0.K[0, 0])
    for _ in range(2):
        d = np.linalg.norm(pts - centre, axis=1)
        near = d < radius
        if near.sum() < MIN_OBJECT_POINTS:
            break
        centre = np.median(pts[near], axis=0)
        d = np.linalg.norm(pts - centre, axis=1)
        radius = min(radius, shrink * float(np.median(d[d < radius])))
    d = np.linalg.norm(pts - centre, axis=1)
    return ObjectCluster(centre=centre, radius=radius, inside=d < radius, far=d > background_radius * radius,
                         camera_distance=dist_cam)


def observations_by_photo(model_dir) -> dict:
    """Photo name -> (pixels (N, 2) in Straw3D pixel centres, sparse point ids (N,)) of the
    keypoints that have a 3D point, and the model's point ids -> xyz."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(model_dir))
    obs = {}
    for image_id in rec.reg_image_ids():
        im = rec.image(image_id)
        uv, ids = [], []
        for p2 in im.points2D:
            if p2.has_point3D():
                uv.append(np.asarray(p2.xy, float) - 0.5)  # COLMAP pixel centres are at +0.5
                ids.append(int(p2.point3D_id))
        obs[im.name] = (np.array(uv, float).reshape(-1, 2), np.array(ids, np.int64))
    pids = np.array(sorted(rec.points3D.keys()), np.int64)
    xyz = np.array([rec.points3D[int(q)].xyz for q in pids], float).reshape(-1, 3)
    rgb = np.array([rec.points3D[int(q)].color for q in pids], np.uint8).reshape(-1, 3)
    return obs, pids, xyz, rgb


def _inside(uv: np.ndarray, w: int, h: int) -> np.ndarray:
    uv = np.round(np.asarray(uv, float)).astype(int).reshape(-1, 2)
    return uv[(uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)]


def seeded_grabcut(rgb: np.ndarray, fg_uv: np.ndarray, bg_uv: np.ndarray, object_uv: np.ndarray | None = None,
                   bound: tuple[tuple[float, float], float] | None = None, refine: bool = True,
                   pick_fraction: float = 0.12) -> np.ndarray:
    """uint8 mask (255 = fruit) of one photo from its seeds.

    ``fg_uv`` / ``bg_uv``: pixels of keypoints seen on the object / on the background (sure);
    ``object_uv``: every object point projected into the photo, seen or not (its hull is where
    the fruit probably is: a point on the far side still projects inside the silhouette);
    ``bound``: ``((u, v), r)``, a disc the fruit cannot leave (the cluster's sphere projected),
    outside which is sure background. ``refine=False`` returns the hull without GrabCut (what the
    seeds alone give; the tests and the benchmark compare against it)."""
    h, w = rgb.shape[:2]
    fg, bg = _inside(fg_uv, w, h), _inside(bg_uv, w, h)
    obj = _inside(object_uv if object_uv is not None and len(object_uv) else fg_uv, w, h)
    hull_pts = cv2.convexHull(obj.astype(np.int32)).reshape(-1, 2)
    hull = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(hull, hull_pts, 255)
    if not refine:
        return hull
    area = max(1, int((hull > 0).sum()))
    grow = max(2, int(round(HULL_GROWTH * np.sqrt(4.0 * area / np.pi))))
    # A crop around the hull: GrabCut's colour models then see the berry's surroundings, not the
    # whole room; a large crop is cut at a lower resolution (GrabCut's time grows with its pixels).
    x0, y0, bw, bh = cv2.boundingRect(hull_pts)
    m = int(CROP_MARGIN * max(bw, bh)) + 2 * grow
    x0, y0, x1, y1 = max(0, x0 - m), max(0, y0 - m), min(w, x0 + bw + m), min(h, y0 + bh + m)
    sc = min(1.0, float(np.sqrt(GRABCUT_MAX_PIXELS / ((x1 - x0) * (y1 - y0)))))
    cw, ch = max(8, int(round((x1 - x0) * sc))), max(8, int(round((y1 - y0) * sc)))

    def to_crop(uv):
        q = np.round((np.asarray(uv, float).reshape(-1, 2) - [x0, y0]) * sc).astype(int)
        return q[(q[:, 0] >= 0) & (q[:, 0] < cw) & (q[:, 1] >= 0) & (q[:, 1] < ch)]

    loose = np.zeros((ch, cw), np.uint8)
    cv2.fillConvexPoly(loose, ((hull_pts - [x0, y0]) * sc).round().astype(np.int32), 255)
    g = max(1, int(round(grow * sc)))
    loose = cv2.dilate(loose, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1, 2 * g + 1)))
    gc = np.full((ch, cw), cv2.GC_PR_BGD, np.uint8)
    gc[loose > 0] = cv2.GC_PR_FGD
    if bound is not None:
        disc = np.zeros((ch, cw), np.uint8)
        cu, cv_ = (np.asarray(bound[0]) - [x0, y0]) * sc
        cv2.circle(disc, (int(round(cu)), int(round(cv_))), int(round(bound[1] * sc)), 255, -1)
        gc[disc == 0] = cv2.GC_BGD
    # The crop's edges (the image border where the crop reaches it) are background.
    gc[:1], gc[-1:], gc[:, :1], gc[:, -1:] = cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD
    q = to_crop(bg)
    gc[q[:, 1], q[:, 0]] = cv2.GC_BGD
    q = to_crop(fg)
    gc[q[:, 1], q[:, 0]] = cv2.GC_FGD
    img = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2BGR)
    if sc < 1.0:
        img = cv2.resize(img, (cw, ch), interpolation=cv2.INTER_AREA)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)  # GrabCut's GMM initialisation draws from OpenCV's RNG: make it the same every run
    cv2.grabCut(img, gc, None, bgd, fgd, GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
    cut = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.float32)
    if sc < 1.0:
        cut = cv2.resize(cut, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    out = np.zeros((h, w), np.uint8)
    out[y0:y1, x0:x1] = np.where(cut > 0.5, 255, 0).astype(np.uint8)
    return remove_picks(out, pick_fraction, keep=fg)


def projected_sphere(cam: Camera, centre: np.ndarray, radius: float) -> tuple[tuple[float, float], float]:
    """A disc (centre pixel, radius px) containing the image of a sphere (a slight overestimate
    off-axis)."""
    uv, z = cam.project(np.asarray(centre, float)[None])
    zc = max(float(z[0]), 1.5 * radius)
    r = float(cam.K[0, 0]) * radius / np.sqrt(max(zc * zc - radius * radius, 1e-12))
    return (float(uv[0, 0]), float(uv[0, 1])), r


def agree_across_views(masks: dict, cams: list[Camera], cluster: ObjectCluster,
                       slack_px: int = CONSENSUS_SLACK_PX) -> tuple[dict, dict]:
    """Each mask cut to what the other photos agree on: the visual hull of all the masks (a voxel
    survives outside up to ``auto_outlier_views`` of them, so one bad mask carves nothing), in the
    cluster's sphere, projected back into each photo and grown by ``slack_px``. A background patch
    that GrabCut took in beside the berry in one photo lies outside the other photos' masks, so
    the hull does not hold it. Returns the masks and a report (median and largest cut, applied)."""
    from photogrammetry.rig_capture import true_silhouette
    from photogrammetry.dense_surface import auto_outlier_views
    from photogrammetry.visual_hull import visual_hull

    names = [c.name for c in cams if c.name in masks and masks[c.name].any()]
    if len(names) < 8:
        return masks, {"applied": False, "reason": "fewer than 8 masks"}
    by = {c.name: c for c in cams}
    r = BACKGROUND_RADIUS * cluster.radius  # what the seeds call background bounds the object
    bbox = np.stack([cluster.centre - r, cluster.centre + r])
    try:
        hull = visual_hull([masks[n] > 0 for n in names], [by[n] for n in names], bbox=bbox,
                           resolution=CONSENSUS_RESOLUTION, coarse_resolution=24,
                           outlier_views=auto_outlier_views(len(names)))
    except (InputError, ValueError, RuntimeError):  # nothing agreed on: keep the masks as they are
        return masks, {"applied": False, "reason": "empty visual hull"}
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * slack_px + 1, 2 * slack_px + 1))
    out, cut = dict(masks), []
    for n in names:
        sil = cv2.dilate(true_silhouette(by[n], hull.vertices, hull.faces), grow)
        out[n] = cv2.bitwise_and(masks[n], sil)
        cut.append(1.0 - (out[n] > 0).sum() / max(1, (masks[n] > 0).sum()))
    # A few photos lose a patch; when most lose a slice, the cameras (not the masks) disagree --
    # a wrong focal length, say -- and the hull would cut the berry: the masks come back uncut with
    # the reason, and scene_masks stops there (CONSENSUS_MAX_MEDIAN_CUT) rather than carve from them.
    report = {"median_cut": float(np.median(cut)), "max_cut": float(np.max(cut)),
              "max_cut_photo": names[int(np.argmax(cut))], "applied": True,
              "per_photo_cut": {n: round(float(c), 5) for n, c in zip(names, cut)}}
    if float(np.median(cut)) > CONSENSUS_MAX_MEDIAN_CUT:
        return masks, {**report, "applied": False, "reason": "the cameras disagree"}
    return out, report


def _named(berry_id: str, e: InputError) -> InputError:
    """"berry 'id': <folder>: ...": add-berry's steps then rewrite it as "berry 'id', step: ..."."""
    e.args = (f"berry '{berry_id}': {e.args[0]}",)
    return e


def compute_scene_masks(photo_paths: list[Path], cams: list[Camera], model_dir, out_dir, berry_id: str = "?",
                        refine: bool = True, min_object_points: int = MIN_OBJECT_POINTS,
                        min_seeds_per_photo: int = MIN_SEEDS_PER_PHOTO, consensus: bool = True) -> dict:
    """Write ``out_dir/<photo name>.png`` for every photo; returns per-photo stats, the object
    cluster and its points (``object_points``, ``object_colors``: what the scale step centres on).

    Raises :class:`InputError` naming the berry and the photos when the sparse model has too few
    points on the object to seed the masks.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    obs, pids, xyz, rgb_pts = observations_by_photo(model_dir)
    cluster = object_cluster(cams, xyz)
    folder = photo_paths[0].parent if photo_paths else Path(".")
    hint = (f"give masks in {folder / 'masks'}/ (255 = fruit), or pass --background white|black if the photos "
            f"are on a plain sheet")
    if int(cluster.inside.sum()) < min_object_points:
        raise _named(berry_id, InputError(folder, f"only {int(cluster.inside.sum())} of {len(xyz)} sparse points "
                         f"lie on the object the cameras orbit (need {min_object_points}) to seed its masks "
                         f"(--background scene); {hint}"))
    index = {int(q): i for i, q in enumerate(pids)}
    cams_by_name = {c.name: c for c in cams}
    obj_xyz = xyz[cluster.inside]
    stats, weak, auto, manual_masks = {}, [], {}, {}
    for p in photo_paths:
        m = read_manual_mask(p)
        if m is not None:
            stats[p.name] = {"source": "manual", "fruit_fraction": float((m > 0).mean())}
            cv2.imwrite(str(out_dir / (p.name + ".png")), m)
            manual_masks[p.name] = m
            continue
        if p.name not in obs:
            m = np.zeros(read_rgb(p).shape[:2], np.uint8)
            stats[p.name] = {"source": "auto:scene", "fruit_fraction": 0.0, "registered": False}
            cv2.imwrite(str(out_dir / (p.name + ".png")), m)
            continue
        uv, ids = obs[p.name]
        rows = np.array([index[int(q)] for q in ids], int)
        fg_uv, bg_uv = uv[cluster.inside[rows]], uv[cluster.far[rows]]
        if len(fg_uv) < min_seeds_per_photo:
            weak.append((p.name, len(fg_uv)))
            m = np.zeros(read_rgb(p).shape[:2], np.uint8)
        else:
            cam = cams_by_name[p.name]
            obj_uv, z = cam.project(obj_xyz)
            bound = projected_sphere(cam, cluster.centre, BOUND_RADIUS * cluster.radius)
            m = seeded_grabcut(read_rgb(p), fg_uv, bg_uv, obj_uv[z > 0], bound, refine=refine)
            auto[p.name] = m
        stats[p.name] = {"source": "auto:scene", "fruit_fraction": float((m > 0).mean()),
                         "foreground_seeds": int(len(fg_uv)), "background_seeds": int(len(bg_uv))}
        cv2.imwrite(str(out_dir / (p.name + ".png")), m)
    consensus_report = None
    if consensus and refine and auto:
        agreed, consensus_report = agree_across_views({**manual_masks, **auto}, cams, cluster)
        if consensus_report.get("reason") == "the cameras disagree":
            # Most masks lose a slice to the others' hull: the cameras and the masks contradict each
            # other, and a surface carved from them would lose part of the fruit. Stop here, before
            # the surface, with the masks written (kept in --keep-work's masks/).
            raise _named(berry_id, InputError(folder, (
                f"the masks' visual hull cuts a median {100 * consensus_report['median_cut']:.1f} % off each "
                f"mask (over {100 * CONSENSUS_MAX_MEDIAN_CUT:.0f} %; most: {consensus_report['max_cut_photo']}, "
                f"{100 * consensus_report['max_cut']:.1f} %): the cameras contradict the masks, and a surface "
                f"carved from them would lose part of the fruit. Most often the cameras are off: give the lens's "
                f"focal length (--focal-px F --intrinsics fixed) or put the ChArUco board in view (--board); if "
                f"the masks are wrong instead, {hint}")))
        for n in auto:
            stats[n]["fruit_fraction_before_consensus"] = stats[n]["fruit_fraction"]
            stats[n]["fruit_fraction"] = float((agreed[n] > 0).mean())
            cv2.imwrite(str(out_dir / (n + ".png")), agreed[n])
    if len(weak) > 0.3 * len(obs):
        names = ", ".join(f"{n} ({k})" for n, k in weak[:5]) + (" ..." if len(weak) > 5 else "")
        raise _named(berry_id, InputError(folder, f"{len(weak)} of {len(obs)} registered photos see fewer than "
                                          f"{min_seeds_per_photo} sparse points of the object (--background scene): "
                                          f"{names}; {hint}"))
    log.info("berry %s: scene masks from %d object points (radius %.3g of a camera distance %.3g)", berry_id,
             int(cluster.inside.sum()), cluster.radius, cluster.camera_distance)
    return {"photos": stats, "background": "scene", "cluster": cluster.summary(), "consensus": consensus_report,
            "object_points": xyz[cluster.inside], "object_colors": rgb_pts[cluster.inside],
            "weak": [n for n, _ in weak]}


def whole_frame_masks(photo_paths: list[Path], out_dir) -> None:
    """Masks that keep every pixel: SfM then matches the background too, which is what registers
    photos on a table or in a room."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for p in photo_paths:
        h, w = read_rgb(p).shape[:2]
        cv2.imwrite(str(out_dir / (p.name + ".png")), np.full((h, w), 255, np.uint8))

