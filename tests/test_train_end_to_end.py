"""Train on real rendered shards, evaluate on held-out berries, reload, resume (CPU, small)."""

import json

import numpy as np
import pytest
import torch

from straw3d.dataset.torch_data import iter_samples, sample_targets
from straw3d.errors import InputError
from straw3d.train.trainer import load_run, predict_keypoints, train

from fixtures.train import TINY_KEYPOINTS


def _test_set(run):
    test = run.record["fold"]["test_berries"]
    samples = list(iter_samples(run.record["dataset"], test))
    images = torch.from_numpy(np.stack([s.rgb for s in samples]).transpose(0, 3, 1, 2).copy()).float() / 255
    gt = np.stack([sample_targets(s)["keypoints"] for s in samples])
    return images, gt


def test_run_records_seed_config_dataset_and_init(trained_runs, train_dataset):
    rec = json.loads((trained_runs["keypoints"] / "run.json").read_text())
    assert rec["seed"] == 3 and rec["preset"] == "cpu-small" and rec["status"] == "done"
    assert rec["config"]["n_stacks"] == 2 and rec["config"]["input_size"] == 64
    assert len(rec["dataset_manifest_sha256"]) == 64
    assert not set(rec["fold"]["train_berries"]) & set(rec["fold"]["test_berries"])
    assert len(rec["history"]) == TINY_KEYPOINTS["epochs"]
    assert rec["history"][-1]["loss"] < rec["history"][0]["loss"]
    theta = json.loads((trained_runs["theta"] / "run.json").read_text())
    assert theta["init_weights"] == "random" and theta["augmentation"] == "none"


def test_keypoint_detector_beats_mean_keypoint_on_held_out_berries(trained_runs, train_dataset):
    run = load_run(trained_runs["keypoints"])
    images, gt = _test_set(run)
    pred = predict_keypoints(run, images, 256.0)
    train_kp = np.stack([sample_targets(s)["keypoints"]
                         for s in iter_samples(train_dataset, run.record["fold"]["train_berries"])])
    err = np.linalg.norm(pred - gt, axis=-1)
    trivial = np.linalg.norm(train_kp.mean(0) - gt, axis=-1)
    # A clear margin: over both key points the median error is at most half the trivial
    # predictor's, and each key point on its own is better than it.
    assert np.median(err) < 0.5 * np.median(trivial), (np.median(err, 0), np.median(trivial, 0))
    assert np.all(np.median(err, 0) < np.median(trivial, 0)), (np.median(err, 0), np.median(trivial, 0))


def test_checkpoint_reloads_and_predicts_the_same(trained_runs):
    run_dir = trained_runs["keypoints"]
    a, b = load_run(run_dir), load_run(run_dir)
    images, _ = _test_set(a)
    x = images[:4]
    assert np.array_equal(predict_keypoints(a, x), predict_keypoints(b, x))
    # The last epoch's checkpoint holds the same weights as model.pt.
    ck = torch.load(run_dir / "checkpoint.pt", weights_only=True)["model"]
    final = torch.load(run_dir / "model.pt", weights_only=True)
    assert all(torch.equal(ck[k], final[k]) for k in final)


# A micro model on the streaming path (ShardStream, seeded shard order and shuffle buffer): what
# the paper preset uses, so resume is checked where it is hardest to get exact.
MICRO = {"n_stacks": 1, "channels": 8, "depth": 1, "input_size": 32, "heatmap_size": 8, "sigma": 0.25,
         "batch_size": 16, "max_train_s": None, "in_memory": False, "shuffle_buffer": 8, "workers": 0}


AUG = {"aug_mirror": True, "aug_rotate_deg": 20.0, "aug_gain": 0.2}


def test_resume_continues_exactly_like_an_uninterrupted_run(train_dataset, tmp_path):
    torch.set_num_threads(2)
    straight = train("keypoints", train_dataset, 1, tmp_path / "straight", "cpu-small", seed=4,
                     overrides={**MICRO, **AUG, "epochs": 2}, progress=False)
    part = train("keypoints", train_dataset, 1, tmp_path / "part", "cpu-small", seed=4,
                 overrides={**MICRO, **AUG, "epochs": 1}, progress=False)
    with pytest.raises(InputError, match="--resume"):
        train("keypoints", train_dataset, 1, part, "cpu-small", seed=4, overrides={**MICRO, **AUG, "epochs": 2})
    with pytest.raises(InputError, match="recorded seed differs"):
        train("keypoints", train_dataset, 1, part, "cpu-small", seed=5, resume=True, overrides={**MICRO, **AUG, "epochs": 2})
    train("keypoints", train_dataset, 1, part, "cpu-small", seed=4, resume=True,
          overrides={**MICRO, **AUG, "epochs": 2}, progress=False)
    a = torch.load(straight / "model.pt", weights_only=True)
    b = torch.load(part / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    rec = json.loads((part / "run.json").read_text())
    assert len(rec["history"]) == 2
    # Augmentation draws come from the run seed per epoch, so they resume exactly too.
    assert rec["augmentation"] == "mirror, rotate ±20°, gain ±0.2"


def test_evaluation_writes_every_table_and_plot(trained_runs, train_dataset, tmp_path):
    from straw3d.cli import main

    out = tmp_path / "report"
    runs = [str(trained_runs[k]) for k in ("keypoints", "theta", "baseline")]
    assert main(["evaluate", "--data", str(train_dataset), "--runs", *runs, "--out", str(out),
                 "--timing-repeats", "3"]) == 0
    res = json.loads((out / "report.json").read_text())
    expected = {f"numerical {v} ({p} params)" for v in ("literal", "sqrt_complement") for p in ("paper", "calibrated")}
    expected |= {"theta regressor", "baseline (Wagner et al.)"}
    assert set(res["methods"]) == expected
    n = res["table1"]["e_top"]["n"]
    assert n == 24 and res["epsilon_common_n"] == n
    for m in expected:
        s = res["epsilon"][m]
        assert s["n"] == n and 0.0 <= s["median"] <= 180.0
    per_fold = res["epsilon_per_fold"]["0"]
    assert set(per_fold) == expected and all(per_fold[m]["median"] == res["epsilon"][m]["median"] for m in expected)
    assert {t["model"] for t in res["timing"]} >= {"keypoints", "theta", "baseline"}
    assert all(t["median_ms"] > 0 for t in res["timing"])
    md = (out / "report.md").read_text()
    for needed in ("Table I", "e_top", "trivial", "not grouped by berry", "theta regressor", "baseline",
                   "numerical sqrt_complement (calibrated params)", "7.61", "8.60", "12.18", "Inference time",
                   "GTX 1080 Ti", "Median ε per test fold", "θ regressor below baseline"):
        assert needed in md, needed
    for png in ("epsilon_distribution.png", "epsilon_per_theta.png", "keypoint_errors.png"):
        assert png in md
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_evaluate_refuses_runs_of_another_dataset(trained_runs, tmp_path, train_dataset):
    import shutil

    from straw3d.train.evaluate import evaluate

    other = tmp_path / "other"
    shutil.copytree(train_dataset, other)
    m = json.loads((other / "manifest.json").read_text())
    m["note"] = "changed"
    (other / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="another dataset"):
        evaluate(other, [trained_runs["keypoints"]], tmp_path / "r", progress=False)
