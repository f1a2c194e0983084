"""import-mesh on the real YCB scan (session fixture) and on small made-up textured meshes."""

import numpy as np
import pytest
import trimesh
from fixtures.berries import YCB_ATTRIBUTION, write_textured_ellipsoid

from straw3d.berries.asset import load_berry
from straw3d.berries.calyx import calyx_faces_from_texture
from straw3d.berries.frame import centre_of_mass, merge_positions
from straw3d.berries.import_mesh import import_mesh
from straw3d.cli import main
from straw3d.errors import InputError
from straw3d.geometry.mesh_queries import closest_points, face_areas


@pytest.fixture(scope="module")
def ycb(sample_berry_dir):
    asset = load_berry(sample_berry_dir)
    mesh = trimesh.load(asset.mesh_path, process=False)
    return asset, np.asarray(mesh.vertices), np.asarray(mesh.faces), mesh


def test_ycb_frame_centre_of_mass_at_origin_and_axis_along_minus_y(ycb):
    asset, V, F, _ = ycb
    com, method, volume = centre_of_mass(V, F)
    assert method == "volume"  # the YCB scan is watertight once seam duplicates are merged
    assert np.linalg.norm(com) < 1e-4
    axis = asset.tip - asset.top
    assert np.allclose(axis / np.linalg.norm(axis), [0, -1, 0], atol=1e-9)
    assert asset.top[1] > 0 > asset.tip[1]
    # The top-tip line passes within a few mm of the centre of mass (x = z = 0).
    assert np.hypot(asset.top[0], asset.top[2]) < 0.003
    assert 0.045 < asset.extra["stats"]["length_m"] < 0.065  # the scan is ~4.5 cm across, a bit longer along the axis
    assert asset.attribution == YCB_ATTRIBUTION


def test_ycb_keypoints_on_surface_and_tip_is_extreme(ycb):
    asset, V, F, _ = ycb
    _, dist, _ = closest_points(np.stack([asset.top, asset.tip]), V, F)
    assert dist.max() < 1e-6
    # The tip is the fruit's extreme point away from the top: nothing lies lower along the axis.
    assert asset.tip[1] <= V[:, 1].min() + 1e-9
    assert asset.top[1] > 0.8 * V[:, 1].max()


def test_ycb_calyx_is_a_compact_patch_around_the_top(ycb):
    asset, V, F, _ = ycb
    calyx = asset.calyx_face_indices()
    areas = face_areas(V, F)
    fraction = areas[calyx].sum() / areas.sum()
    assert 0.05 < fraction < 0.3
    centres = V[F[calyx]].mean(axis=1)
    # Leaves sit on the upper part of the fruit, around the axis, and the top is among them.
    assert np.all(centres[:, 1] > 0.0)
    assert np.percentile(centres[:, 1], 10) > 0.4 * asset.top[1]
    assert np.linalg.norm(centres.mean(axis=0)[[0, 2]]) < 0.004
    assert np.linalg.norm(centres - asset.top, axis=1).min() < 0.002
    # No calyx at the tip end at all.
    assert not np.any(np.linalg.norm(centres - asset.tip, axis=1) < 0.03)


def test_calyx_faces_round_trip_in_written_face_order(ycb, ycb_mesh_path):
    asset, V, F, mesh = ycb
    src = trimesh.load(ycb_mesh_path, process=False)
    M = np.array(asset.extra["import"]["source_to_berry"])
    moved = np.asarray(src.vertices) @ M[:3, :3].T + M[:3, 3]
    # Same faces, same order, same corners, same texture coordinates as the scan.
    assert F.shape == src.faces.shape
    assert np.abs(moved[np.asarray(src.faces)] - V[F]).max() < 1e-8
    assert np.abs(np.asarray(src.visual.uv)[src.faces] - np.asarray(mesh.visual.uv)[F]).max() < 1e-6
    # Re-detecting the calyx on the written file gives exactly the stored indices.
    _, inv = merge_positions(V)
    image = np.asarray(mesh.visual.material.image.convert("RGB"))
    again = calyx_faces_from_texture(inv[F], F, np.asarray(mesh.visual.uv), image, face_areas(V, F))
    np.testing.assert_array_equal(again, asset.calyx_face_indices())
    assert asset.calyx_face_indices().dtype == np.int64


