"""One config schema, one validator (straw3d.config_file): a worked example of each kind of error.

Every section of a Straw3D config (render, build, train) and add_berry's options are dataclasses
whose fields declare their range or choices; ``config_file.load`` reads a mapping into them and
``config_file.validate`` checks them. Each message names the file and the dotted field.

Mutants seen to fail (each tried once, then reverted):
* ``validate`` not walking into nested dataclasses (its ``elif dataclasses.is_dataclass(v)``
  branch removed): the out-of-range ``render.scene.leaves.count`` and ``render.camera.focal_mm``
  pass unnoticed;
* ``validate`` ignoring a holder's checks for a plain dataclass (``checks.get(f.name) or`` dropped):
  geometry's Rig is not checked, ``render.camera.focal_mm: 0.5`` passes;
* ``_read`` not rejecting unknown keys below the top (``reject_unknown`` only when ``prefix`` is None):
  ``render.scene.peduncle.lenght_m`` is silently dropped;
* ``_validate_overrides`` returning at once: ``train.keypoints.epochs: 0`` passes.
"""

from __future__ import annotations

import importlib

import pytest
import yaml

from straw3d.errors import InputError
from straw3d.geometry.camera import Rig
from straw3d.pipeline.config import Straw3DConfig

BUILD = {"berries": "b", "out": "o"}


def _error(tmp_path, doc) -> str:
    path = tmp_path / "straw3d.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as e:
        Straw3DConfig.from_yaml(path)
    assert str(e.value).startswith(f"{path}: field '"), str(e.value)  # the file first, then the field
    return str(e.value)


@pytest.mark.parametrize("doc, field, says", [
    # a value out of its declared range, three sections deep
    ({"render": {"scene": {"leaves": {"count": [0, 99]}}}}, "render.scene.leaves.count", "99 is out of range [0, 64]"),
    # a bad choice
    ({"render": {"denoiser": "FOO"}}, "render.denoiser", "expected one of ('OPENIMAGEDENOISE', 'OPTIX'), got 'FOO'"),
    # an unknown nested key
    ({"render": {"scene": {"peduncle": {"lenght_m": [0.01, 0.02]}}}}, "render.scene.peduncle.lenght_m",
     "unknown setting(s) ['lenght_m']"),
    # the camera is geometry's Rig; its ranges are declared with the render section
    ({"render": {"camera": {"focal_mm": 0.5}}}, "render.camera.focal_mm", "0.5 is out of range [1, 2000]"),
    ({"render": {"theta": {"start": 50.0, "stop": 40.0}}}, "render.theta.stop", "40.0 is below start 50.0"),
    # the seed is read once, at the top: the build section has none
    ({"seed": 1, "build": {**BUILD, "seed": 2}}, "build.seed", "unknown setting(s) ['seed']"),
    ({"build": {**BUILD, "shared_fs": True}}, "build.shared_fs", "only makes sense with executor: ray"),
    ({"build": {**BUILD, "card": {"contact_sheets": -1}}}, "build.card.contact_sheets", "out of range [0, 1000]"),
    ({"build": {**BUILD, "reconstruct": [1]}}, "build.reconstruct", "expected a mapping, got list"),
    # build.reconstruct is read when the file is: one berry's inputs under berries.<id>, by name
    ({"build": {**BUILD, "reconstruct": {"berries": {"b1": {"focal_px": -5}}}}},
     "build.reconstruct.berries.b1.focal_px", "-5 is out of range (0, 1e+06]"),
    ({"build": {**BUILD, "reconstruct": {"berries": {"b1": {"topp": "a.jpg:1,2"}}}}},
     "build.reconstruct.berries.b1.topp", "unknown setting(s) ['topp']"),
    ({"build": {**BUILD, "reconstruct": {"top": "a.jpg:1,2"}}}, "build.reconstruct.top", "unknown setting(s) ['top']"),
    ({"build": {**BUILD, "reconstruct": {"sfm": {"match_max_ratio": 1.5}}}}, "build.reconstruct.sfm.match_max_ratio",
     "1.5 is out of range (0, 1]"),
    # the train section checks its overrides as `straw3d train --set` does
    ({"train": {"keypoints": {"epochs": 0}}}, "train.keypoints.epochs", "0 is out of range [1, 100000]"),
    ({"train": {"theta": {"n_stacks": 2}}}, "train.theta.n_stacks", "unknown setting(s) ['n_stacks']"),
    ({"train": {"preset": "huge"}}, "train.preset", "expected one of ('paper', 'cpu-small'), got 'huge'"),
    ({"rendr": {}}, "rendr", "unknown section(s) ['rendr']"),
])
def test_each_error_names_the_file_and_the_dotted_field(tmp_path, doc, field, says):
    msg = _error(tmp_path, doc)
    assert f"field '{field}'" in msg and says in msg, msg


