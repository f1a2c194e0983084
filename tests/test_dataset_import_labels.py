"""Issue 21, items 2 and 3: ``--top``/``--tip`` are label names first, and a key point nobody
labelled is imported as absent (not an error), scored as such by ``evaluate`` and left out of the
training loss.

The files are written by tests/fixtures/annotations.py the way the greenhouse LabelMe files of
../shared/data/strawberrypose_greenhouse are (five points per berry labelled "1".."5", "2" the top
and "3" the tip, group_id null, both shape orders), on photos the fixture draws: no render, no
licensed data. Every key point is checked against the click it came from, moved back to the photo
through the sample's ``crop.A``.

Mutants each test was seen to fail on (applied one at a time, then reverted; see the report of
issue 21 for the list as run):
* the old ``KeypointMapping`` (a bare number is a 0-based index): the LabelMe, COCO numbered tests
  get label "3" for the top and "4" for the tip (tens of px off);
* a berry with one point missing dropped as before ("berry without both key points"): every
  absent-point import test stops with an InputError;
* an absent point written ``[0, 0, 0]`` (COCO's convention, a position in Straw3D's crops): the
  absent tests see numbers where null is required, and the loader test a finite key point;
* LabelMe's leftover points given only to berries that already have a point (the old
  ``found[j] and ...``): the berry whose tip was not labelled loses its top as well;
* ``evaluate`` scoring an absent point as error 0 (``nan_to_num``): the median and counts of e_tip
  and e_phi change;
* the heatmap loss without ``present``: the absent channel's logits change the loss.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from straw3d.cli import main
from straw3d.dataset.importers.build import import_annotations
from straw3d.dataset.manifest import load_manifest
from straw3d.dataset.torch_data import iter_samples
from straw3d.dataset.verify import verify_dataset
from straw3d.errors import InputError

from fixtures.annotations import write_coco_numbered, write_labelme_numbered, write_yolo_numbered

EXACT_PX = 1e-6   # LabelMe and COCO: float64 all the way
YOLO_PX = 0.01    # YOLO-pose: "%g" keeps 6 significant digits of the normalised coordinates


def _photo_point(meta, name) -> np.ndarray:
    """The crop's key point moved back to photo pixel-centre coordinates through crop.A."""
    A = np.asarray(meta["crop"]["A"])
    return (np.linalg.inv(A) @ [*meta["keypoints"][name][:2], 1.0])[:2]


def _by_photo(dataset) -> dict:
    out = {}
    for s in iter_samples(dataset):
        out.setdefault(s.meta["source"]["photo"], {})[s.meta["view_index"]] = s.meta
    return out


def _check_points(dataset, truth, corner: bool, tol: float, top="2", tip="3") -> int:
    """Every imported key point equals its berry's click of label ``top``/``tip``; absent ones are
    ``[null, null, 0]`` exactly where the truth has no such click. Returns the number checked."""
    metas = _by_photo(dataset)
    n = 0
    for photo, berries in truth.items():
        kept = [b for b in berries if top in b or tip in b]  # berries with neither are not imported
        assert sorted(metas[photo]) == list(range(len(kept))), (photo, sorted(metas[photo]))
        for i, clicks in enumerate(kept):
            meta = metas[photo][i]
            for name, label in (("top", top), ("tip", tip)):
                if label not in clicks:
                    assert meta["keypoints"][name] == [None, None, 0], (photo, i, name, meta["keypoints"][name])
                    assert meta["source"]["keypoints_px"][name] is None
                    continue
                want = np.asarray(clicks[label]) - (0.5 if corner else 0.0)  # LabelMe: canvas corner coords
                got = _photo_point(meta, name)
                assert np.linalg.norm(got - want) <= tol, (photo, i, name, got, want)
                n += 1
    return n


