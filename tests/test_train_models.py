"""Model structure: torchvision-compatible VGG16 names, ImageNet file loading, hourglass outputs."""

import math

import pytest
import torch

from straw3d.errors import InputError
from straw3d.train.hourglass import StackedHourglass, heatmap_loss
from straw3d.train.vgg import DirectionRegressor, ThetaRegressor, load_imagenet_features, vgg16_features

# torchvision.models.vgg16().features: conv layers at these indices (13 convs, ReLUs, 5 pools).
TORCHVISION_VGG16_CONVS = [0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28]


def test_vgg16_feature_names_match_torchvision():
    f = vgg16_features()
    assert len(f) == 31
    expected = {f"{i}.{p}" for i in TORCHVISION_VGG16_CONVS for p in ("weight", "bias")}
    assert set(f.state_dict()) == expected
    assert f[0].weight.shape == (64, 3, 3, 3) and f[28].weight.shape == (512, 512, 3, 3)


def test_imagenet_weight_file_loads_by_torchvision_names(tmp_path):
    src = vgg16_features()
    state = {f"features.{k}": v for k, v in src.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(2, 2)  # a full torchvision file also has the classifier
    path = tmp_path / "vgg16.pth"
    torch.save(state, path)
    model = ThetaRegressor(width=1.0)
    digest = load_imagenet_features(model.features, path)
    assert len(digest) == 16
    assert torch.equal(model.features[28].weight, src[28].weight)
    with pytest.raises(InputError, match="do not match VGG16 at width 1"):
        load_imagenet_features(ThetaRegressor(width=0.125).features, path)
    torch.save({"other.weight": torch.zeros(1)}, tmp_path / "bad.pth")
    with pytest.raises(InputError, match="no 'features"):
        load_imagenet_features(vgg16_features(), tmp_path / "bad.pth")
    with pytest.raises(InputError, match="not found"):
        load_imagenet_features(vgg16_features(), tmp_path / "missing.pth")


def test_regressor_output_ranges():
    torch.manual_seed(0)
    with torch.no_grad():
        th, v = _regress()
    assert th.shape == (3,) and float(th.min()) >= 0.0 and float(th.max()) <= math.pi / 2
    assert torch.allclose(v.norm(dim=1), torch.ones(3), atol=1e-5)


def _regress():
    th = ThetaRegressor(width=0.125, hidden=16)(torch.rand(3, 3, 64, 64), torch.rand(3, 4))
    v = DirectionRegressor(width=0.125, hidden=16)(torch.rand(3, 3, 64, 64))
    return th, v


def test_paper_preset_follows_the_paper_text():
    """As quoted in issue 11: key points lr 1e-4 (starting), ~6 epochs on Straw3D; the theta
    regressor and the baseline lr 1e-5, ~6 epochs; the theta regressor's head "larger" than the
    baseline's. Mutants rejected: the earlier presets (RMSprop 2.5e-4 x 100 epochs; Adam 1e-4 x 50;
    a globally pooled theta head, 516 -> 256 -> 1, smaller than the baseline's)."""
    from straw3d.train.presets import model_config
    from straw3d.train.trainer import build_model

    kp, theta, base = (model_config(k, "paper") for k in ("keypoints", "theta", "baseline"))
    assert (kp.lr, kp.epochs, kp.max_train_s) == (1e-4, 6, None)
    assert (theta.lr, theta.epochs) == (base.lr, base.epochs) == (1e-5, 6)
    heads = [sum(p.numel() for p in build_model(k, c).head.parameters()) for k, c in (("theta", theta), ("baseline", base))]
    assert heads[0] > heads[1]
    # Every preset trains a fixed number of epochs: no time limit unless asked for.
    assert all(model_config(k, p).max_train_s is None for k in ("keypoints", "theta", "baseline")
               for p in ("paper", "cpu-small"))


def test_paper_preset_regressors_take_256_px_images_and_imagenet_names():
    # The GPU benchmark trains these at full size; on the CPU one forward pass checks the shapes:
    # both keep VGG16's 7 x 7 layout (torchvision's); the theta regressor adds the key points.
    from straw3d.train.presets import model_config
    from straw3d.train.trainer import build_model

    torch.manual_seed(0)
    theta, base = build_model("theta", model_config("theta")), build_model("baseline", model_config("baseline"))
    assert base.head[0].in_features == 512 * 7 * 7 and theta.head[0].in_features == 512 * 7 * 7 + 4
    assert theta.head[0].out_features == 512 and base.head[0].out_features == 256
    assert set(base.features.state_dict()) == set(vgg16_features().state_dict())
    with torch.no_grad():
        x = torch.rand(1, 3, 256, 256)
        assert base(x).shape == (1, 3) and theta(x, torch.rand(1, 4)).shape == (1,)


def test_hourglass_gives_one_heatmap_pair_per_stack_at_quarter_resolution():
    m = StackedHourglass(n_stacks=3, channels=16, depth=2)
    outs = m(torch.rand(2, 3, 64, 64))
    assert len(outs) == 3 and all(o.shape == (2, 2, 16, 16) for o in outs)
    hm = m.predict(torch.rand(1, 3, 64, 64))
    assert hm.shape == (3, 1, 2, 16, 16) and float(hm.min()) >= 0.0 and float(hm.max()) <= 1.0
    # Intermediate supervision: every stack's output receives gradient.
    loss = heatmap_loss(outs, torch.rand(2, 2, 16, 16))
    loss.backward()
    assert all(h.weight.grad is not None and float(h.weight.grad.abs().sum()) > 0 for h in m.heads)


def test_training_stack_imports_without_the_rendering_and_reconstruction_libraries():
    # GPU machines run benchmarks/gpu_train.sh with torch but no bpy, trimesh or pycolmap
    # (docs/training.md): the train/evaluate commands must not need them.
    import subprocess
    import sys

    code = (
        "import sys, importlib.abc\n"
        "BLOCK = {'bpy', 'trimesh', 'pymeshlab', 'open3d', 'pycolmap', 'webdataset', 'ray'}\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] in BLOCK:\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import straw3d.cli, straw3d.commands.train, straw3d.train.evaluate, straw3d.train.report, straw3d.train.augment\n"
        "print('train stack imported', flush=True)\n"
        "import trimesh\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "train stack imported" in res.stdout, res.stderr
    assert res.returncode != 0 and "blocked trimesh" in res.stderr  # the blocker itself works


def test_paper_preset_has_no_visibility_head_and_the_head_leaves_the_other_weights_as_drawn():
    """The paper's model as printed: no visibility head, the same parameters as before issue 16.
    With the head, every other module draws the same initial weights (the head is created last).
    Mutant rejected: the head created before the heads/merges (their initial weights change)."""
    from straw3d.train.presets import model_config
    from straw3d.train.trainer import build_model

    assert model_config("keypoints", "paper").visibility_weight == 0.0
    assert model_config("keypoints", "cpu-small").visibility_weight > 0
    small = {"n_stacks": 2, "channels": 16, "depth": 2}
    torch.manual_seed(0)
    off = build_model("keypoints", model_config("keypoints", "paper", {**small}))
    torch.manual_seed(0)
    on = build_model("keypoints", model_config("keypoints", "paper", {**small, "visibility_weight": 1.0}))
    assert off.visibility is None and not any(k.startswith("visibility") for k in off.state_dict())
    extra = {k for k in on.state_dict() if k.startswith("visibility.")}
    assert extra and set(on.state_dict()) - extra == set(off.state_dict())
    assert all(torch.equal(v, on.state_dict()[k]) for k, v in off.state_dict().items())
    x = torch.rand(2, 3, 64, 64)
    on.eval()
    assert on.predict_visibility(x).shape == (2, 2) and off.predict_visibility(x) is None


def test_a_detached_visibility_head_leaves_the_keypoint_weights_bit_identical(train_dataset, tmp_path):
    """Two epochs on real rendered shards with and without the head (visibility_detach, the
    default): every heatmap weight ends bit-identical, so the head adds p_visible without changing
    the paper's key points. Mutant rejected: the head's gradient let into the features (no detach)."""
    from straw3d.train.trainer import train

    micro = {"n_stacks": 1, "channels": 8, "depth": 1, "input_size": 32, "heatmap_size": 8, "sigma": 0.25,
             "batch_size": 16, "epochs": 2, "max_train_s": None}
    runs = {}
    for name, w in (("off", 0.0), ("on", 1.0)):
        runs[name] = train("keypoints", train_dataset, 0, tmp_path / name, "cpu-small", seed=2,
                           overrides={**micro, "visibility_weight": w}, progress=False)
    a, b = runs["off"], runs["on"]
    wa, wb = (torch.load(r / "model.pt", weights_only=True) for r in (a, b))
    assert any(k.startswith("visibility.") for k in wb)
    assert all(torch.equal(v, wb[k]) for k, v in wa.items())


def test_a_run_recorded_before_the_head_resumes_with_the_head_off(train_dataset, tmp_path):
    """A run.json whose config predates visibility_weight (removed here) resumes under
    --set visibility_weight=0 and is refused under the cpu-small default (a head its model lacks).
    Mutant rejected: the recorded config compared as is (refused either way)."""
    import json

    from straw3d.errors import InputError
    from straw3d.train.predict import load_run
    from straw3d.train.trainer import train

    micro = {"n_stacks": 1, "channels": 8, "depth": 1, "input_size": 32, "heatmap_size": 8, "sigma": 0.25,
             "batch_size": 16, "epochs": 1, "max_train_s": None, "visibility_weight": 0.0}
    run = train("keypoints", train_dataset, 0, tmp_path / "old", "cpu-small", seed=2, overrides=micro, progress=False)
    rec = json.loads((run / "run.json").read_text())
    for k in ("visibility_weight", "visibility_detach"):
        del rec["config"][k]
    (run / "run.json").write_text(json.dumps(rec))
    assert load_run(run).model.visibility is None
    later = {k: v for k, v in micro.items() if k != "visibility_weight"}
    with pytest.raises(InputError, match="recorded config differs"):
        train("keypoints", train_dataset, 0, run, "cpu-small", seed=2, resume=True, overrides={**later, "epochs": 2})
    train("keypoints", train_dataset, 0, run, "cpu-small", seed=2, resume=True, overrides={**micro, "epochs": 2},
          progress=False)
    assert len(json.loads((run / "run.json").read_text())["history"]) == 2
