"""Train on real rendered shards, evaluate on held-out berries, reload, resume (CPU, small)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from straw3d.dataset.torch_data import iter_samples, sample_targets
from straw3d.errors import InputError
from straw3d.train.predict import load_run, predict_keypoints
from straw3d.train.trainer import train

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


# A model whose epochs last a fraction of a second here, so a kill lands inside an epoch.
KILLABLE = {**MICRO, "channels": 16, "depth": 2, "input_size": 64, "heatmap_size": 16, "sigma": 0.5,
            "batch_size": 4, "epochs": 8}


def _weights(run_dir):
    return torch.load(run_dir / "model.pt", weights_only=True)


def _history(run_dir):
    try:  # run.json is replaced atomically after each epoch's checkpoint
        return json.loads((run_dir / "run.json").read_text())["history"]
    except (FileNotFoundError, KeyError):
        return []


@pytest.fixture
def one_thread():
    """One torch thread here and in the killed process: 2 threads on 2 shared cores are up to 10x
    slower when other work runs, and a resume compares weights across processes, so both use 1."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _train_cli(data, out, over, *extra):
    sets = [f"{k}={'None' if v is None else json.dumps(v)}" for k, v in over.items()]
    return [sys.executable, "-m", "straw3d", "train", "keypoints", "--data", str(data), "--fold", "1", "--out",
            str(out), "--preset", "cpu-small", "--seed", "4", "--threads", "1", *extra, "--set", *sets]


