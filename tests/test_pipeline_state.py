"""Input hashes, per-berry records and the build config (no Blender needed)."""

import pytest
from fixtures.pipeline import TINY_RENDER, copy_berries

from straw3d.berries.asset import load_berry
from straw3d.errors import InputError, Straw3DError
from straw3d.pipeline import state
from straw3d.pipeline.config import BuildConfig
from straw3d.pipeline.fingerprint import photos_hash, render_input_hash


def test_render_hash_follows_what_changes_the_samples(tmp_path, tiny_berries_src):
    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b1"})
    a0, a1 = load_berry(berries / "b0"), load_berry(berries / "b1")
    base = render_input_hash(a0, TINY_RENDER, 1, code="c1")
    assert render_input_hash(load_berry(berries / "b0"), dict(TINY_RENDER), 1, code="c1") == base
    assert render_input_hash(a1, TINY_RENDER, 1, code="c1") != base
    assert render_input_hash(a0, dict(TINY_RENDER, samples=2), 1, code="c1") != base
    assert render_input_hash(a0, TINY_RENDER, 2, code="c1") != base
    assert render_input_hash(a0, TINY_RENDER, 1, code="c2") != base
    # Threads and the worker timeout change speed, not a byte of output.
    assert render_input_hash(a0, dict(TINY_RENDER, threads=7, worker_timeout_s=5.0), 1, code="c1") == base
    # The asset hash is recomputed from the files: an edited texture changes the key.
    tex = berries / "b0" / "texture.png"
    tex.write_bytes(tex.read_bytes() + b"\0")
    assert render_input_hash(load_berry(berries / "b0", verify_hash=False), TINY_RENDER, 1, code="c1") != base


def test_photos_hash_follows_photo_bytes_names_and_options(tmp_path):
    photos = tmp_path / "p"
    photos.mkdir()
    (photos / "001.jpg").write_bytes(b"one")
    (photos / "002.jpg").write_bytes(b"two")
    (photos / "notes.txt").write_text("ignored: not a photo")
    h = photos_hash(photos)
    (photos / "notes.txt").write_text("changed")
    assert photos_hash(photos) == h
    assert photos_hash(photos, {"background": "white"}) != h
    (photos / "002.jpg").write_bytes(b"TWO")
    assert photos_hash(photos) != h


def _stage_shard(dataset, berry_id, payload=b"x" * 1024):
    from straw3d.dataset.shards import sha256_file, shard_name

    staged = state.staging_dir(dataset, berry_id, 0)
    staged.mkdir(parents=True)
    p = staged / shard_name(berry_id, 0)
    p.write_bytes(payload)
    return staged, [{"name": p.name, "path": str(p), "sha256": sha256_file(p), "n_samples": 1,
                     "keys": [f"{berry_id}__000"], "berry_id": berry_id}]


def test_commit_records_shards_and_prune_removes_what_no_record_claims(tmp_path):
    ds = tmp_path / "ds"
    staged, infos = _stage_shard(ds, "b0")
    rec = state.commit_berry(ds, "b0", staged, "sha256:in", infos)
    assert not staged.exists() and (ds / "shards" / "b0-000000.tar").is_file()
    assert state.is_current(ds, state.load_record(ds, "b0"), "sha256:in")
    assert not state.is_current(ds, rec, "sha256:other")
    # A shard left by a killed run (no record) and a berry that left the dataset are removed.
    (ds / "shards" / "b0-x-000000.tar").write_bytes(b"stray")
    staged, infos = _stage_shard(ds, "gone")
    state.commit_berry(ds, "gone", staged, "sha256:g", infos)
    state.prune(ds, keep={"b0"})
    assert sorted(p.name for p in (ds / "shards").iterdir()) == ["b0-000000.tar"]
    assert state.load_record(ds, "gone") is None
    # A damaged shard makes the record stale, so the berry is rendered again.
    (ds / "shards" / "b0-000000.tar").write_bytes(b"y" * 1024)
    assert not state.is_current(ds, state.load_record(ds, "b0"), "sha256:in")


def test_commit_refuses_shards_that_differ_from_the_report(tmp_path):
    ds = tmp_path / "ds"
    staged, infos = _stage_shard(ds, "b0")
    infos[0]["sha256"] = "sha256:" + "0" * 64
    with pytest.raises(Straw3DError, match="differ from those the job reported"):
        state.commit_berry(ds, "b0", staged, "sha256:in", infos)
    assert state.load_record(ds, "b0") is None and not (ds / "shards").exists()


def test_one_build_per_dataset_folder(tmp_path):
    with state.build_lock(tmp_path / "ds"):
        with pytest.raises(Straw3DError, match="another straw3d build is running"):
            with state.build_lock(tmp_path / "ds"):
                pass
    with state.build_lock(tmp_path / "ds"):  # released again
        pass


@pytest.mark.parametrize("build, field", [
    ({"out": "x"}, "build.berries"),
    ({"berries": "b", "out": "x", "workers": 0}, "build.workers"),
    ({"berries": "b", "out": "x", "executor": "slurm"}, "build.executor"),
    ({"berries": "b", "out": "x", "retries": -1}, "build.retries"),
    ({"berries": "b", "out": "x", "wokers": 2}, "build.wokers"),
    ({"berries": "b", "out": "x", "address": "10.0.0.1:6379"}, "build.address"),
    ({"berries": "b", "out": "x", "synthetic": {"n": 0}}, "build.synthetic.n"),
    (["berries", "out"], "build"),
])
def test_bad_build_settings_name_the_field(tmp_path, build, field):
    cfg_file = tmp_path / "straw3d.yaml"
    import yaml

    cfg_file.write_text(yaml.safe_dump({"seed": 1, "build": build}))
    with pytest.raises(InputError) as e:
        BuildConfig.from_yaml(cfg_file)
    assert str(cfg_file) in str(e.value) and f"'{field}'" in str(e.value)


def test_command_line_values_override_the_config(tmp_path):
    import yaml

    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"seed": 5, "render": {"samples": 2},
                                        "build": {"berries": "b", "out": "o", "workers": 1}}))
    cfg = BuildConfig.from_yaml(cfg_file, workers=2, out=str(tmp_path / "o2"), seed=None)
    assert (cfg.workers, cfg.out, cfg.seed, cfg.render.samples) == (2, tmp_path / "o2", 5, 2)
    with pytest.raises(InputError, match="render.samples"):
        BuildConfig.from_dict({"render": {"samples": 0}, "build": {"berries": "b", "out": "o"}})


def test_shipped_configs_load_and_the_synthetic_one_is_straw3d_sized():
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    default = BuildConfig.from_yaml(repo / "configs" / "straw3d.yaml")
    synthetic = BuildConfig.from_yaml(repo / "configs" / "straw3d-synthetic.yaml")
    assert synthetic.synthetic.n * synthetic.render.n_views == 10668
    # The synthetic dataset is rendered exactly as the default one (its render section is a copy).
    assert synthetic.render.to_dict() == default.render.to_dict() and synthetic.seed == default.seed
    assert default.out != synthetic.out and default.berries != synthetic.berries
