"""Every command, given bad arguments, fails in one line without a traceback, exits non-zero, and
names only options that exist on the command run (or on the command it tells the user to run).

Mutants rejected: `straw3d train --set epochs` as before (argparse.ArgumentTypeError raised
inside the command: a traceback); the old splits hint `use --folds 6 or fewer` from `train`
(`--folds` is not an option of train); argparse's default error (usage block + error: 2+ lines).
"""

import json
import re
import shutil

import pytest
import torch

from straw3d.cli import build_parser, main

OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
OTHER_COMMAND = re.compile(r"`straw3d ([a-z][a-z-]*)([^`]*)`")


def _help(command: str) -> str:
    """`straw3d COMMAND --help` (the top-level help for a command that does not exist)."""
    parser = build_parser()
    choices = next(a for a in parser._actions if a.dest == "command").choices
    return (choices[command] if command in choices else parser).format_help()


def _check(argv, capsys):
    """Run ``straw3d ARGV``; return its one error line after checking the rules above."""
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    out = capsys.readouterr()
    text = out.out + out.err
    assert rc not in (0, None), (argv, text)
    assert "Traceback" not in text, (argv, text)
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], (argv, out.err)
    line = lines[0]
    command = argv[0]
    # Options inside `straw3d OTHER ...` belong to OTHER; every other option to the command run.
    for other, rest in OTHER_COMMAND.findall(line):
        for opt in OPTION.findall(rest):
            assert opt in _help(other), (argv, line, other, opt)
    for opt in OPTION.findall(OTHER_COMMAND.sub("", line)):
        assert opt in _help(command), (argv, line, opt)
    return line


@pytest.fixture(scope="module")
def no_splits_dataset(train_dataset, tmp_path_factory):
    """The 6-berry training dataset without its splits.json (too few berries for 10 folds)."""
    d = tmp_path_factory.mktemp("nosplits") / "data"
    shutil.copytree(train_dataset, d)
    (d / "splits.json").unlink()
    return d


def test_train_and_splits_errors(train_dataset, no_splits_dataset, tmp_path, capsys):
    data = ["--data", train_dataset]
    run = ["--out", tmp_path / "run"]
    line = _check(["train", "keypoints", *data, "--fold", 0, *run, "--set", "epochs"], capsys)
    assert "--set" in line and "KEY=VALUE" in line
    assert "--fold" in _check(["train", "keypoints", *data, "--fold", 7, *run], capsys)
    line = _check(["train", "keypoints", "--data", no_splits_dataset, "--fold", 0, *run], capsys)
    assert "`straw3d splits" in line and "--folds 6" in line
    assert "--set" in _check(["train", "keypoints", *data, "--fold", 0, *run, "--set", "no_such=1"], capsys)
    _check(["train", "keypoints", *data, "--fold", 0, *run, "--preset", "huge"], capsys)
    _check(["train", "keypoints"], capsys)
    _check(["train", "theta", *data, "--fold", 0, *run, "--imagenet-weights", tmp_path / "none.pth"], capsys)
    if not torch.cuda.is_available():
        assert "--device" in _check(["train", "keypoints", *data, "--fold", 0, *run, "--device", "cuda"], capsys)
    assert not (tmp_path / "run" / "model.pt").exists()
    _check(["splits", train_dataset, "--folds", 1], capsys)
    assert "--folds 6" in _check(["splits", train_dataset, "--folds", 40], capsys)
    assert "--out" in _check(["splits", train_dataset, "--validation-of", 0], capsys)
    assert "--overwrite" in _check(["splits", train_dataset, "--folds", 2], capsys)
    _check(["splits", tmp_path / "nowhere"], capsys)


def test_evaluate_and_pool_errors(train_dataset, tmp_path, capsys):
    not_a_run = tmp_path / "empty"
    not_a_run.mkdir()
    _check(["evaluate", "--data", train_dataset, "--runs", not_a_run, "--out", tmp_path / "r"], capsys)
    _check(["evaluate", "--data", tmp_path / "nowhere", "--runs", not_a_run, "--out", tmp_path / "r"], capsys)
    _check(["evaluate", "--data", train_dataset], capsys)
    _check(["pool-reports", tmp_path / "nowhere", "--out", tmp_path / "p"], capsys)
    bad = tmp_path / "report.json"
    bad.write_text("{not json")
    _check(["pool-reports", bad, bad, "--out", tmp_path / "p"], capsys)
    one = tmp_path / "one.json"
    one.write_text(json.dumps({"dataset_manifest_sha256": "x", "methods": [], "samples": []}))
    _check(["pool-reports", one, "--out", tmp_path / "p"], capsys)


def test_dataset_asset_render_photogrammetry_and_build_errors(train_dataset, tmp_path, capsys):
    nowhere = tmp_path / "nowhere"
    _check(["verify", nowhere], capsys)
    _check(["export-coco", nowhere], capsys)
    _check(["render", nowhere, "--out", tmp_path / "ds"], capsys)
    berry = next((train_dataset.parent / "berries").iterdir())
    assert "--views" in _check(["render", berry, "--out", tmp_path / "ds", "--views", "a,b"], capsys)
    assert "--views" in _check(["demo", "--out", tmp_path / "demo", "--views", "x"], capsys)
    _check(["demo"], capsys)
    _check(["import-mesh", tmp_path / "none.obj", "--id", "a", "--out", tmp_path / "b"], capsys)
    _check(["import-mesh", berry / "mesh.obj", "--id", "Bad!", "--out", tmp_path / "b"], capsys)
    _check(["synth-berries", 0, "--out", tmp_path / "b"], capsys)
    _check(["capture", tmp_path / "none.obj", "--out", tmp_path / "c"], capsys)
    _check(["capture", tmp_path / "none.obj", "--out", tmp_path / "c", "--size", "12"], capsys)
    _check(["add-berry", nowhere, "--id", "a", "--out", tmp_path / "b"], capsys)
    assert "--config" in _check(["build"], capsys)
    _check(["build", "--config", tmp_path / "none.yaml"], capsys)
    assert "render.lighting.randomize" in _check(["build", "--berries", berry.parent, "--out", tmp_path / "ds",
                                                  "--set", "render.lighting.randomize=false"], capsys)
    assert "--set" in _check(["render", berry, "--out", tmp_path / "ds", "--set", "render.n_phi"], capsys)
    assert "render.n_phi" in _check(["render", berry, "--out", tmp_path / "ds", "--set", "render.n_phi=0"], capsys)
    _check(["no-such-command"], capsys)
