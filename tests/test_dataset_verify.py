"""``verify_dataset`` is clean on a good dataset and names each kind of damage."""

import io
import json
import tarfile

import numpy as np
import pytest

from straw3d.dataset.shards import sha256_file
from straw3d.dataset.verify import verify_dataset
from straw3d.geometry.rotations import rotation_from_angles

SHARD0 = "ellipsoid_a-000000.tar"
KEY1 = "ellipsoid_a__001"


def _rewrite(dataset, shard, change, fix_checksum=True):
    """Rewrite ``shard`` with ``change(key, {ext: bytes})`` -> members; keep the manifest's sha256 in step."""
    path = dataset / "shards" / shard
    records: dict[str, dict] = {}
    with tarfile.open(path) as tar:
        for ti in tar:
            key, ext = ti.name.split(".", 1)
            records.setdefault(key, {})[ext] = tar.extractfile(ti).read()
    with tarfile.open(path, "w") as tar:
        for key, members in records.items():
            for ext, data in change(key, dict(members)).items():
                ti = tarfile.TarInfo(f"{key}.{ext}")
                ti.size = len(data)
                tar.addfile(ti, io.BytesIO(data))
    if fix_checksum:
        _edit_manifest(dataset, lambda m: next(s for s in m["shards"] if s["name"] == shard).update(sha256=sha256_file(path)))


def _edit_manifest(dataset, change):
    m = json.loads((dataset / "manifest.json").read_text())
    change(m)
    (dataset / "manifest.json").write_text(json.dumps(m))


def _edit_json(key_wanted, change):
    def f(key, members):
        if key == key_wanted:
            meta = json.loads(members["json"])
            change(meta)
            members["json"] = json.dumps(meta).encode()
        return members
    return f


def test_clean_dataset_has_no_problems(ellipsoid_dataset):
    assert verify_dataset(ellipsoid_dataset) == []


def test_flipped_byte_fails_checksum(ellipsoid_dataset):
    path = ellipsoid_dataset / "shards" / SHARD0
    data = bytearray(path.read_bytes())
    data[2000] ^= 0x01
    path.write_bytes(bytes(data))
    problems = verify_dataset(ellipsoid_dataset)
    assert any(p.startswith(f"shards/{SHARD0}: sha256") and "does not match" in p for p in problems), problems


def test_wrong_checksum_in_manifest(ellipsoid_dataset):
    _edit_manifest(ellipsoid_dataset, lambda m: m["shards"][1].update(sha256="sha256:" + "0" * 64))
    problems = verify_dataset(ellipsoid_dataset)
    assert len(problems) == 1 and "ellipsoid_a-000001.tar: sha256" in problems[0], problems


def test_missing_member(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, lambda k, m: {e: d for e, d in m.items() if not (k == KEY1 and e == "mask.png")})
    problems = verify_dataset(ellipsoid_dataset)
    assert problems == [f"shards/{SHARD0}: {KEY1}: missing member(s) mask.png"], problems


def test_out_of_range_angle(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m["angles_deg"].update(phi=180.0)))
    problems = verify_dataset(ellipsoid_dataset)
    assert any(KEY1 in p and "angle phi = 180.0 is outside [-180, 180)" in p for p in problems), problems


def test_theta_out_of_range_even_when_consistent(ellipsoid_dataset):
    """theta = 100 with R, direction and key points all made consistent: only the range check can catch it."""
    def change(m):
        a = m["angles_deg"]
        a["theta"] = 100.0
        R = rotation_from_angles(a["phi"], a["theta"], a["yaw"])
        m["R_obj2cam"] = R.tolist()
        m["direction_cam"] = (R @ [0, -1, 0]).tolist()
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, change))
    problems = [p for p in verify_dataset(ellipsoid_dataset) if "keypoints" not in p]
    assert problems == [f"shards/{SHARD0}: {KEY1}: angle theta = 100.0 is outside [0, 90]"], problems


def test_direction_inconsistent_with_rotation(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m.update(direction_cam=[1.0, 0.0, 0.0])))
    problems = verify_dataset(ellipsoid_dataset)
    assert any(KEY1 in p and "!= R_obj2cam @ [0, -1, 0]" in p for p in problems), problems
    assert any(KEY1 in p and "!= direction_from_angles" in p for p in problems), problems


def test_rotation_not_orthonormal(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m.update(R_obj2cam=(1.01 * np.eye(3)).tolist())))
    problems = verify_dataset(ellipsoid_dataset)
    assert any(KEY1 in p and "is not a rotation" in p for p in problems), problems


def test_keypoint_off_its_projection_and_outside(ellipsoid_dataset):
    def change(m):
        m["keypoints"]["tip"][0] += 2.0
        m["keypoints"]["top"] = [-5.0, 10.0, 1]
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, change))
    problems = verify_dataset(ellipsoid_dataset)
    assert any("keypoints.tip is 2.00 px from the berry's 3D tip" in p for p in problems), problems
    assert any("keypoints.top is visible but outside the 64x64 image" in p for p in problems), problems


def test_missing_field(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m.pop("seed")))
    problems = verify_dataset(ellipsoid_dataset)
    assert problems == [f"shards/{SHARD0}: {KEY1}: json is missing field(s) seed"], problems