# ---- item 2: names first, indices written out --------------------------------------------------
def test_labelme_numbered_labels_are_names(tmp_path, capsys):
    """``--top 2 --tip 3`` on files whose points are labelled "1".."5" takes the points labelled 2
    and 3, exactly (the old reading as indices took "3" and "4" of every berry)."""
    truth = write_labelme_numbered(tmp_path / "lm")
    out = tmp_path / "by_label"
    assert main(["import-annotations", str(tmp_path / "lm"), "--format", "labelme", "--top", "2", "--tip", "3",
                 "--out", str(out)]) == 0
    assert verify_dataset(out) == []
    assert _check_points(out, truth, corner=True, tol=EXACT_PX) == 2 * 4
    assert load_manifest(out)["extra"]["n_absent"] == {"top": 0, "tip": 0}
    # The index spelling: the 2nd and 3rd point inside each berry in file order ("1" comes first).
    by_index = tmp_path / "by_index"
    import_annotations([tmp_path / "lm"], "labelme", "index:1", "index:2", by_index, progress=False)
    assert _check_points(by_index, truth, corner=True, tol=EXACT_PX) == 2 * 4
    capsys.readouterr()
    # --top 2 with index:N for the tip: one spelling for both, said so.
    assert main(["import-annotations", str(tmp_path / "lm"), "--format", "labelme", "--top", "2", "--tip", "index:2",
                 "--out", str(tmp_path / "mixed")]) == 2
    assert "both as point labels or both as indices (index:N)" in capsys.readouterr().err


