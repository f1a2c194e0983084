"""Flags built from the settings' declarations (issue 24): a flag cannot drift from its setting.

``straw3d add-berry``'s flags are ``photogrammetry.options.AddBerryOptions``' fields,
``straw3d synth-berries``' ``straw3d.berries.options.SyntheticConfig``'s, ``splits``'
``SplitOptions``', ``capture``'s ``CaptureOptions``' (its camera's too), and ``build``/``render``'s
flags over a config those of the config's sections, through ``straw3d.commands.options_cli``; each numeric setting's declared range is the one
enforced, at both ends, before any photo is read or berry made. Mutants rejected: ``add_options``
leaving out a number's default (argparse's None then differs from the declaration);
``add_options`` without the type of a numeric choice (``--version 2`` refused as not in [1, 2]).
"""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from photogrammetry.options import AddBerryOptions
from straw3d.berries.options import SyntheticConfig
from straw3d.dataset.importers.options import CropSettings, ImportOptions
from straw3d.dataset.splits import SplitOptions
from straw3d.cli import build_parser
from straw3d.commands.options_cli import help_text
from straw3d.config_file import check_of, default_of, settings_of, validate
from straw3d.errors import InputError

# Each command's own arguments (not settings), and the settings it takes another way (positional
# N; a mix written STAGE=W,... and parsed by synth_options).
COMMANDS = {"add-berry": (AddBerryOptions, {"help", "photos", "id", "out"}, set()),
            "synth-berries": (SyntheticConfig, {"help", "out", "overwrite"}, {"n", "ripeness", "shapes"}),
            "splits": (SplitOptions, {"help", "dataset", "validation_of", "out", "overwrite"}, set()),
            "import-annotations": (ImportOptions, {"help", "inputs", "fmt", "top", "tip", "out", "images", "masks",
                                                   "config", "crop_margin", "image_size", "berry_label"}, set())}


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_each_commands_flags_are_the_declared_settings(command):
    cls, own, other_form = COMMANDS[command]
    actions = {a.dest: a for a in _subparser(command)._actions}
    settings = set(settings_of(cls))
    assert set(actions) - own == settings  # every setting has a flag (or argument), every flag is a setting
    for name in settings - other_form:
        a, c, default = actions[name], check_of(cls, name), default_of(cls, name)
        assert c.help, f"{cls.__name__}.{name} declares no help"
        assert a.help == help_text(c, default), name
        if c.kind == "flag":
            assert a.default is default and a.const is (not default), name  # store_true / store_false
            assert a.option_strings == [f"--{'no-' if default else ''}{name.replace('_', '-')}"], name
        else:
            assert a.default == default, name
        if c.kind == "choice":
            assert list(a.choices) == list(c.options), name
            if not isinstance(c.options[0], str):
                assert a.type is type(c.options[0]), name
        if c.kind == "number":
            assert a.type is (int if c.integer else float), name


def test_parsed_flags_give_the_declared_defaults():
    from straw3d.commands.photogrammetry import _add_berry_fields
    from straw3d.commands.options_cli import options_from_args

    args = build_parser().parse_args(["add-berry", "photos", "--id", "b", "--out", "berries"])
    assert options_from_args(AddBerryOptions, args, _add_berry_fields()) == AddBerryOptions()
    args = build_parser().parse_args(["add-berry", "photos", "--id", "b", "--out", "berries", "--no-refine",
                                      "--dense", "hull", "--faces", "5000", "--resolution", "512"])
    opt = options_from_args(AddBerryOptions, args, _add_berry_fields())
    assert (opt.refine, opt.dense_method, opt.target_faces, opt.resolution) == (False, "hull", 5000, 512)


def _numbers(cls, prefix=""):
    """(dotted name, holder class, field) of every numeric setting of ``cls`` and its sections."""
    for f in dataclasses.fields(cls):
        if f.name in settings_of(cls) and check_of(cls, f.name).kind == "number":
            yield prefix + f.name, cls, f.name
        elif dataclasses.is_dataclass(f.type if isinstance(f.type, type) else None) or (
                f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory)):
            yield from _numbers(f.default_factory, prefix + f.name + ".")