def test_one_config_read_once():
    cfg = Straw3DConfig.from_dict({"seed": 7, "render": {"camera": {"distance_m": 0.5}}, "build": BUILD,
                                   "train": {"preset": "cpu-small", "keypoints": {"epochs": 3}}})
    assert type(cfg.render.camera) is Rig and cfg.render.camera.distance_m == 0.5
    assert cfg.build.seed == 7 and cfg.build.render is cfg.render  # the build is given what the top read
    assert cfg.train.keypoints == {"epochs": 3} and cfg.train.preset == "cpu-small"
    assert Straw3DConfig.from_dict({"seed": 7, "build": BUILD}, seed=9).build.seed == 9  # --seed


def test_train_set_and_add_berry_options_share_the_validator():
    from straw3d.config_file import load
    from straw3d.train.presets import model_config

    with pytest.raises(InputError, match=r"--set optimizer: expected one of \('adam', 'rmsprop'\)"):
        model_config("keypoints", "paper", {"optimizer": "sgd"})
    add_berry = importlib.import_module("photogrammetry.photos_to_berry")
    with pytest.raises(InputError, match=r"field 'build.reconstruct.calyx': expected one of \('auto', 'none'\)"):
        load(add_berry.AddBerryOptions, {"calyx": "maybe"}, None, "build.reconstruct")
    with pytest.raises(InputError, match=r"field 'build.reconstruct.sfm.seeed': unknown setting"):
        load(add_berry.AddBerryOptions, {"sfm": {"seeed": 1}}, None, "build.reconstruct")
    opt = load(add_berry.AddBerryOptions, {"sfm": {"seed": 3}, "resolution": 96}, None, "build.reconstruct")
    assert (opt.sfm.seed, opt.resolution) == (3, 96)
    # SfmOptions declares its checks too (a ratio above 1 would keep every match; only f, cx, cy(, k)
    # camera models are imported; two image ids or null)
    with pytest.raises(InputError,
                       match=r"field 'build.reconstruct.sfm.match_max_ratio': 1.5 is out of range \(0, 1\]"):
        load(add_berry.AddBerryOptions, {"sfm": {"match_max_ratio": 1.5}}, None, "build.reconstruct")
    with pytest.raises(InputError, match=r"field 'build.reconstruct.sfm.camera_model': expected one of"):
        load(add_berry.AddBerryOptions, {"sfm": {"camera_model": "OPENCV"}}, None, "build.reconstruct")
    with pytest.raises(InputError,
                       match=r"field 'build.reconstruct.sfm.init_image_ids': expected two COLMAP image ids"):
        load(add_berry.AddBerryOptions, {"sfm": {"init_image_ids": [1]}}, None, "build.reconstruct")
    assert load(add_berry.AddBerryOptions, {"sfm": {"init_image_ids": [3, 7]}}, None, "x").sfm.init_image_ids == [3, 7]
    assert load(add_berry.AddBerryOptions, {"sfm": {"init_image_ids": None}}, None, "x").sfm.init_image_ids is None
    # add_berry itself names where an SfmOptions field is set (it has no add-berry flag)
    sfm = importlib.import_module("photogrammetry.sfm")
    with pytest.raises(InputError, match=r"build.reconstruct.sfm.turntable: expected one of \('auto', 'on', 'off'\)"):
        add_berry.add_berry("photos", "b1", "berries", add_berry.AddBerryOptions(sfm=sfm.SfmOptions(turntable="yes")))
    # the one declared choice of dense methods (photogrammetry/options.py) is dense_surface's
    assert importlib.import_module("photogrammetry.dense_surface").METHODS is importlib.import_module(
        "photogrammetry.options").DENSE_METHODS


def test_train_reads_the_config_train_section_under_preset_and_set(tmp_path):
    from argparse import Namespace

    from straw3d.commands.train import preset_and_overrides

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"train": {"preset": "cpu-small", "theta": {"epochs": 3, "lr": 0.01}}}))
    args = Namespace(kind="theta", preset=None, set=["epochs=2"], config=str(path))
    assert preset_and_overrides(args) == ("cpu-small", {"epochs": 2, "lr": 0.01})
    paper = Namespace(kind="keypoints", preset="paper", set=None, config=str(path))
    assert preset_and_overrides(paper) == ("paper", {})
    assert preset_and_overrides(Namespace(kind="keypoints", preset=None, set=None, config=None)) == ("paper", {})


