"""The plain baseline: pycolmap with its defaults on the unmasked photos, scored beside Straw3D's
model on the same held-out points (issue 23, item 3).

Straw3D's structure from motion changes a great deal about COLMAP's defaults (masks, a lower SIFT
peak threshold, intrinsics held during mapping, retried mappings, a second matching, the turntable
prior). Each change was measured, but on some captures, so every capture is also reconstructed the
plain way -- ``pycolmap.extract_features`` / ``match_exhaustive`` (``match_sequential`` over
:data:`photogrammetry.sfm.EXHAUSTIVE_MAX_PHOTOS` photos) / ``incremental_mapping`` with their
default options, the photos as given, but for three things: SIFT keeps at most as many features
per photo as Straw3D's own pass (``SfmOptions.max_num_features``; COLMAP's default is 8192), because
exhaustive matching costs features^2 per pair and 80 phone photos at 8192 would take far longer
than the reconstruction itself; one camera for all photos (``CameraMode.SINGLE``, as Straw3D's pass:
COLMAP's default is one per distinct EXIF, which for photos without EXIF is the same); and SIFT on
the CPU (``Device.cpu``), so that the result does not depend on the machine having a GPU. The two
are compared where they can be compared fairly:

* one 3D point in :data:`photogrammetry.intrinsics.HOLDOUT_EVERY` of Straw3D's model (seen by at
  least three photos both models registered) is held out and Straw3D's model is bundle-adjusted
  without it (intrinsics held);
* each held-out point is triangulated with each model's cameras from its observations and
  reprojected (:func:`photogrammetry.intrinsics.held_out_errors`): the per-point RMS error says how
  well each model's cameras predict image points their own adjustment did not use. The plain model
  never used these tracks, though its own features may have found some of the same image points
  (which can only favour it);
* the plain model wins when it beats Straw3D's model on the held-out points by a one-sided
  Wilcoxon signed-rank test at :data:`photogrammetry.intrinsics.TEST_ALPHA`, whatever either
  registered (more accurate cameras on fewer photos are still more accurate cameras: the case the
  issue found on hand-held phone frames, plain 13/20 at 0.19 deg against 20/20 at 1.02 deg);
* with fewer than 10 such points (the two models share too few photos) there is no verdict:
  ``winner`` is ``"none"`` and ``why`` says so -- the photos registered alone would say nothing
  about accuracy.

With ``num_threads`` other than 1, COLMAP's multi-threaded matching and mapping make either model,
and so the figures (not usually the verdict), vary from run to run.

``qa/qa.json: baseline`` records both models' registered photos, the held-out errors and the
verdict. The model kept is Straw3D's either way; a capture where the plain pass wins is logged as
a warning and put in QA's warnings: a case docs/photogrammetry.md should explain.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

import numpy as np

from photogrammetry.intrinsics import (HOLDOUT_EVERY, TEST_ALPHA, better, bundle_adjust, capped, held_out_errors,
                                       held_out_points, pycolmap_copy)

log = logging.getLogger(__name__)


def plain_reconstruction(root: Path, names: list[str], work: Path, seed: int, num_threads: int,
                         exhaustive_max: int, max_num_features: int):
    """pycolmap with its defaults on the photos ``names`` of ``root`` (no masks; at most
    ``max_num_features`` SIFT features per photo): the model registering most photos, or None. Its
    files go to ``work`` (replaced)."""
    import pycolmap

    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    db = work / "database.db"
    pycolmap.set_random_seed(int(seed))
    extract = pycolmap.FeatureExtractionOptions()
    extract.num_threads = int(num_threads)
    extract.sift.max_num_features = min(int(max_num_features), extract.sift.max_num_features)
    pycolmap.extract_features(db, root, image_names=list(names), camera_mode=pycolmap.CameraMode.SINGLE,
                              extraction_options=extract, device=pycolmap.Device.cpu)
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = int(num_threads)
    if len(names) <= exhaustive_max:
        pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
    else:
        pycolmap.match_sequential(db, matching_options=match, device=pycolmap.Device.cpu)
    pipe = pycolmap.IncrementalPipelineOptions()
    pipe.num_threads = int(num_threads)
    pipe.random_seed = int(seed)
    sparse = work / "sparse"
    sparse.mkdir()
    models = pycolmap.incremental_mapping(db, root, sparse, options=pipe)
    if not models:
        return None
    return models[max(models, key=lambda k: models[k].num_reg_images())]


def compare_with_plain(ours, plain, num_threads: int = -1) -> dict:
    """Straw3D's mapped model ``ours`` against the plain one ``plain`` (or None) on held-out points
    of ``ours`` (module docstring). Returns the comparison as QA records it."""
    n_ours = int(ours.num_reg_images())
    n_plain = int(plain.num_reg_images()) if plain is not None else 0
    out = {"registered": n_ours, "plain_registered": n_plain, "held_out_points": 0, "held_out_px": None,
           "plain_held_out_px": None, "p_value": None, "winner": "straw3d"}
    if plain is None:
        out["why"] = "the plain pass found no model"
        return out
    plain_id = {im.name: int(iid) for iid, im in plain.images.items() if im.has_pose}
    name_of = {int(iid): im.name for iid, im in ours.images.items()}
    held = held_out_points(ours, HOLDOUT_EVERY)
    both = {pid: [(iid, xy) for iid, xy in obs if name_of[iid] in plain_id] for pid, obs in held.items()}
    both = {pid: obs for pid, obs in both.items() if len(obs) >= 3}
    out["held_out_points"] = len(both)
    if len(both) < 10:
        out["why"] = (f"the two models share too few photos to compare ({len(both)} held-out points seen by "
                      f"three or more photos both registered)")
        out["winner"] = "none"
        return out
    base = pycolmap_copy(ours)
    for pid in held:
        base.delete_point3D(pid)
    bundle_adjust(base, focal=False, extra=False, num_threads=num_threads)
    e_ours = held_out_errors(base, both)
    e_plain = held_out_errors(plain, {pid: [(plain_id[name_of[iid]], xy) for iid, xy in obs]
                                      for pid, obs in both.items()})
    wins, p = better(e_plain, e_ours, TEST_ALPHA)
    out.update(held_out_px=float(np.median(capped(e_ours))), plain_held_out_px=float(np.median(capped(e_plain))),
               p_value=p,
               winner="plain" if wins else "straw3d")
    out["why"] = (f"held-out points: median {out['held_out_px']:.3f} px (Straw3D) against "
                  f"{out['plain_held_out_px']:.3f} px (plain), one-sided Wilcoxon p = {p:.3g} for plain being better; "
                  f"registered {n_ours} against {n_plain}")
    return out


def run_baseline(photos, work: Path, ours, seed: int, num_threads: int, exhaustive_max: int, max_num_features: int,
                 berry_id: str) -> dict:
    """The plain pass on ``photos`` (a PhotoSet) and its comparison with ``ours``; seconds in
    ``seconds``. A plain model that wins is logged as a warning."""
    t = time.perf_counter()
    plain = plain_reconstruction(photos.root, photos.names, work, seed, num_threads, exhaustive_max, max_num_features)
    out = compare_with_plain(ours, plain, num_threads)
    out["seconds"] = time.perf_counter() - t
    log.info("berry %s: plain pycolmap baseline: %d/%d registered (Straw3D %d); winner %s", berry_id,
             out["plain_registered"], len(photos.names), out["registered"], out["winner"])
    if out["winner"] == "plain":
        out["warning"] = (f"berry {berry_id}: plain pycolmap (its defaults, unmasked photos) beat Straw3D's "
                          f"structure from motion on this capture ({out['why']}); Straw3D's model is kept. Check "
                          f"qa/sheet.png, and please report the capture: docs/photogrammetry.md, 'The plain baseline'")
        log.warning(out["warning"])
    return out