def test_asset_files_and_hash(sample_berry_dir):
    asset = load_berry(sample_berry_dir)  # verifies the content hash
    names = sorted(p.name for p in asset.files())
    assert names == ["berry.yaml", "calyx_faces.npy", "mesh.mtl", "mesh.obj", "texture.jpg", "texture_1024.jpg"]
    from PIL import Image

    assert Image.open(sample_berry_dir / "texture.jpg").size == (4096, 4096)  # full texture kept
    assert Image.open(sample_berry_dir / "texture_1024.jpg").size == (1024, 1024)


def test_tampered_asset_fails_hash(tmp_path, textured_ellipsoid):
    asset = import_mesh(textured_ellipsoid, "ball", tmp_path)
    np.save(asset.root / "calyx_faces.npy", np.arange(3))
    with pytest.raises(InputError, match="content_hash"):
        load_berry(asset.root)


def test_a_misspelt_berry_yaml_field_is_refused_by_name(tmp_path, textured_ellipsoid):
    """berry.yaml keeps its tools' records (import, synth, stats, photogrammetry) and refuses any
    other key by name, as every Straw3D file does (it was filed into ``extra`` and ignored).
    Mutant rejected: ``reject_unknown`` dropped from load_berry (the misspelt cultivar loads)."""
    import yaml

    asset = import_mesh(textured_ellipsoid, "ball", tmp_path)
    path = asset.root / "berry.yaml"
    d = yaml.safe_load(path.read_text())
    assert set(d["import"]) and set(d["stats"])  # records, kept
    d["cultivr"] = "Elsanta"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(InputError, match=r"berry\.yaml: field 'cultivr': unknown field\(s\) \['cultivr'\]"):
        load_berry(asset.root, verify_hash=False)


def test_ellipsoid_is_rotated_into_the_berry_frame(tmp_path, textured_ellipsoid):
    asset = import_mesh(textured_ellipsoid, "ball", tmp_path)
    # The source axis is +z (green cap) -> -z; in the berry frame top-tip runs along -y.
    np.testing.assert_allclose(asset.top, [0, 0.02, 0], atol=1e-4)
    np.testing.assert_allclose(asset.tip, [0, -0.02, 0], atol=1e-4)
    M = np.array(asset.extra["import"]["source_to_berry"])
    np.testing.assert_allclose(M[:3, :3] @ [0, 0, 1], [0, 1, 0], atol=1e-9)
    assert asset.extra["import"]["keypoints"] == {"top": "calyx_centre", "tip": "extreme_along_axis"}


def test_given_keypoints_are_snapped_and_used(tmp_path, textured_ellipsoid):
    # Slightly off the surface (1 mm outside) and in source coordinates.
    asset = import_mesh(textured_ellipsoid, "ball", tmp_path, top=[0, 0, 0.021], tip=[0.0, 0.0, -0.0205])
    assert asset.extra["import"]["keypoints"] == {"top": "given", "tip": "given"}
    np.testing.assert_allclose(asset.top, [0, 0.02, 0], atol=1e-6)
    np.testing.assert_allclose(asset.tip, [0, -0.02, 0], atol=1e-6)


def test_keypoint_far_from_surface_names_field_and_distance(tmp_path, textured_ellipsoid):
    out = tmp_path / "berries"
    with pytest.raises(InputError) as e:
        import_mesh(textured_ellipsoid, "ball", out, top=[0, 0, 0.03])
    assert "'top'" in str(e.value) and "10.0 mm" in str(e.value) and "ball.obj" in str(e.value)
    with pytest.raises(InputError, match="'tip'"):
        import_mesh(textured_ellipsoid, "ball", out, tip=[0.0, "a", 0.0])
    assert not out.exists() or list(out.iterdir()) == []


def test_units_mm_refused_with_hint_then_converted(tmp_path):
    scan = write_textured_ellipsoid(tmp_path / "mm", scale=1000.0)
    out = tmp_path / "berries"
    with pytest.raises(InputError) as e:
        import_mesh(scan, "ball", out)
    msg = str(e.value)
    assert "ball.obj" in msg and "'units'" in msg and "mm" in msg and "40 units across" in msg
    assert not out.exists() or list(out.iterdir()) == []
    asset = import_mesh(scan, "ball", out, units="mm")
    np.testing.assert_allclose(asset.top, [0, 0.02, 0], atol=1e-4)
    assert asset.extra["import"]["scale_to_metres"] == 0.001
    with pytest.raises(InputError, match="check the units"):
        import_mesh(scan, "ball2", out, units="m")
    scan_cm = write_textured_ellipsoid(tmp_path / "cm", scale=100.0)
    with pytest.raises(InputError, match="looks like cm"):
        import_mesh(scan_cm, "ball3", out)