def test_every_setting_declares_its_check():
    """A field added without a range or choices would go unchecked: each field of the config and of
    add_berry's options (their SfmOptions section included) is declared, a section, or given by
    its holder."""
    import dataclasses
    import typing

    from straw3d.config_file import _CHECK, _FIELDS, _GIVEN, _section_type

    add_berry = importlib.import_module("photogrammetry.photos_to_berry")
    undeclared = []

    def walk(cls, prefix, holder_checks=()):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if _CHECK in f.metadata or _GIVEN in f.metadata or f.name in holder_checks:
                continue
            sub = _section_type(hints[f.name])
            if sub is None:
                undeclared.append(prefix + f.name)
            else:
                walk(sub, f"{prefix}{f.name}.", f.metadata.get(_FIELDS, {}))

    walk(Straw3DConfig, "")
    walk(add_berry.AddBerryOptions, "")
    assert not undeclared, undeclared


def test_empty_yaml_sections_read_as_their_defaults(tmp_path):
    """``render:`` or ``card:`` left empty in YAML is null: the section's defaults, as before one
    reader (not a None that fails later with a traceback); ``seed:`` empty is the default seed; an
    empty optional folder is unset; ``train --config`` reads its section without the build's folders."""
    from straw3d.pipeline.config import Straw3DConfig
    from straw3d.train.presets import model_config

    build = {"berries": str(tmp_path), "out": str(tmp_path / "o")}
    cfg = Straw3DConfig.from_dict({"seed": None, "render": None, "train": None,
                                   "build": {**build, "card": None, "photos": ""}}, source="c.yaml")
    assert (cfg.seed, cfg.render.n_views, cfg.build.card.contact_sheets, cfg.build.photos) == (0, 84, 4, None)
    assert cfg.train.preset == "paper" and cfg.build.to_dict()["render"] == cfg.render.to_dict()
    empty = Straw3DConfig.from_dict({"render": {"camera": None, "theta": None, "lighting": None, "scene": None},
                                     "build": build}, source="c.yaml")
    assert empty.render.to_dict() == Straw3DConfig.from_dict({"build": build}).render.to_dict()
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"build": {**build, "photos": str(tmp_path / "not-here")},
                                    "train": {"preset": "cpu-small", "theta": {"epochs": 3}}}))
    with pytest.raises(InputError, match=r"field 'build.photos'"):
        Straw3DConfig.from_yaml(path)  # a build needs its photos folder ...
    section = Straw3DConfig.train_section(path)  # ... training from the same file does not
    assert (section.preset, section.theta) == ("cpu-small", {"epochs": 3})
    path.write_text("sed: 1\n")
    with pytest.raises(InputError, match=r"field 'sed': unknown section"):
        Straw3DConfig.train_section(path)
    with pytest.raises(InputError, match=r"--preset: unknown preset 'nope'"):
        model_config("keypoints", "nope")


def test_set_options_change_the_config_as_the_file_would(tmp_path):
    """``straw3d build/render --set SECTION.KEY=VALUE`` (issue 22): a dotted key through the sections,
    the value read as YAML, then checked by the one reader like the file itself. Mutants rejected:
    the value kept as a string (``randomise: "false"`` is refused as not a flag); an unknown key
    created silently (the reader would drop it: it names it)."""
    from straw3d.config_file import apply_sets, sets_source

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"seed": 3, "render": {"n_phi": 4}, "build": BUILD}))
    sets = ["render.lighting.randomise=false", "render.theta={start: 0, stop: 60, num: 3}", "seed=9"]
    cfg = Straw3DConfig.from_yaml(path, sets=sets)
    assert cfg.render.lighting.randomise is False and cfg.seed == 9 and cfg.render.n_phi == 4
    assert (cfg.render.theta.stop, cfg.render.theta.num) == (60.0, 3) and cfg.render.n_views == 12
    assert cfg.source == f"{path} with --set {' '.join(sets)}" == sets_source(path, sets)
    assert Straw3DConfig.from_yaml(path).render.lighting.randomise is True  # the file is unchanged
    with pytest.raises(InputError, match=r"render\.lighting\.randomize"):
        Straw3DConfig.from_yaml(path, sets=["render.lighting.randomize=false"])
    with pytest.raises(InputError, match=r"render\.n_phi.*0"):
        Straw3DConfig.from_yaml(path, sets=["render.n_phi=0"])
    with pytest.raises(InputError, match=r"--set: expected SECTION\.KEY=VALUE"):
        apply_sets({}, ["render.n_phi"])
    with pytest.raises(InputError, match=r"render\.n_phi is 4, not a section"):
        apply_sets({"render": {"n_phi": 4}}, ["render.n_phi.x=1"])
    assert apply_sets({"a": {"b": 1}}, ["a.c=[1, 2]", "d.e=null"]) == {"a": {"b": 1, "c": [1, 2]}, "d": {"e": None}}


