"""Trained on / tested on: synthetic runs scored on an imported set, the Straw2D protocol (train and
evaluate on key points only), ``evaluate --held-out-only`` on another dataset of the same berries,
and benchmarks/synthetic_to_real.py end to end.

No real annotated strawberry photos can be bundled, so the "real" sets here are rendered berries
(the training fixture's held-out fold) exported to COCO, LabelMe and YOLO-pose and imported again;
every report and the script's output say so through the import note.

Mutants each check was seen to fail on (applied one at a time, the tests called on a cached
render and runs of the training fixture, then reverted):
* ``evaluate_transfer`` scoring the runs on their own held-out berries instead of ``--data``: the
  synthetic -> real row's scored keys are the rendered ones, not the imported ones.
* ``needs_transfer`` ignoring key-points-only test sets: ``evaluate`` on the imported set runs the
  pose path on NaN angles and ``straw3d evaluate`` fails printing its empty table.
* phi of the ground truth taken from ``angles`` for photo crops (NaN): every e_phi is NaN and
  the Straw2D evaluation fails.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from straw3d.cli import main
from straw3d.dataset.torch_data import SampleTensors, iter_samples
from straw3d.errors import InputError

from fixtures.annotations import dataset_samples, write_labelme, write_yolo

REPO = Path(__file__).resolve().parents[1]
NOTE = "STAND-IN, not real photos: rendered test-fold berries exported and imported again"
MICRO = ["n_stacks=1", "channels=8", "depth=1", "input_size=32", "heatmap_size=8", "sigma=0.25", "batch_size=8",
         "epochs=2", "max_train_s=None"]


def _held_out(trained_runs):
    return json.loads((trained_runs["keypoints"] / "run.json").read_text())["fold"]["test_berries"]


@pytest.fixture(scope="session")
def imported_test_fold(train_dataset, trained_runs, tmp_path_factory) -> Path:
    """The fold-0 test berries of the training fixture, exported to COCO and imported again."""
    from straw3d.dataset.coco import export_coco

    root = tmp_path_factory.mktemp("imported_fold")
    ann = export_coco(train_dataset, root / "coco" / "annotations.json", progress=False)
    doc = json.loads(ann.read_text())
    keep = {i["id"] for i in doc["images"] if i["berry_id"] in set(_held_out(trained_runs))}
    doc["images"] = [i for i in doc["images"] if i["id"] in keep]
    doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] in keep]
    ann.write_text(json.dumps(doc))
    assert main(["import-annotations", str(ann), "--format", "coco", "--top", "top", "--tip", "tip",
                 "--out", str(root / "real"), "--note", NOTE]) == 0
    return root / "real"


def test_evaluate_synthetic_runs_on_an_imported_set(trained_runs, train_dataset, imported_test_fold, tmp_path, capsys):
    out = tmp_path / "report"
    runs = [str(trained_runs[k]) for k in ("keypoints", "theta", "baseline")]
    assert main(["evaluate", "--data", str(imported_test_fold), "--runs", *runs, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    res = json.loads((out / "report.json").read_text())
    assert res["mode"] == "trained_on_tested_on"
    rows = {(r["trained_on"]["domain"], r["tested_on"]["domain"]): r for r in res["table"]}
    assert set(rows) == {("synthetic", "synthetic"), ("synthetic", "real")}
    real = rows[("synthetic", "real")]
    imported_keys = {s.key for s in iter_samples(imported_test_fold)}
    scored = {r["key"] for r in res["samples"] if r["tested_on"] == imported_test_fold.name}
    assert scored == imported_keys and real["n_views"] == len(imported_keys) == 24
    assert real["n_masked"] == 24 and rows[("synthetic", "synthetic")]["n_views"] == 24
    for r in rows.values():
        for name in ("e_top", "e_tip", "e_phi"):
            assert r[name]["n"] == 24 and np.isfinite(r[name]["median"])
        # The detector beats the mean training key point on the re-cropped views as on the renders.
        assert r["e_top"]["median"] + r["e_tip"]["median"] < r["trivial"]["e_top"]["median"] + r["trivial"]["e_tip"]["median"]
    assert {s["kind"] for s in res["skipped_runs"]} == {"theta", "baseline"}
    md = (out / "report.md").read_text()
    for needed in ("trained on", "tested on", "24 real berries", "24 of them masked", "no θ ground truth", NOTE,
                   "Straw2D", "14.91 ± 9.45 (text: 19)", "9.25 ± 4.20", "14.53 ± 39.85", "8.60", "Different data", "transfer_errors.png"):
        assert needed in md, needed
    assert (out / "transfer_errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "tested on real" in printed and "e_top" in printed


def test_straw2d_protocol_trains_and_evaluates_on_key_points_only(imported_test_fold, tmp_path, capsys):
    """Train the key point model on the imported set's own folds and evaluate it there: Table I's
    Straw2D row (e_top, e_tip, e_phi; no theta), with the paper's Straw2D figures beside it."""
    import shutil

    data = tmp_path / "real"
    shutil.copytree(imported_test_fold, data)
    assert main(["splits", str(data), "--folds", "3", "--seed", "1"]) == 0
    ds = SampleTensors(data, [s.meta["berry_id"] for s in iter_samples(data)][:2], input_size=32)
    item = ds[0]
    assert np.isnan(item["angles"].numpy()).all() and np.isnan(item["direction"].numpy()).all()
    assert float(item["pose_known"]) == 0.0
    assert main(["train", "theta", "--data", str(data), "--fold", "0", "--out", str(tmp_path / "th"),
                 "--preset", "cpu-small"]) == 2
    assert "key points only" in capsys.readouterr().err
    assert main(["train", "keypoints", "--data", str(data), "--fold", "0", "--out", str(tmp_path / "kp"),
                 "--preset", "cpu-small", "--set", *MICRO]) == 0
    assert main(["evaluate", "--data", str(data), "--runs", str(tmp_path / "kp"), "--out", str(tmp_path / "r")]) == 0
    res = json.loads((tmp_path / "r" / "report.json").read_text())
    (row,) = res["table"]
    assert (row["trained_on"]["domain"], row["tested_on"]["domain"]) == ("real", "real")
    assert row["subset"] == "held-out folds" and row["n_views"] == 8
    assert all(np.isfinite(row[n]["median"]) for n in ("e_top", "e_tip", "e_phi"))
    md = (tmp_path / "r" / "report.md").read_text()
    assert "its Straw2D" in md and "its Straw3D" not in md