def _with(opt, dotted: str, value):
    head, _, rest = dotted.partition(".")
    if not rest:
        return dataclasses.replace(opt, **{head: value})
    return dataclasses.replace(opt, **{head: _with(getattr(opt, head), rest, value)})


def test_every_numeric_setting_is_checked_at_both_ends():
    """Both ends of every declared range (AddBerryOptions and its sfm section), as validate sees
    them: the end accepted (unless open), one step beyond it refused."""
    names = list(_numbers(AddBerryOptions))
    assert {"resolution", "texture_size", "sfm.max_num_features"} <= {n for n, _, _ in names}
    for dotted, cls, name in names:
        c = check_of(cls, name)
        step = 1 if c.integer else 1e-6 * max(1.0, abs(c.hi) if abs(c.hi) != float("inf") else 1.0)
        for end, beyond, is_open in ((c.lo, c.lo - step, c.lo_open), (c.hi, c.hi + step, False)):
            if abs(end) == float("inf"):
                continue
            end_value = int(end) if c.integer else float(end)
            if not is_open:
                validate(_with(AddBerryOptions(), dotted, end_value))
            with pytest.raises(InputError, match=dotted.split(".")[-1]):
                validate(_with(AddBerryOptions(), dotted, int(beyond) if c.integer else float(beyond)))


@pytest.mark.parametrize("setting, flag, value", [("resolution", "--resolution", 513), ("resolution", "--resolution", 15),
                                                  ("texture_size", "--texture-size", 8193)])
def test_out_of_range_is_refused_before_a_photo_is_read(tmp_path, setting, flag, value):
    """The ranges the dense surface (16..512 voxels) and the texture baker (64..8192 px) enforce are
    the declared ones (add-berry accepted 8..4096 and 64..32768 and failed after SfM)."""
    from photogrammetry.photos_to_berry import add_berry

    with pytest.raises(InputError, match=rf"options: {flag}: {value} is out of range"):
        add_berry(tmp_path / "no-photos-here", "b1", tmp_path / "berries", AddBerryOptions(**{setting: value}))


def test_synth_berries_flags_parse_and_refuse_as_declared(tmp_path, capsys):
    """``--version 2`` parses to the declared choice; each numeric flag one step beyond its declared
    range is refused, by its flag, before a berry is written (the function checks the same
    declarations); the ends themselves are accepted by the declaration."""
    from straw3d.berries.options import check
    from straw3d.cli import main

    args = build_parser().parse_args(["synth-berries", "2", "--out", "b", "--version", "2", "--roughness", "0.4"])
    assert (args.version, args.roughness, args.faces) == (2, 0.4, default_of(SyntheticConfig, "faces"))
    for name in ("n", "faces", "texture_px", "achene_contrast", "roughness", "specular"):
        c = check_of(SyntheticConfig, name)
        step = 1 if c.integer else 0.01
        check(name, int(c.lo) if c.integer else c.lo)
        check(name, int(c.hi) if c.integer else c.hi)
        for beyond in (c.lo - step, c.hi + step):
            value = int(beyond) if c.integer else beyond
            flag = [] if name == "n" else [f"--{name.replace('_', '-')}", str(value)]
            v2 = ["--version", "2"] if name in ("achene_contrast", "roughness", "specular") else []
            out = tmp_path / f"{name}-{value}"
            n = str(value) if name == "n" else "1"
            assert main(["synth-berries", n, "--out", str(out), *v2, *flag]) != 0
            err = capsys.readouterr().err
            assert "out of range" in err and (name == "n" or flag[0] in err), err
            assert not out.exists(), name