def test_train_and_config_set_read_values_alike():
    """One ``--set`` reader (config_file.parse_set) for train's flat keys and the config's dotted
    ones: YAML values, ``None`` as null, and ``1e-3`` (a string to YAML 1.1) as the number train's
    JSON reader used to give. Mutant rejected: the numeric fallback removed (``lr`` would be the
    string "1e-3")."""
    from straw3d.commands.train import _parse_set
    from straw3d.config_file import parse_set

    items = ["epochs=5", "lr=1e-3", "max_train_s=None", "aug_mirror=true", "milestones=[3, 6]", "preset=cpu-small"]
    want = {"epochs": 5, "lr": 1e-3, "max_train_s": None, "aug_mirror": True, "milestones": [3, 6],
            "preset": "cpu-small"}
    assert _parse_set(items) == want
    assert {".".join(k): v for k, v in map(parse_set, items)} == want  # the config's reader, same values
    assert parse_set("render.sensor.noise=2.5e-2") == (["render", "sensor", "noise"], 0.025)
    with pytest.raises(InputError, match=r"--set: expected KEY=VALUE, got 'epochs' \(e\.g\. --set epochs=5\)"):
        _parse_set(["epochs"])


def test_each_berry_of_a_build_gets_the_shared_settings_and_its_own_inputs(tmp_path):
    """``build.reconstruct``: add_berry's settings for every photo set, and one berry's inputs (its
    top, tip, work folder, cultivar) under ``berries.<id>``; typed when the file is read. What a job
    gets is the settings that differ from their defaults (they key the reconstruction). Mutant
    rejected: ``berry_options`` ignoring the berry's own inputs (b1's top and cultivar missing)."""
    from photogrammetry.options import AddBerryOptions, berry_options
    from straw3d.config_file import load

    rec = {"background": "white", "cultivar": "Elsanta", "sfm": {"seed": 3},
           "berries": {"b1": {"top": "photo_003.jpg:812,455", "cultivar": "Malling Centenary"}, "b2": None}}
    cfg = Straw3DConfig.from_dict({"build": {**BUILD, "reconstruct": rec}}).build_config()
    assert cfg.reconstruct.background == "white" and cfg.reconstruct.berries["b1"].top == "photo_003.jpg:812,455"
    b1, b2, b3 = (berry_options(cfg.reconstruct, b) for b in ("b1", "b2", "b3"))
    assert b1 == {"background": "white", "cultivar": "Malling Centenary", "sfm": {"seed": 3},
                  "top": "photo_003.jpg:812,455"}, b1
    assert b2 == b3 == {"background": "white", "cultivar": "Elsanta", "sfm": {"seed": 3}}
    opt = load(AddBerryOptions, b1, None, "build.reconstruct")  # what the job reads
    assert (opt.top, opt.cultivar, opt.sfm.seed, opt.background) == ("photo_003.jpg:812,455", "Malling Centenary", 3,
                                                                      "white")
    assert cfg.to_dict()["build"]["reconstruct"] == {**{k: v for k, v in rec.items() if k != "berries"},
                                                     "berries": {"b1": rec["berries"]["b1"], "b2": {}}}
    assert berry_options(Straw3DConfig.from_dict({"build": BUILD}).build_config().reconstruct, "b1") == {}


def test_a_build_plans_each_photo_set_with_its_own_inputs_and_names_an_unknown_one(tmp_path):
    """The reconstruct plan gives each photo set its options (the job's kwargs, and its key: a berry
    given a top reconstructs again), and a berry id with no photo set stops the build before any job,
    naming the field. Mutant rejected: the plan handing every job the shared options (b1's top lost)."""
    from straw3d.pipeline.build import BuildReport, _plan_reconstruction

    photos = tmp_path / "photos"
    for bid in ("b1", "b2"):
        (photos / bid).mkdir(parents=True)
        for i in range(3):
            (photos / bid / f"photo_{i:03d}.jpg").write_bytes(b"\xff\xd8 not decoded by the plan" + bytes([i]))

    def plan(berries):
        doc = {"berries": str(tmp_path / "berries"), "out": str(tmp_path / "out"), "photos": str(photos),
               "reconstruct": {"background": "white", "berries": berries}}
        cfg = Straw3DConfig.from_dict({"build": doc}).build_config()
        return {job.id: (job.kwargs["options"], digest) for job, digest in _plan_reconstruction(cfg, BuildReport(tmp_path))}

    plain, given = plan({}), plan({"b1": {"top": "photo_001.jpg:10,20"}})
    assert given["b1"][0] == {"background": "white", "top": "photo_001.jpg:10,20"}
    assert given["b2"] == plain["b2"] and given["b1"][1] != plain["b1"][1]
    with pytest.raises(InputError, match=r"field 'build.reconstruct.berries.b9': no photo set .*b9 \(photo sets: "
                                         r"\['b1', 'b2'\]\)"):
        plan({"b9": {"top": "photo_001.jpg:10,20"}})