def test_json_disagrees_with_key(ellipsoid_dataset):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m.update(view_index=3)))
    problems = verify_dataset(ellipsoid_dataset)
    assert problems == [f"shards/{SHARD0}: {KEY1}: json names berry 'ellipsoid_a' view 3, "
                        f"the key says 'ellipsoid_a' view 1"], problems


def test_missing_and_extra_shard(ellipsoid_dataset):
    (ellipsoid_dataset / "shards" / "ellipsoid_a-000001.tar").rename(ellipsoid_dataset / "shards" / "stray-000000.tar")
    problems = verify_dataset(ellipsoid_dataset)
    assert "shards/ellipsoid_a-000001.tar: listed in the manifest but missing" in problems
    assert "shards/stray-000000.tar: in the folder but not in the manifest" in problems


def test_count_and_duplicate(ellipsoid_dataset):
    _edit_manifest(ellipsoid_dataset, lambda m: m["shards"][0].update(n_samples=5))
    problems = verify_dataset(ellipsoid_dataset)
    assert problems == [f"shards/{SHARD0}: holds 4 samples, the manifest says 5"], problems
    # The same sample in two shards: KEY1's record appended to the second shard.
    _edit_manifest(ellipsoid_dataset, lambda m: m["shards"][0].update(n_samples=4))
    src = ellipsoid_dataset / "shards" / SHARD0
    with tarfile.open(src) as tar:
        extra = {ti.name: tar.extractfile(ti).read() for ti in tar if ti.name.startswith(KEY1)}
    path = ellipsoid_dataset / "shards" / "ellipsoid_a-000001.tar"
    with tarfile.open(path, "a") as tar:
        for name, data in extra.items():
            ti = tarfile.TarInfo(name)
            ti.size = len(data)
            tar.addfile(ti, io.BytesIO(data))
    problems = verify_dataset(ellipsoid_dataset)
    assert any(f"{KEY1}: also in shards/{SHARD0}" in p for p in problems), problems


def test_berry_copy_changed(ellipsoid_dataset):
    mesh = ellipsoid_dataset / "berries" / "ellipsoid_a" / "mesh.obj"
    mesh.write_text(mesh.read_text() + "\n# edited\n")
    problems = verify_dataset(ellipsoid_dataset)
    assert len(problems) == 1 and "content hash mismatch" in problems[0], problems


def test_not_a_dataset(tmp_path):
    problems = verify_dataset(tmp_path)
    assert len(problems) == 1 and "no manifest.json" in problems[0]


@pytest.mark.parametrize("bad", [[0, 0], 7])
def test_background_field_checked(ellipsoid_dataset, bad):
    _rewrite(ellipsoid_dataset, SHARD0, _edit_json(KEY1, lambda m: m.update(background=bad)))
    problems = verify_dataset(ellipsoid_dataset)
    assert problems == [f"shards/{SHARD0}: {KEY1}: background {bad!r} is not [r, g, b] in 0..255"], problems


def test_soft_mask_and_unmasked_background(ellipsoid_dataset):
    import cv2

    def change(key, members):
        if key == KEY1:
            mask = cv2.imdecode(np.frombuffer(members["mask.png"], np.uint8), cv2.IMREAD_UNCHANGED)
            mask[mask == 255] = 128
            members["mask.png"] = cv2.imencode(".png", mask)[1].tobytes()
        if key == "ellipsoid_a__002":
            rgb = cv2.imdecode(np.frombuffer(members["rgb.png"], np.uint8), cv2.IMREAD_UNCHANGED)
            rgb[:4] = 90  # the top rows, far from the berry: an unmasked background
            members["rgb.png"] = cv2.imencode(".png", rgb)[1].tobytes()
        return members
    _rewrite(ellipsoid_dataset, SHARD0, change)
    problems = verify_dataset(ellipsoid_dataset)
    assert f"shards/{SHARD0}: {KEY1}: mask has values other than 0 and 255: [128]" in problems, problems
    assert f"shards/{SHARD0}: {KEY1}: mask is empty" in problems, problems
    assert f"shards/{SHARD0}: ellipsoid_a__002: 256 rgb pixels outside the mask are not the " \
           f"background colour [0, 0, 0]" in problems, problems


def test_a_single_fringe_pixel_next_to_the_mask_is_caught(ellipsoid_dataset):
    import cv2

    def change(key, members):
        if key == KEY1:
            mask = cv2.imdecode(np.frombuffer(members["mask.png"], np.uint8), cv2.IMREAD_UNCHANGED)
            rgb = cv2.imdecode(np.frombuffer(members["rgb.png"], np.uint8), cv2.IMREAD_UNCHANGED)
            ring = (cv2.dilate(mask, np.ones((3, 3), np.uint8)) > 0) & (mask == 0)
            v, u = np.argwhere(ring)[0]
            rgb[v, u] = 40  # one anti-aliased-looking pixel touching the fruit
            members["rgb.png"] = cv2.imencode(".png", rgb)[1].tobytes()
        return members
    _rewrite(ellipsoid_dataset, SHARD0, change)
    assert verify_dataset(ellipsoid_dataset) == [
        f"shards/{SHARD0}: {KEY1}: 1 rgb pixels outside the mask are not the background colour [0, 0, 0]"]