def test_mesh_with_holes_falls_back_and_says_so(tmp_path):
    scan = write_textured_ellipsoid(tmp_path / "holey", drop_faces=6)
    asset = import_mesh(scan, "holey", tmp_path / "berries")
    assert asset.extra["import"]["centre_of_mass"] == "volume_holes_filled"
    mesh = trimesh.load(asset.mesh_path, process=False)
    assert len(mesh.faces) == 1280 - 6  # the written mesh keeps its holes


@pytest.mark.parametrize("case", ["missing", "garbage", "no_uv", "no_texture", "bad_id", "path_id", "exists"])
def test_bad_input_is_refused_and_nothing_written(tmp_path, case):
    out = tmp_path / "berries"
    berry_id = "ball"
    if case == "missing":
        mesh, expect = tmp_path / "nope.obj", "not found"
    elif case == "garbage":
        mesh = tmp_path / "garbage.ply"
        mesh.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
        expect = "cannot read mesh|no triangle"
    elif case == "no_uv":
        mesh, expect = write_textured_ellipsoid(tmp_path / "s", with_uv=False), "no texture coordinates"
    elif case == "no_texture":
        mesh, expect = write_textured_ellipsoid(tmp_path / "s", with_texture=False), "no texture image"
    elif case == "bad_id":
        mesh, berry_id, expect = write_textured_ellipsoid(tmp_path / "s"), "Ball!", "field 'id'"
    elif case == "path_id":
        mesh, berry_id, expect = write_textured_ellipsoid(tmp_path / "s"), "../evil", "field 'id'"
    else:
        mesh, expect = write_textured_ellipsoid(tmp_path / "s"), "exists"
        import_mesh(mesh, berry_id, out)
        before = sorted(p.name for p in (out / berry_id).iterdir())
    with pytest.raises(InputError, match=expect) as e:
        import_mesh(mesh, berry_id, out)
    assert mesh.name in str(e.value) or case == "exists"
    if case == "exists":
        assert sorted(p.name for p in (out / berry_id).iterdir()) == before
        assert [p.name for p in out.iterdir()] == [berry_id]
    else:
        assert not out.exists() or list(out.iterdir()) == []
    assert not (tmp_path / "evil").exists()


def test_cli_import_mesh(tmp_path, textured_ellipsoid, capsys):
    out = tmp_path / "berries"
    rc = main(["import-mesh", str(textured_ellipsoid), "--id", "ball", "--out", str(out),
               "--tip", "0,0,-0.02", "--ripeness", "ripe", "--preview"])
    assert rc == 0
    assert "berry 'ball'" in capsys.readouterr().out
    asset = load_berry(out / "ball")
    assert asset.ripeness == "ripe" and asset.extra["import"]["keypoints"]["tip"] == "given"
    assert (out / "ball" / "preview.png").stat().st_size > 10_000
    rc = main(["import-mesh", str(textured_ellipsoid), "--id", "ball", "--out", str(out), "--top", "0,0,1",
               "--overwrite"])
    assert rc == 2
    assert "field 'top'" in capsys.readouterr().err


@pytest.mark.parametrize("fmt", ["glb", "ply"])
def test_glb_and_textured_ply_import_like_the_obj(tmp_path, textured_ellipsoid, fmt):
    mesh = trimesh.load(textured_ellipsoid, process=False)
    path = textured_ellipsoid.with_suffix(f".{fmt}")
    mesh.export(path)
    if fmt == "ply":
        # The PLY convention for a texture (MeshLab): a header comment naming the image file.
        data = path.read_bytes()
        with pytest.raises(InputError, match="no texture image"):
            import_mesh(path, "ball", tmp_path / "b0")
        path.write_bytes(data.replace(b"element vertex", b"comment TextureFile skin.png\nelement vertex", 1))
    asset = import_mesh(path, "ball", tmp_path / "berries")
    np.testing.assert_allclose(asset.top, [0, 0.02, 0], atol=1e-4)
    np.testing.assert_allclose(asset.tip, [0, -0.02, 0], atol=1e-4)
    assert asset.extra["import"]["calyx"].startswith("texture_green")
    assert (asset.root / "texture.png").is_file()


def test_top_and_tip_too_close_are_refused(tmp_path, textured_ellipsoid):
    with pytest.raises(InputError, match="field 'tip'.*apart"):
        import_mesh(textured_ellipsoid, "ball", tmp_path, top=[0, 0, 0.02], tip=[0.004, 0, 0.0189])