def test_the_crop_is_declared_once_for_renders_and_imported_photos(tmp_path):
    """render.image_size / render.crop_margin and import-annotations' --image-size / --margin are one
    declaration (dataset/importers/options.py): the same check, the flags' type and range from it,
    and the importer refuses beyond it before reading a file."""
    from straw3d.dataset.importers.build import import_annotations
    from straw3d.render.config import RenderConfig

    actions = {a.dest: a for a in _subparser("import-annotations")._actions}
    for name, flag in (("image_size", "--image-size"), ("crop_margin", "--margin")):
        c = check_of(CropSettings, name)
        assert check_of(RenderConfig, name) == c and default_of(RenderConfig, name) == default_of(CropSettings, name)
        assert actions[name].option_strings == [flag] and actions[name].type is (int if c.integer else float)
        assert f"[{c.lo:g}, {c.hi:g}]" in actions[name].help and actions[name].default is None
    for kw, flag in (({"image_size": 15}, "--image-size"), ({"image_size": 4097}, "--image-size"),
                     ({"margin": -0.01}, "--margin"), ({"margin": 1.01}, "--margin")):
        with pytest.raises(InputError, match=rf"^{flag}: .* is out of range"):
            import_annotations([tmp_path / "none.json"], "labelme", "2", "3", tmp_path / "out", **kw)


def test_capture_flags_are_the_session_and_its_cameras_declarations():
    """``straw3d capture``'s flags are CaptureOptions' fields and its camera's (a geometry Rig,
    whose checks straw3d/camera_settings.py declares once, for render.camera too); parsed flags
    give the declared session, a flag's value lands in the camera. Mutants rejected:
    ``options_from_args`` dropping the dotted (camera) fields (``--focal-mm 100`` lost);
    ``add_section_options`` without the list type (``--elevations 5,40`` a string)."""
    from photogrammetry.options import CaptureOptions
    from straw3d.commands.options_cli import options_from_args
    from straw3d.commands.photogrammetry import _capture_fields
    from straw3d.config_file import section_checks
    from straw3d.render.config import RenderConfig

    actions = {a.dest: a for a in _subparser("capture")._actions}
    own = {"help", "mesh", "out", "size", "background", "samples", "threads", "device", "board", "distortion",
           "overwrite"}
    checks = section_checks(CaptureOptions, "camera")
    assert checks == section_checks(RenderConfig, "camera")  # one declaration of the rig's ranges
    camera = {f"camera.{k}" for k in checks if k not in ("width_px", "height_px")}  # those two: --size
    assert set(actions) - own == set(settings_of(CaptureOptions)) | camera == set(_capture_fields())
    held = default_of(CaptureOptions, "camera")
    for dest in set(settings_of(CaptureOptions)) | camera:
        head, _, rest = dest.partition(".")
        c, default = (checks[rest], getattr(held, rest)) if rest else (check_of(CaptureOptions, dest),
                                                                       default_of(CaptureOptions, dest))
        assert c.help and actions[dest].help == help_text(c, default), dest
        assert actions[dest].default == default, dest
    assert actions["camera.distance_m"].option_strings == ["--distance"]
    assert actions["elevations_deg"].option_strings == ["--elevations"]
    assert actions["size"].default == (held.width_px, held.height_px)

    args = build_parser().parse_args(["capture", "m.obj", "--out", "o"])
    assert options_from_args(CaptureOptions, args, _capture_fields()) == CaptureOptions()
    args = build_parser().parse_args(["capture", "m.obj", "--out", "o", "--focal-mm", "100", "--elevations", "5,40",
                                      "--distance", "0.5", "--views", "12"])
    opt = options_from_args(CaptureOptions, args, _capture_fields())
    assert (opt.camera.focal_mm, opt.distance_m, opt.elevations_deg, opt.views) == (100.0, 0.5, (5.0, 40.0), 12)
    assert opt.camera.sensor_width_mm == held.sensor_width_mm and opt.check() is opt