def test_transfer_refuses_a_test_set_sharing_training_berries(trained_runs, train_dataset, tmp_path):
    from straw3d.dataset.importers.build import import_annotations
    from straw3d.train.evaluate import evaluate

    # Photos named like the training berries: same ids -> not a test.
    samples = [s for s in dataset_samples(train_dataset)
               if s.meta["berry_id"] not in _held_out(trained_runs)][:2]
    write_yolo(samples, tmp_path / "y")
    for s in samples:
        for split in ("train", "val"):
            for f in (tmp_path / "y" / "images" / split).glob(f"{s.key}.png"):
                f.rename(f.with_name(f"{s.meta['berry_id']}.png"))
            for f in (tmp_path / "y" / "labels" / split).glob(f"{s.key}.txt"):
                f.rename(f.with_name(f"{s.meta['berry_id']}.txt"))
    import_annotations([tmp_path / "y" / "data.yaml"], "yolo", "0", "1", tmp_path / "imp", progress=False)
    with pytest.raises(InputError, match="shares berries"):
        evaluate(tmp_path / "imp", [trained_runs["keypoints"]], tmp_path / "r", progress=False)


def test_held_out_only_scores_another_config_on_the_runs_held_out_berries(trained_runs, train_dataset, tmp_path,
                                                                         capsys):
    """A run trained on one dataset, tested on another dataset of the same berries (here a copy
    whose manifest differs, as another render config's would): refused without --held-out-only,
    since its other berries were training data; with it, exactly the samples of the run's
    held-out berries are scored, and (same pixels) with the errors of its own held-out fold.

    Mutants each check was seen to fail on (applied one at a time, then reverted): every sample of
    --data scored under --held-out-only; the run's training berries taken for its held-out ones;
    the command line not passing --held-out-only on to ``evaluate``."""
    import shutil

    from straw3d.train.synthetic_to_real import HELD_OUT_BERRIES

    other = tmp_path / "other_config"
    shutil.copytree(train_dataset, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest.setdefault("extra", {})["note"] = "the same berries under another config (test copy)"
    (other / "manifest.json").write_text(json.dumps(manifest, indent=1))
    kp = str(trained_runs["keypoints"])
    assert main(["evaluate", "--data", str(other), "--runs", kp, "--out", str(tmp_path / "refused")]) == 2
    err = capsys.readouterr().err
    assert "shares berries" in err and "--held-out-only" in err
    assert main(["evaluate", "--data", str(other), "--runs", kp, "--out", str(tmp_path / "r"), "--held-out-only"]) == 0
    res = json.loads((tmp_path / "r" / "report.json").read_text())
    assert res["held_out_only"] is True
    held = set(_held_out(trained_runs))
    scored = [r for r in res["samples"] if r["tested_on"] == other.name]
    assert {r["berry_id"] for r in scored} == held
    assert sorted(r["key"] for r in scored) == sorted(s.key for s in iter_samples(other, held))
    rows = {r["tested_on"]["name"]: r for r in res["table"]}
    assert rows[other.name]["subset"] == HELD_OUT_BERRIES and rows[other.name]["n_views"] == len(scored)
    own = {r["key"]: r["e_top"] for r in res["samples"] if r["tested_on"] == train_dataset.name}
    assert {r["key"]: r["e_top"] for r in scored} == pytest.approx(own)
    assert "Held-out berries only" in (tmp_path / "r" / "report.md").read_text()


def test_synthetic_to_real_script_end_to_end(train_dataset, tmp_path, capsys):
    """benchmarks/synthetic_to_real.py on small stand-in sets from each format (LabelMe with
    outlines, YOLO-pose boxes without masks, COCO through its own --stand-in), 2 seeds: every
    comparison per seed with bootstrap intervals, the constant guess, real -> real over both photo
    folds, the realism statistics, the report and its figures, one run file through runfile.py.

    Mutants each check was seen to fail on (applied one at a time, then reverted): real -> real
    trained on fold 0 only (half the crops scored); the constant guess taken from the rendered
    set's held-out berries instead of its training berries; the per-crop rows (with predicted
    coordinates) written into the run file."""
    from straw3d.dataset.importers.build import import_annotations
    from straw3d.dataset.splits import make_splits

    from fixtures.train import TRAIN_N_BERRIES, TRAIN_SEED, TRAIN_SPLIT_FOLDS

    splits = make_splits([b["id"] for b in json.loads((train_dataset / "manifest.json").read_text())["berries"]],
                         k=TRAIN_SPLIT_FOLDS, seed=TRAIN_SEED)  # what the script makes with these arguments
    held_ids, train_ids = splits["folds"][0], sorted(b for f in splits["folds"][1:] for b in f)
    held_out = dataset_samples(train_dataset, held_ids)
    write_labelme(held_out[:8], tmp_path / "lm")
    import_annotations([tmp_path / "lm" / "labels"], "labelme", "top", "tip", tmp_path / "labelme_set",
                       note=NOTE + " (LabelMe)", progress=False)
    write_yolo(held_out[8:16], tmp_path / "yo")
    import_annotations([tmp_path / "yo" / "data.yaml"], "yolo", "0", "1", tmp_path / "yolo_set",
                       note=NOTE + " (YOLO-pose, boxes only)", progress=False)
    spec = importlib.util.spec_from_file_location("synthetic_to_real", REPO / "benchmarks" / "synthetic_to_real.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    rc = script.main(["--synthetic", str(train_dataset), "--real", str(tmp_path / "labelme_set"),
                      str(tmp_path / "yolo_set"), "--stand-in", "--seeds", "0", "1",
                      "--synthetic-folds", str(TRAIN_SPLIT_FOLDS), "--split-seed", str(TRAIN_SEED),
                      "--real-folds", "2", "--set", *MICRO, "--bootstrap", "200", "--out", str(tmp_path / "out"),
                      "--results-dir", str(tmp_path / "runs")])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert printed.count("STAND-IN") >= 4  # the stand-in line and each set's note
    (record_file,) = (tmp_path / "runs").glob("synthetic_to_real-*.json")
    text = record_file.read_text()
    record = json.loads(text)
    # Written through benchmarks/runfile.py: the whole command and every argument recorded.
    assert record["bench"] == "synthetic_to_real" and record["commit"]["sha"] and record["uptime"]["start"]
    assert record["cpu_model"] and record["torch_threads"] >= 1 and record["parameters"]["real_folds"] == 2
    assert record["parameters"]["stand_in"] is True and record["parameters"]["seeds"] == [0, 1] and record["command"]
    assert "pred_top" not in text  # no predicted or annotated coordinate of a (real) crop in the run file
    results = {Path(r["test_set"]["path"]).name: r for r in record["figures"]["results"]}
    assert set(results) == {"labelme_set", "yolo_set", "imported"}
    for name, res in results.items():
        assert "STAND-IN" in res["test_set"]["note"]
        n = res["test_set"]["n_samples"]
        assert res["synthetic_train_berries"] == train_ids and len(res["per_seed"]) == 2
        assert res["synthetic_set"]["n_samples"] == 12 * TRAIN_N_BERRIES  # how the rendered set was made
        for s in res["per_seed"]:
            f = s["figures"]
            assert set(f) == {script.SYN_REAL, script.REAL_REAL, script.SYN_SYN, script.CONST_SYN, script.CONST_REAL}
            assert f[script.SYN_REAL]["n_crops"] == f[script.REAL_REAL]["n_crops"] == n  # every crop, both folds
            for m in script.METRICS:
                b = f[script.SYN_REAL][m]
                assert b["lo"] <= b["median"] <= b["hi"] and b["n_boot"] == 200
            folds = [json.loads((Path(r["run"]) / "run.json").read_text())["fold"] for r in s["real_runs"]]
            assert all(not set(fo["train_berries"]) & set(fo["test_berries"]) for fo in folds)
            assert sorted(b for fo in folds for b in fo["test_berries"]) == sorted(
                b["id"] for b in json.loads((Path(res["test_set"]["path"]) / "manifest.json").read_text())["berries"])
        pooled = res["pooled"][script.SYN_REAL]
        assert pooled["n_seeds"] == 2 and pooled["e_top"]["n"] == 2 * n
        # The constant guess needs no training: the same under every seed ...
        c0, c1 = (s["figures"][script.CONST_SYN]["e_top"]["median"] for s in res["per_seed"])
        assert c0 == c1
        rz = res["realism"]
        assert rz["real"]["n_crops"] == n and rz["rendered"]["n_crops"] == 12 * len(train_ids)
        # Measured alike: as the real crops are, by their mask only when every real crop has one.
        assert rz["rendered_region"] == ("mask" if rz["real"]["n_masked"] == n else "proxy")
        assert (rz["real"]["n_masked"] == 0) == (name == "yolo_set")  # YOLO boxes without --masks
        assert set(rz["lab_distance"]) == {"L", "a", "b"} and 0 <= rz["lab_distance"]["a"]["intersection"] <= 1
        report = Path(res["report"])
        md = report.read_text()
        assert "| comparison | seed | crops |" in md and "Realism" in md
        for png in res["figures"].values():
            assert (report.parent / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # ... and it is the rendered training crops' mean top placed on every real crop.
    kp = np.array([[s.meta["keypoints"]["top"][:2]] for s in dataset_samples(train_dataset, train_ids)])
    mean_top = kp.reshape(-1, 2).mean(axis=0)
    lm = dataset_samples(tmp_path / "labelme_set")
    expect = np.median([np.hypot(*(np.array(s.meta["keypoints"]["top"][:2]) - mean_top)) for s in lm])
    got = results["labelme_set"]["per_seed"][0]["figures"][script.CONST_SYN]["e_top"]["median"]
    assert got == pytest.approx(expect, abs=1e-4)
