"""``straw3d build`` end to end with real Blender renders (tiny: 2x2 views at 64 px, 1 sample):
incremental reruns, failure isolation, kill -9 and resume, Ray equals local.

Mutant rejected (tried once, reverted): the build trusting the record's hash without the shards'
sha256 (``state.is_current`` without its ``sha256_file`` comparison): the
damaged-shard step of test_rerun_skips_and_only_new_or_changed_berries_render."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from fixtures.pipeline import copy_berries

from straw3d.berries.asset import load_berry, write_berry_yaml
from straw3d.dataset.manifest import load_manifest
from straw3d.dataset.verify import verify_dataset
from straw3d.pipeline.build import build_dataset
from straw3d.pipeline.config import BuildConfig

pytestmark = pytest.mark.blender
REPO = Path(__file__).resolve().parents[1]
VIEWS = 4  # TINY_RENDER: 2 theta x 2 phi


def _config(d, berries, out, **build):
    d = json.loads(json.dumps(d))
    d["build"].update({"berries": str(berries), "out": str(out)}, **build)
    return d


def _attempt_headers(out: Path, berry_id: str) -> int:
    """How many times a render job was started for the berry, read from its log."""
    log = out / "logs" / f"{berry_id}.log"
    return log.read_text().count(f"job {berry_id} (straw3d.pipeline.jobs:render_berry_job) attempt") if log.exists() else 0


def _manifest_keys(out: Path) -> dict:
    return load_manifest(out)["samples"]


def test_rerun_skips_and_only_new_or_changed_berries_render(tmp_path, tiny_berries_src, tiny_config_dict):
    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b1"})
    out = tmp_path / "ds"
    cfg = BuildConfig.from_dict(_config(tiny_config_dict, berries, out))
    first = build_dataset(cfg, progress=False)
    assert first.ok, first.summary()
    assert sorted(first.rendered) == ["b0", "b1"] and first.n_samples == 2 * VIEWS
    assert verify_dataset(out) == []
    shas = {s["name"]: s["sha256"] for s in load_manifest(out)["shards"]}

    again = build_dataset(cfg, progress=False)
    assert again.ok and again.rendered == [] and sorted(again.up_to_date) == ["b0", "b1"]
    assert [_attempt_headers(out, b) for b in ("b0", "b1")] == [1, 1]

    # A damaged shard (one byte changed, same size, same mtime) re-renders its berry alone: its record's
    # input hash still matches, only the shard's sha256 tells. The new shard is the old one, byte for byte.
    damaged = sorted((out / "shards").glob("b0-*.tar"))[0]
    data, st = bytearray(damaged.read_bytes()), damaged.stat()
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    os.utime(damaged, ns=(st.st_atime_ns, st.st_mtime_ns))
    repaired = build_dataset(cfg, progress=False)
    assert repaired.ok and repaired.rendered == ["b0"] and repaired.up_to_date == ["b1"], repaired.summary()
    assert [_attempt_headers(out, b) for b in ("b0", "b1")] == [2, 1]
    assert {s["name"]: s["sha256"] for s in load_manifest(out)["shards"]} == shas and verify_dataset(out) == []

    # Adding one berry renders one berry.
    copy_berries(tiny_berries_src, berries, ids={"b2"})
    added = build_dataset(cfg, progress=False)
    assert added.ok and added.rendered == ["b2"], added.summary()
    assert [_attempt_headers(out, b) for b in ("b0", "b1", "b2")] == [2, 1, 1]
    assert {s["name"]: s["sha256"] for s in load_manifest(out)["shards"] if s["berry_id"] != "b2"} == shas

    # Changing one berry's berry.yaml re-renders that berry alone.
    asset = load_berry(berries / "b1")
    asset.cultivar = "Malling Centenary"
    write_berry_yaml(asset)
    changed = build_dataset(cfg, progress=False)
    assert changed.ok and changed.rendered == ["b1"], changed.summary()

    # A berry removed from the sources leaves the dataset.
    import shutil

    shutil.rmtree(berries / "b0")
    removed = build_dataset(cfg, progress=False)
    assert removed.ok and removed.berries == ["b1", "b2"] and removed.rendered == []
    keys = _manifest_keys(out)
    assert len(keys) == 2 * VIEWS and not any(k.startswith("b0__") for k in keys)
    assert not list((out / "shards").glob("b0-*")) and not (out / "berries" / "b0").exists()
    assert verify_dataset(out) == []

    card = (out / "README.md").read_text()
    assert "| berries | 2 |" in card and f"| samples | {2 * VIEWS} |" in card and "CC0" in card
    for fig in ("card/angles.png", "card/keypoint_heatmaps.png", "card/visibility.png", "contact_sheets/b1.png"):
        assert f"]({fig})" in card and (out / fig).stat().st_size > 1000


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "straw3d", *args], cwd=REPO, capture_output=True, text=True, **kw)


def test_broken_berries_are_retried_once_reported_and_the_others_complete(tmp_path, tiny_berries_src):
    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b1"})
    # A mesh that loads as a berry.yaml (hash refreshed) but is not a mesh: fails inside the job.
    bad = load_berry(berries / "b1")
    bad.mesh_path.write_text("this is not an OBJ file\nf 1 2 3\n")
    write_berry_yaml(bad)
    # Photo sets: b0 has an asset already (not reconstructed); "newberry" has truncated photos.
    photos = tmp_path / "photos"
    (photos / "b0").mkdir(parents=True)
    (photos / "b0" / "001.jpg").write_bytes(b"\xff\xd8\xff not reconstructed: the asset exists")
    (photos / "newberry").mkdir()
    for i in range(3):
        (photos / "newberry" / f"{i:03d}.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated")
    cfg_file = tmp_path / "c.yaml"
    from fixtures.pipeline import TINY_RENDER

    cfg_file.write_text(yaml.safe_dump({"seed": 3, "render": TINY_RENDER}))
    out = tmp_path / "ds"
    proc = _cli("build", "--config", str(cfg_file), "--berries", str(berries), "--out", str(out),
                "--photos", str(photos), "--workers", "2", "--no-progress", timeout=300)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "FAILED: 2 berries" in proc.stderr, proc.stderr
    assert "- b1 (2 attempts): render:" in proc.stderr
    assert "- newberry (2 attempts): reconstruct: InputError:" in proc.stderr and "found 3 photos" in proc.stderr
    assert _attempt_headers(out, "b1") == 2 and _attempt_headers(out, "b0") == 1
    assert "reconstruct_berry_job" not in (out / "logs" / "b0.log").read_text()
    assert not (berries / "newberry").exists()
    assert sorted({k.split("__")[0] for k in _manifest_keys(out)}) == ["b0"]
    assert verify_dataset(out) == []
    assert "failed in the last build" in (out / "README.md").read_text()


@pytest.mark.parametrize("kill_when", ["mid_render", "after_first_commit"])
def test_killed_build_resumes_with_every_sample_exactly_once(tmp_path, tiny_berries_src, kill_when):
    berries = copy_berries(tiny_berries_src, tmp_path / "berries")
    from fixtures.pipeline import TINY_RENDER

    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"seed": 5, "render": TINY_RENDER,
                                        "build": {"berries": str(berries), "out": str(tmp_path / "ds"), "workers": 1}}))
    out = tmp_path / "ds"

    def moment_reached():
        if kill_when == "mid_render":  # Blender has written a view of the first berry, nothing is committed
            log = out / "logs" / "b0.log"
            return log.exists() and "Saved:" in log.read_text()
        return bool(list((out / "state").glob("*.json")))  # one berry done, the next in flight

    proc = subprocess.Popen([sys.executable, "-m", "straw3d", "build", "--config", str(cfg_file), "--no-progress"],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not moment_reached():
        assert proc.poll() is None, "the build ended before it could be killed"
        time.sleep(0.05)
    # The whole process group: the driver, the job process and Blender.
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert time.time() < deadline, f"the build did not reach {kill_when} within 240 s"
    committed = sorted(p.stem for p in (out / "state").glob("*.json"))
    assert len(committed) < 3 and not (out / "manifest.json").exists()
    if kill_when == "after_first_commit":
        assert len(committed) >= 1

    rerun = _cli("build", "--config", str(cfg_file), "--no-progress", timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    for b in committed:  # what was finished before the kill is not rendered again
        assert _attempt_headers(out, b) == 1
    if kill_when == "mid_render":  # the berry killed mid-render was rendered again, once
        assert _attempt_headers(out, "b0") == 2
    keys = _manifest_keys(out)
    assert sorted(keys) == sorted(f"b{i}__{v:03d}" for i in range(3) for v in range(VIEWS))
    counted = []
    from straw3d.dataset.shards import iter_records

    for shard in sorted((out / "shards").glob("*.tar")):
        counted += [k for k, _ in iter_records(shard)]
    assert sorted(counted) == sorted(keys)  # exactly once on disk too
    assert verify_dataset(out) == []
    assert not (out / ".staging").exists()


def test_ray_executor_gives_the_same_dataset_as_local(tmp_path, tiny_berries_src, tiny_config_dict):
    """A private Ray instance (ray is part of `make setup`: no skip), files sent with each job."""
    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b2"})
    local = build_dataset(BuildConfig.from_dict(_config(tiny_config_dict, berries, tmp_path / "local")), progress=False)
    ray_report = build_dataset(BuildConfig.from_dict(_config(tiny_config_dict, berries, tmp_path / "ray",
                                                             executor="ray")), progress=False)
    assert local.ok and ray_report.ok, local.summary() + ray_report.summary()
    m_local, m_ray = load_manifest(tmp_path / "local"), load_manifest(tmp_path / "ray")
    assert m_ray["samples"] == m_local["samples"] and len(m_ray["samples"]) == 2 * VIEWS
    # Cycles on the CPU with fixed seeds is bit-reproducible here, so whole shards are equal.
    assert [(s["name"], s["sha256"]) for s in m_ray["shards"]] == [(s["name"], s["sha256"]) for s in m_local["shards"]]
    assert m_ray["extra"]["build"]["executor"] == "ray" and m_ray["extra"]["build"]["shared_fs"] is False
    assert m_local["extra"]["build"]["render_nodes"] == {b: f"local:{socket.gethostname()}" for b in ("b0", "b2")}
    assert verify_dataset(tmp_path / "ray") == []


def test_render_and_build_commands_write_the_same_dataset(tmp_path, tiny_berries_src):
    """One orchestrator: `straw3d render B --out D` is `straw3d build --berries B --out D`, byte for byte.

    Mutant rejected: `straw3d render` ignoring the config file's `seed:` (its own reading of the
    seed, as before the one orchestrator): the shards' sha256 and the manifest differ.
    """
    import shutil

    from fixtures.pipeline import TINY_RENDER

    from straw3d.cli import main

    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0"})
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"seed": 7, "render": TINY_RENDER}))
    out, kept = tmp_path / "ds", tmp_path / "by_render"
    # The same dataset folder for both (its path is part of the recorded config).
    assert main(["render", str(berries), "--out", str(out), "--config", str(cfg_file)]) == 0
    shutil.move(out, kept)
    assert main(["build", "--config", str(cfg_file), "--berries", str(berries), "--out", str(out),
                 "--no-progress"]) == 0
    shards = sorted(p.name for p in (out / "shards").iterdir())
    assert shards == ["b0-000000.tar"] and sorted(p.name for p in (kept / "shards").iterdir()) == shards
    for name in shards:
        assert (kept / "shards" / name).read_bytes() == (out / "shards" / name).read_bytes(), name
    by_render, by_build = (json.loads((d / "manifest.json").read_text()) for d in (kept, out))
    # When and by which command line it was made are the only fields that may differ.
    for m in (by_render, by_build):
        m.pop("created_utc"), m.pop("command")
    assert json.dumps(by_render, sort_keys=True) == json.dumps(by_build, sort_keys=True)
    assert by_build["seeds"]["dataset_seed"] == 7 and by_build["n_samples"] == VIEWS