def test_capture_session_ranges_at_both_ends_before_a_photo(tmp_path, capsys):
    """Each numeric setting of a session (its camera's too) at both declared ends: the end accepted,
    one step beyond refused by name; a portrait image and an empty ring list are refused; the
    command refuses before the mesh is read."""
    from photogrammetry.options import CaptureOptions
    from straw3d.cli import main
    from straw3d.config_file import section_checks

    base = CaptureOptions()
    cases = [(n, check_of(CaptureOptions, n), None) for n in settings_of(CaptureOptions)
             if check_of(CaptureOptions, n).kind == "number"]
    cases += [(n, c, "camera") for n, c in section_checks(CaptureOptions, "camera").items()]
    assert len(cases) == 18
    for name, c, sec in cases:
        step = 1 if c.integer else 1e-6
        for end, beyond in ((c.lo, c.lo - step), (c.hi, c.hi + step)):
            if sec is None:
                mk = lambda v: dataclasses.replace(base, **{name: v})  # noqa: E731
            else:  # the other side at its own end keeps the image landscape
                size = {"width_px": lambda v: {"width_px": v, "height_px": int(c.lo)},
                        "height_px": lambda v: {"width_px": int(c.hi), "height_px": v}}
                mk = lambda v, n=name: dataclasses.replace(base, camera=dataclasses.replace(  # noqa: E731
                    base.camera, **(size[n](v) if n in size else {n: v})))
            cast = int if c.integer else float
            if abs(end) != float("inf"):
                mk(cast(end)).check()
                with pytest.raises(InputError, match=name):
                    mk(cast(beyond)).check()
    for bad, what in (({"elevations_deg": ()}, "elevations_deg"), ({"elevations_deg": (10.0, 80.5)}, "elevations_deg")):
        with pytest.raises(InputError, match=what):
            dataclasses.replace(base, **bad).check()
    validate(dataclasses.replace(base, elevations_deg=(-80.0, 80.0)), None)
    with pytest.raises(InputError, match="landscape"):
        dataclasses.replace(base, camera=dataclasses.replace(base.camera, width_px=480, height_px=640)).check()
    out = tmp_path / "photos"
    assert main(["capture", str(tmp_path / "no-mesh.obj"), "--out", str(out), "--views", "2"]) != 0
    err = capsys.readouterr().err
    assert "views" in err and "out of range" in err and "Traceback" not in err and not out.exists()
    assert main(["capture", str(tmp_path / "no-mesh.obj"), "--out", str(out), "--size", "480x640"]) != 0
    assert "landscape" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("command", ["build", "render", "demo"])
def test_flags_over_a_config_are_the_declared_settings(command):
    """``build``'s --workers, --executor, ... and ``render``/``demo``'s --seed and --device override a
    config file's settings: type, choices and help from the declarations (BuildConfig,
    Straw3DConfig, RenderConfig), default None so that the file's value stands. Mutant rejected:
    ``add_overrides`` keeping the declared default (``--workers`` would then replace the file's 4
    with 1)."""
    from straw3d.commands.pipeline import BUILD_FLAGS
    from straw3d.pipeline.config import BuildConfig, Straw3DConfig
    from straw3d.render.config import RenderConfig

    owners = {"seed": Straw3DConfig} | ({n: BuildConfig for n in BUILD_FLAGS} if command == "build"
                                        else {"device": RenderConfig})
    actions = {a.dest: a for a in _subparser(command)._actions}
    assert set(owners) <= set(actions)
    for name, cls in owners.items():
        a, c, default = actions[name], check_of(cls, name), default_of(cls, name)
        assert c.help and a.help == help_text(c, default, override=True), name
        assert a.default is None, name
        if c.kind == "choice":
            assert list(a.choices) == list(c.options), name
        if c.kind == "number":
            assert a.type is (int if c.integer else float), name
    assert "device" not in {a.dest for a in _subparser("build")._actions}  # a build's device is the config's


def test_build_flags_override_the_file_and_are_checked_as_it_is(tmp_path, capsys):
    from straw3d.cli import main
    from straw3d.pipeline.config import BuildConfig

    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"build:\n  berries: {tmp_path / 'b'}\n  out: {tmp_path / 'd'}\n  workers: 4\n")
    assert BuildConfig.from_yaml(cfg, **{"workers": None}).workers == 4  # a flag not given: the file's
    assert BuildConfig.from_yaml(cfg, **{"workers": 2}).workers == 2
    args = build_parser().parse_args(["build", "--config", str(cfg)])
    assert args.workers is None and args.executor is None and args.shared_fs is None
    assert main(["build", "--config", str(cfg), "--workers", "0"]) != 0
    err = capsys.readouterr().err
    assert "workers" in err and "out of range [1, 4096]" in err and "Traceback" not in err
    assert not (tmp_path / "d").exists()