@pytest.mark.parametrize("in_memory", [True, False], ids=["in-memory", "streaming"])
def test_run_killed_mid_epoch_resumes_bit_identical(train_dataset, tmp_path, in_memory, one_thread):
    """`straw3d train` killed (SIGKILL) inside its second epoch, then `--resume`d, ends
    with the same weights, bit for bit, as an uninterrupted run; on the in-memory path
    (cpu-small's default) and the streaming one (the paper preset's). Mutants rejected: the
    batch order drawn from the global torch RNG (in-memory) and a shuffle buffer seeded without
    the epoch (streaming) both resume to other weights; resuming from epoch 0 instead of the
    checkpoint's next epoch gives a run of 9 epochs."""
    over = {**KILLABLE, "in_memory": in_memory, **AUG}
    straight = train("keypoints", train_dataset, 1, tmp_path / "straight", "cpu-small", seed=4, overrides=over,
                     progress=False)
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(_train_cli(train_dataset, killed, over), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300  # a poll limit, not a measurement
        while not _history(killed) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        # Into the second epoch: at most half the first one's time, and at most 50 ms, so the six
        # epochs still to come cannot all be over even if they run much faster than the first.
        time.sleep(min(_history(killed)[0]["elapsed_s"] / 2, 0.05))
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    rec = json.loads((killed / "run.json").read_text())
    assert rec["status"] == "training" and 1 <= len(rec["history"]) < over["epochs"]
    assert not (killed / "model.pt").exists()
    train("keypoints", train_dataset, 1, killed, "cpu-small", seed=4, resume=True, overrides=over, progress=False)
    a, b = _weights(straight), _weights(killed)
    assert all(torch.equal(a[k], b[k]) for k in a)
    rec = json.loads((killed / "run.json").read_text())
    assert rec["status"] == "done" and [h["epoch"] for h in rec["history"]] == list(range(over["epochs"]))


def test_time_limit_stops_after_an_epoch_and_resume_finishes_the_run(train_dataset, tmp_path, one_thread):
    """A limit shorter than any epoch stops the run after its first (the limit is checked after
    each epoch, against the mean epoch so far); the stopped run keeps model.pt and says why, and
    `--resume` without the limit finishes it identical to an uninterrupted run. Mutant rejected:
    the time check skipped (three epochs run)."""
    over = {**MICRO, "in_memory": True, "epochs": 3}
    straight = train("keypoints", train_dataset, 1, tmp_path / "straight", "cpu-small", seed=4, overrides=over,
                     progress=False)
    part = train("keypoints", train_dataset, 1, tmp_path / "part", "cpu-small", seed=4,
                 overrides={**over, "max_train_s": 1e-9}, progress=False)
    rec = json.loads((part / "run.json").read_text())
    assert rec["epochs_done"] == 1 and rec["status"] == "stopped at the time limit (1e-09 s) after 1 epochs"
    assert (part / "model.pt").exists()
    train("keypoints", train_dataset, 1, part, "cpu-small", seed=4, resume=True, overrides=over, progress=False)
    a, b = _weights(straight), _weights(part)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((part / "run.json").read_text())["epochs_done"] == 3


@pytest.fixture(scope="module")
def evaluated(trained_runs, train_dataset, tmp_path_factory):
    """`straw3d evaluate` of the fixture's three runs (fold 0), once for the tests below."""
    from straw3d.cli import main

    out = tmp_path_factory.mktemp("report")
    runs = [str(trained_runs[k]) for k in ("keypoints", "theta", "baseline")]
    assert main(["evaluate", "--data", str(train_dataset), "--runs", *runs, "--out", str(out),
                 "--timing-repeats", "3"]) == 0
    return out, json.loads((out / "report.json").read_text())


def test_evaluation_writes_every_table_and_plot(evaluated):
    out, res = evaluated
    expected = {f"numerical {v} ({p} params)" for v in ("literal", "sqrt_complement") for p in ("paper", "calibrated")}
    expected |= {"theta regressor", "baseline (Wagner et al.)"}
    assert set(res["methods"]) == expected
    n = res["table1"]["e_top"]["n"]
    # 2 test berries x 12 views; 3 of the 12 views of each berry are at theta = 90 (4 theta x 3 phi).
    assert n == 24 and res["epsilon_common_n"] == n and res["table1"]["e_phi"]["n"] == 18
    assert res["init_weights"]["theta"] == ["random"] and res["split"]["grouped_by"] == "berry"
    assert [t["theta"] for t in res["per_theta"]] == [0.0, 30.0, 60.0, 90.0] and res["per_theta"][-1]["e_phi"] is None
    assert {t["model"] for t in res["timing"]} >= {"keypoints", "theta", "baseline"}
    md = (out / "report.md").read_text()
    lines = md.splitlines()
    assert lines[lines.index("## Table I: key points and in-plane angle (median ± std)") + 2].startswith(
        "**VGG16 randomly initialised**")
    for needed in ("e_φ [deg], θ < 90°", "e_φ [deg], all views", "ground-truth fruit mask", "## Per θ (medians)",
                   "Median ε per test fold", "θ regressor below baseline", "10-fold cross-validation, 90 % / 10 %"):
        assert needed in md, needed
    assert len(res["figure9_keys"]) == 4
    for png in ("epsilon_distribution.png", "epsilon_per_theta.png", "keypoint_errors.png",
                "keypoint_error_per_theta.png", "directions.png"):
        assert png in md
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def _ms(v):
    return f"{np.median(v):.2f} ± {np.std(v):.2f}"


def test_table1_and_epsilon_equal_recomputations_from_the_per_view_predictions(evaluated, train_dataset):
    """Table I and the epsilon table recomputed with plain numpy from report.json's per-view
    predictions against the ground truth read afresh from the shards (not from report.json).
    Mutants rejected: e_top taken from the tip's column in evaluate._rows; epsilon of the theta
    regressor computed from the ground-truth instead of the detected key points' phi."""
    out, res = evaluated
    rows = res["samples"]
    truth = {s.key: sample_targets(s) for s in iter_samples(train_dataset, {r["berry_id"] for r in rows})}
    gt = np.stack([truth[r["key"]]["keypoints"] for r in rows]).astype(float)
    pred = np.stack([[r["pred_top"], r["pred_tip"]] for r in rows])
    e = np.linalg.norm(pred - gt, axis=-1)
    d = pred[:, 1] - pred[:, 0]
    phi_pred = np.degrees(np.arctan2(d[:, 0], -d[:, 1]))
    phi_gt = np.array([truth[r["key"]]["angles"][0] for r in rows], float)
    theta_gt = np.array([truth[r["key"]]["angles"][1] for r in rows], float)
    e_phi = np.abs((phi_pred - phi_gt + 180.0) % 360.0 - 180.0)
    below90 = theta_gt < 89.5
    t = res["table1"]
    for name, values in (("e_top", e[:, 0]), ("e_tip", e[:, 1]), ("e_phi", e_phi[below90]), ("e_phi_all", e_phi)):
        assert t[name]["median"] == pytest.approx(np.median(values), abs=1e-9), name
        assert t[name]["std"] == pytest.approx(np.std(values), abs=1e-9), name
    md = (out / "report.md").read_text()
    assert (f"| ours: stacked hourglass | {_ms(e[:, 0])} | {_ms(e[:, 1])} | {_ms(e_phi[below90])} | "
            f"{_ms(e_phi)} |") in md
    V = np.stack([truth[r["key"]]["direction"] for r in rows]).astype(float)
    for m in res["methods"]:
        if m == "baseline (Wagner et al.)":
            vp = np.array([r["V_pred"][m] for r in rows])
        else:  # V from the detected key points' phi and the method's theta (how the paper combines them)
            th = np.radians([r["theta_pred"][m] for r in rows])
            ph = np.radians(phi_pred)
            vp = np.stack([np.sin(ph) * np.cos(th), -np.cos(ph) * np.cos(th), -np.sin(th)], axis=1)
        # atan2(|a x b|, a . b), not arccos of the cosine: that loses half the digits near 0 and 180 deg.
        eps = np.degrees(np.arctan2(np.linalg.norm(np.cross(vp, V), axis=1), np.sum(vp * V, 1)))
        assert res["epsilon"][m]["median"] == pytest.approx(np.median(eps), abs=1e-6), m
        assert f"| {m} | {len(rows)} | {np.median(eps):.2f} | {np.mean(eps):.2f} | {np.std(eps):.2f} |" in md, m


def test_evaluate_with_no_view_common_to_every_method(trained_runs, train_dataset, tmp_path, capsys, one_thread):
    """Fold 0: key points + theta regressor; fold 1: key points + baseline: no view has every
    method. The command says so and prints each method over its own views, never 'None'.
    Mutant rejected: the old print of res["epsilon"] medians (TypeError on None)."""
    from straw3d.cli import main

    small = {**MICRO, "in_memory": True, "epochs": 1}
    kp1 = train("keypoints", train_dataset, 1, tmp_path / "kp1", "cpu-small", seed=1, overrides=small, progress=False)
    base1 = train("baseline", train_dataset, 1, tmp_path / "base1", "cpu-small", seed=1,
                  overrides={"input_size": 32, "epochs": 1}, progress=False)
    runs = [str(trained_runs["keypoints"]), str(trained_runs["theta"]), str(kp1), str(base1)]
    capsys.readouterr()
    assert main(["evaluate", "--data", str(train_dataset), "--runs", *runs, "--out", str(tmp_path / "r"),
                 "--timing-repeats", "1"]) == 0
    printed = capsys.readouterr().out
    assert "no view was evaluated by every method" in printed and "None" not in printed
    assert "epsilon theta regressor: median" in printed and "(24 views)" in printed
    md = (tmp_path / "r" / "report.md").read_text()
    assert "No view was evaluated by every method" in md and "None" not in md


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


def test_report_carries_visibility_and_confidence_and_their_tables(evaluated, train_dataset):
    """Per view: the key points' statuses (read afresh from the shards' ray-cast flags: this set has
    no occluders, so visible / self_occluded only), heatmap confidence in [0, 1] and p_visible
    from the cpu-small visibility head; the AUROC recomputed by counting (seen, hidden) pairs by
    hand equals the report's; the error-vs-confidence table and figure are there. Mutant
    rejected: the statuses taken from the tip for the top (the per-status counts differ)."""
    out, res = evaluated
    rows = res["samples"]
    truth = {s.key: s.meta["keypoints"] for s in iter_samples(train_dataset, {r["berry_id"] for r in rows})}
    for r in rows:
        assert r["status"] == {n: "visible" if truth[r["key"]][n][2] else "self_occluded" for n in ("top", "tip")}
        assert all(0.0 <= r["confidence"][n] <= 1.0 and 0.0 <= r["p_visible"][n] <= 1.0 for n in ("top", "tip"))
    seen = [(r["p_visible"][n], r["status"][n] == "visible") for r in rows for n in ("top", "tip")]
    pos, neg = [s for s, v in seen if v], [s for s, v in seen if not v]
    assert pos and neg, "the fixture's views have both seen and hidden key points"
    wins = sum((p > q) + 0.5 * (p == q) for p in pos for q in neg)
    assert res["visibility_auroc"]["p_visible"]["both"]["auroc"] == pytest.approx(wins / (len(pos) * len(neg)))
    per = res["per_visibility_class"]
    assert per["visible"]["e_top"]["n"] + per["self_occluded"]["e_top"]["n"] == len(rows)
    assert per["visible"]["e_top"]["n"] == sum(r["status"]["top"] == "visible" for r in rows)
    assert per["occluded"]["e_tip"]["n"] == 0
    md = (out / "report.md").read_text()
    assert "## Hidden key points and confidence (not in the paper)" in md and "error_vs_confidence.png" in md
    assert (out / "error_vs_confidence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_keypoint_rows_of_the_detector_alone_match_the_report(evaluated, trained_runs, train_dataset):
    """What benchmarks/occlusion_robustness.py scores each 2 x 2 cell with: the detector alone on
    a fold's test berries gives the report's e_top, e_tip, confidence and p_visible per view.
    Mutant rejected: keypoint_rows pairing the errors with the tip's confidence for the top."""
    from straw3d.train.evaluate import keypoint_rows, keypoint_summary

    _, res = evaluated
    run = load_run(trained_runs["keypoints"])
    rows = {r["key"]: r for r in keypoint_rows(train_dataset, run, run.record["fold"]["test_berries"])}
    assert set(rows) == {r["key"] for r in res["samples"]}
    for r in res["samples"]:
        mine = rows[r["key"]]
        assert mine["status"] == r["status"]
        for field in ("e_top", "e_tip", "confidence", "p_visible"):
            assert mine[field] == pytest.approx(r[field]), field
    s = keypoint_summary(list(rows.values()))
    assert s["e_top"] == pytest.approx(res["table1"]["e_top"]) and s["visibility_auroc"] == res["visibility_auroc"]