def test_unknown_label_names_each_files_labels_and_the_option(tmp_path, capsys):
    write_labelme_numbered(tmp_path / "lm")
    out = tmp_path / "o"
    assert main(["import-annotations", str(tmp_path / "lm"), "--format", "labelme", "--top", "2", "--tip", "6",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and not out.exists()
    for needed in ("--tip", "unknown label mapping", "'6'", "field_a.json: ['1', '2', '3', '4', '5']",
                   "field_b.json: ['1', '2', '3', '4', '5']", "--tip index:6", "e.g. --tip 1"):
        assert needed in err, (needed, err)
    with pytest.raises(InputError, match=r"--top .index:two.: an index is written index:N with N a 0-based "
                                         r"whole number, e.g. --top index:0"):
        import_annotations([tmp_path / "lm"], "labelme", "index:two", "3", out, progress=False)


def test_coco_numbered_names_first_and_explicit_index(tmp_path):
    """A COCO category whose key points are named "1".."5": a number is the name; index:N the
    N-th name; a number that is no name is refused with the index spelling, never guessed."""
    ann = tmp_path / "coco" / "annotations.json"
    truth = write_coco_numbered(ann)
    import_annotations([ann], "coco", "2", "3", tmp_path / "by_name", progress=False)
    assert _check_points(tmp_path / "by_name", truth, corner=False, tol=EXACT_PX) == 2 * 4
    import_annotations([ann], "coco", "index:1", "index:2", tmp_path / "by_index", progress=False)
    assert _check_points(tmp_path / "by_index", truth, corner=False, tol=EXACT_PX) == 2 * 4
    with pytest.raises(InputError) as e:
        import_annotations([ann], "coco", "7", "3", tmp_path / "o", progress=False)
    msg = str(e.value)
    assert "unknown label mapping" in msg and "['1', '2', '3', '4', '5']" in msg and "--top index:N" in msg, msg
    assert not (tmp_path / "o").exists()


def test_yolo_bare_number_stays_an_index(tmp_path):
    """YOLO-pose points have no names: ``--top 1`` is index 1 (Ultralytics' order), as is index:1."""
    truth = write_yolo_numbered(tmp_path / "y")
    for top, tip, out in (("1", "2", "bare"), ("index:1", "index:2", "spelled")):
        import_annotations([tmp_path / "y" / "data.yaml"], "yolo", top, tip, tmp_path / out, progress=False)
        assert _check_points(tmp_path / out, truth, corner=False, tol=YOLO_PX) == 2 * 4


# ---- item 3: a point nobody labelled is absent -------------------------------------------------
def test_labelme_berry_without_tip_is_imported_with_the_tip_absent(tmp_path, capsys):
    """field_a's second berry has no point "3" (its tip): it is imported, tip absent; a berry with
    neither "2" nor "3" is still a problem (stops, or skipped with --skip-bad)."""
    truth = write_labelme_numbered(tmp_path / "lm", drop={"field_a.png": [(1, "3")]})
    out = tmp_path / "out"
    assert main(["import-annotations", str(tmp_path / "lm"), "--format", "labelme", "--top", "2", "--tip", "3",
                 "--out", str(out)]) == 0
    assert "not labelled, imported as absent (manifest.json extra.n_absent): 1 tip" in capsys.readouterr().out
    assert verify_dataset(out) == []
    assert _check_points(out, truth, corner=True, tol=EXACT_PX) == 2 * 4 - 1
    m = load_manifest(out)
    assert m["n_samples"] == 4 and m["extra"]["n_absent"] == {"top": 0, "tip": 1} and m["extra"]["n_skipped"] == 0
    assert _by_photo(out)["field_a.png"][1]["keypoints"]["tip"] == [None, None, 0]

    none = write_labelme_numbered(tmp_path / "lm2", drop={"field_b.png": [(0, "2"), (0, "3")]})
    with pytest.raises(InputError, match=r"berry without key points: no '2' or '3' point inside it"):
        import_annotations([tmp_path / "lm2"], "labelme", "2", "3", tmp_path / "o2", progress=False)
    res = import_annotations([tmp_path / "lm2"], "labelme", "2", "3", tmp_path / "o2", skip_bad=True, progress=False)
    assert res["n_samples"] == 3 and len(res["skipped"]) == 1 and res["n_absent"] == {"top": 0, "tip": 0}
    assert _check_points(tmp_path / "o2", none, corner=True, tol=EXACT_PX) == 2 * 3


def test_yolo_v0_point_is_imported_absent(tmp_path):
    truth = write_yolo_numbered(tmp_path / "y", unlabelled={"field_b.png": [(0, "3")]})
    res = import_annotations([tmp_path / "y" / "data.yaml"], "yolo", "1", "2", tmp_path / "o", progress=False)
    assert res["n_samples"] == 4 and res["n_absent"] == {"top": 0, "tip": 1} and not res["skipped"]
    assert verify_dataset(tmp_path / "o") == []
    assert _check_points(tmp_path / "o", truth, corner=False, tol=YOLO_PX) == 2 * 4 - 1
    # Both points v = 0: a berry with no key point, a problem.
    write_yolo_numbered(tmp_path / "y2", unlabelled={"field_b.png": [(0, "2"), (0, "3")]})
    with pytest.raises(InputError, match=r"line 1: berry without key points"):
        import_annotations([tmp_path / "y2" / "data.yaml"], "yolo", "1", "2", tmp_path / "o2", progress=False)


def test_coco_v0_point_is_imported_absent_and_exports_as_unlabelled(tmp_path):
    from straw3d.dataset.coco import export_coco

    ann = tmp_path / "coco" / "annotations.json"
    truth = write_coco_numbered(ann, unlabelled={"field_a.png": [(0, "2")]})
    res = import_annotations([ann], "coco", "2", "3", tmp_path / "o", progress=False)
    assert res["n_samples"] == 4 and res["n_absent"] == {"top": 1, "tip": 0} and not res["skipped"]
    assert verify_dataset(tmp_path / "o") == []
    assert _check_points(tmp_path / "o", truth, corner=False, tol=EXACT_PX) == 2 * 4 - 1
    # export-coco writes it as COCO's "not labelled", and it imports back as absent.
    doc = json.loads(export_coco(tmp_path / "o", tmp_path / "re" / "a.json", progress=False).read_text())
    flags = sorted((a["keypoints"][2::3], a["num_keypoints"]) for a in doc["annotations"])
    assert flags == [([0, 2], 1)] + [([2, 2], 2)] * 3, flags
    assert import_annotations([tmp_path / "re" / "a.json"], "coco", "top", "tip", tmp_path / "back",
                              progress=False)["n_absent"] == {"top": 1, "tip": 0}


def test_verify_refuses_malformed_absent_points(tmp_path):
    from straw3d.dataset.verify import check_keypoints_only_sample

    write_labelme_numbered(tmp_path / "lm", drop={"field_a.png": [(1, "3")]})
    import_annotations([tmp_path / "lm"], "labelme", "2", "3", tmp_path / "o", progress=False)
    s = next(s for s in iter_samples(tmp_path / "o") if s.meta["keypoints"]["tip"][0] is None)
    assert check_keypoints_only_sample(s) == []
    s.meta["source"]["keypoints_px"]["tip"] = [1.0, 2.0]
    assert any("absent but source.keypoints_px.tip" in p for p in check_keypoints_only_sample(s))
    s.meta["source"]["keypoints_px"]["tip"] = None
    s.meta["keypoints"]["top"] = [None, None, 0]
    s.meta["source"]["keypoints_px"]["top"] = None
    assert any("both top and tip are absent" in p for p in check_keypoints_only_sample(s))
    s.meta["keypoints"]["top"] = [None, None, 1]  # "absent but visible" is not a key point at all
    assert any("keypoints.top [None, None, 1] is not [u, v, visible 0/1]" in p for p in check_keypoints_only_sample(s))


def test_loader_and_losses_leave_an_absent_point_out(tmp_path):
    """The loader gives NaN (never a position) and present 0; the heatmap target of that point is
    zero and neither loss depends on that channel's logits."""
    from straw3d.dataset.torch_data import encode_sample, sample_targets
    from straw3d.train.heatmaps import HeatmapTargets
    from straw3d.train.hourglass import heatmap_loss, visibility_loss

    write_labelme_numbered(tmp_path / "lm", drop={"field_a.png": [(1, "3")]})
    import_annotations([tmp_path / "lm"], "labelme", "2", "3", tmp_path / "o", progress=False)
    s = next(s for s in iter_samples(tmp_path / "o") if s.meta["keypoints"]["tip"][0] is None)
    t = sample_targets(s)
    assert np.isfinite(t["keypoints"][0]).all() and np.isnan(t["keypoints"][1]).all()
    assert t["present"].tolist() == [1.0, 0.0] and t["visible"][1] == 0.0
    item = encode_sample(s, 64, HeatmapTargets(16, 0.5))
    hm = item["heatmaps"]
    assert torch.isfinite(hm).all() and float(hm[1].abs().max()) == 0.0 and float(hm[0].max()) > 0.5

    target = hm[None].repeat(2, 1, 1, 1)
    present = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    logits = torch.randn(2, 2, 16, 16, generator=torch.Generator().manual_seed(0), requires_grad=True)
    loss = heatmap_loss([logits], target, present)
    assert torch.isfinite(loss)
    loss.backward()
    assert float(logits.grad[0, 1].abs().max()) == 0.0 and float(logits.grad[0, 0].abs().max()) > 0
    other = logits.detach().clone()
    other[0, 1] += 5.0  # whatever is predicted for the absent point
    assert torch.equal(heatmap_loss([other], target, present), loss.detach())
    # Every point present: exactly the loss as it was (rendered datasets train as before).
    full = torch.ones(2, 2)
    assert torch.equal(heatmap_loss([logits.detach()], target, full), heatmap_loss([logits.detach()], target))
    vis_logits = torch.tensor([[0.3, -2.0], [1.0, 0.5]])
    vis = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    moved = vis_logits.clone()
    moved[0, 1] = 4.0
    assert torch.equal(visibility_loss(vis_logits, vis, present), visibility_loss(moved, vis, present))


# ---- evaluate ----------------------------------------------------------------------------------
def _renamed_labelme(src, dst, tag: str) -> None:
    """The same LabelMe files with other photo names (other photo ids: a test set no run trained on)."""
    dst.mkdir(parents=True)
    for f in sorted(src.glob("*.json")):
        doc = json.loads(f.read_text())
        doc["imagePath"] = doc["imagePath"].replace("field_", f"{tag}_")
        (dst / f.name.replace("field_", f"{tag}_")).write_text(json.dumps(doc))


def test_evaluate_leaves_absent_points_out_and_counts_them(tmp_path, capsys):
    """A tiny key point run trained on an imported set with an absent tip (the loss stays finite),
    scored on another imported set with an absent tip and an absent top: e_top and e_tip are over
    the points that are there, e_phi over the views with both, and the report says how many were
    left out."""
    from fixtures.train import TINY_KEYPOINTS
    from straw3d.dataset.splits import write_splits

    torch.set_num_threads(2)
    write_labelme_numbered(tmp_path / "lm_train", drop={"field_a.png": [(1, "3")]})
    train_set = tmp_path / "train_set"
    import_annotations([tmp_path / "lm_train"], "labelme", "2", "3", train_set, progress=False)
    write_splits(train_set, k=2, seed=0)
    run = tmp_path / "run"
    sets = [f"{k}={v}" for k, v in dict(TINY_KEYPOINTS, epochs=2, batch_size=2).items()]
    assert main(["train", "keypoints", "--data", str(train_set), "--fold", "0", "--out", str(run),
                 "--preset", "cpu-small", "--seed", "1", "--device", "cpu", "--set", *sets]) == 0
    history = json.loads((run / "run.json").read_text())["history"]
    assert history and all(np.isfinite(h["loss"]) for h in history)

    write_labelme_numbered(tmp_path / "lm_src", drop={"field_a.png": [(0, "3")], "field_b.png": [(1, "2")]})
    _renamed_labelme(tmp_path / "lm_src", tmp_path / "lm_test", "test")
    test_set = tmp_path / "test_set"
    import_annotations([tmp_path / "lm_test"], "labelme", "2", "3", test_set, progress=False)
    capsys.readouterr()
    report = tmp_path / "report"
    assert main(["evaluate", "--data", str(test_set), "--runs", str(run), "--out", str(report),
                 "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    res = json.loads((report / "report.json").read_text())
    row = next(r for r in res["table"] if r["tested_on"]["name"] == "test_set")
    rows = [r for r in res["samples"] if r["tested_on"] == "test_set"]
    assert len(rows) == row["n_views"] == 4
    truth = {s.key: s.meta["keypoints"] for s in iter_samples(test_set)}
    for name in ("top", "tip"):
        want = [float(np.linalg.norm(np.subtract(r[f"pred_{name}"], truth[r["key"]][name][:2])))
                for r in rows if truth[r["key"]][name][0] is not None]
        assert len(want) == 3 and row[f"e_{name}"]["n"] == 3 and row[f"e_{name}"]["n_absent"] == 1
        assert row[f"e_{name}"]["median"] == pytest.approx(float(np.median(want)), abs=1e-4)  # the loader keeps float32
        assert sum(r[f"e_{name}"] is None for r in rows) == 1 and sum(r[f"{name}_absent"] for r in rows) == 1
    assert row["e_phi"]["n"] == 2 and row["e_phi"]["n_absent"] == 2
    assert res["table1"]["e_tip"]["n_absent"] == 1
    line = "key points not labelled, left out: 1 top, 1 tip; e_phi over 2 of 4 views"
    assert line in printed and line in (report / "report.md").read_text()


# ---- the real greenhouse files (read in place; never copied: they have no licence) ---------------
GREENHOUSE = Path(__file__).resolve().parents[2] / "shared" / "data" / "strawberrypose_greenhouse"


def _click_groups(doc) -> dict:
    """Rectangle index -> that berry's clicks {label: (x, y)}, from the click sequence alone (a new
    berry starts at each rectangle or point "1"; a group goes to the rectangle holding the midpoint
    of its "2" and "3", nearest centre first): a reference that does not use the importer's rules."""
    rects = [np.asarray(s["points"], float) for s in doc["shapes"] if s["shape_type"] == "rectangle"]
    groups, cur = [], None
    for s in doc["shapes"]:
        if s["shape_type"] == "rectangle" or s["label"] == "1":
            cur = {}
            groups.append(cur)
        if s["shape_type"] == "point":
            cur[s["label"]] = tuple(s["points"][0])
    out = {}
    for g in (g for g in groups if "2" in g and "3" in g):
        mid = (np.asarray(g["2"]) + np.asarray(g["3"])) / 2
        inside = [j for j, r in enumerate(rects) if (r.min(0) <= mid).all() and (mid <= r.max(0)).all()]
        out[min(inside, key=lambda j: np.linalg.norm(mid - rects[j].mean(0)))] = g
    return out


@pytest.mark.skipif(not GREENHOUSE.is_dir(), reason="../shared/data/strawberrypose_greenhouse is not here")
def test_real_greenhouse_labelme_files_import_exactly(tmp_path):
    """The two real LabelMe files (points "1".."5", "2" the top, "3" the tip): all 24 berries, each
    key point its annotator's click to float precision (before issue 21: 23 berries, one refused,
    the others a median 159 px of the crop off)."""
    files = sorted(GREENHOUSE.glob("*.json"))
    out = tmp_path / "gh"
    res = import_annotations(files, "labelme", "2", "3", out, progress=False)
    assert res["n_samples"] == 24 and not res["skipped"] and res["n_absent"] == {"top": 0, "tip": 0}
    assert verify_dataset(out) == []
    docs = {f.name: json.loads(f.read_text()) for f in files}
    refs = {name: _click_groups(doc) for name, doc in docs.items()}
    n = 0
    for s in iter_samples(out):
        name = Path(s.meta["source"]["annotation_file"]).name
        shape = int(s.meta["source"]["annotation"].split()[1])
        rect = sum(sh["shape_type"] == "rectangle" for sh in docs[name]["shapes"][:shape])
        for role, label in (("top", "2"), ("tip", "3")):
            want = np.asarray(refs[name][rect][label]) - 0.5
            assert np.linalg.norm(_photo_point(s.meta, role) - want) < 1e-6, (s.key, role)
            n += 1
    assert n == 48
    # Their YOLO-pose twin has points its converter wrote "0 0 0": imported as absent, not refused.
    yolo = GREENHOUSE / "yolo"
    res = import_annotations([yolo / "data.yaml", yolo / "labels"], "yolo", "1", "2", tmp_path / "ghy",
                             images_dir=yolo / "images", progress=False)
    assert res["n_samples"] == 24 and res["n_absent"] == {"top": 0, "tip": 1} and not res["skipped"]
