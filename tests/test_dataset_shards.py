"""Codec round trip, shard writer atomicity and determinism, and the reader's refusals."""

import hashlib
import io
import tarfile

import numpy as np
import pytest

from straw3d.dataset.codec import decode_members, encode_sample
from straw3d.dataset.sample import Sample
from straw3d.dataset.shards import ShardWriter, iter_records, iter_shard, sha256_file
from straw3d.dataset.writer import write_berry_shards
from straw3d.errors import BerryError, InputError


def _assert_same(a: Sample, b: Sample):
    assert a.key == b.key
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.meta == b.meta
    if a.depth is None:
        assert b.depth is None
    else:
        assert b.depth.dtype == np.float32
        np.testing.assert_array_equal(a.depth, b.depth)


def test_codec_round_trip(ellipsoid_samples):
    assert any(s.depth is not None for s in ellipsoid_samples) and any(s.depth is None for s in ellipsoid_samples)
    for s in ellipsoid_samples:
        members = encode_sample(s)
        assert set(members) == {"rgb.png", "mask.png", "json"} | ({"depth.npy"} if s.depth is not None else set())
        _assert_same(s, decode_members(s.key, members))


def test_codec_refuses_bad_sample(ellipsoid_samples):
    s = ellipsoid_samples[0]
    with pytest.raises(InputError, match="mask"):
        encode_sample(Sample(s.key, s.rgb, s.mask[:10], s.meta))
    with pytest.raises(InputError, match="JSON"):
        encode_sample(Sample(s.key, s.rgb, s.mask, {**s.meta, "seed": float("nan")}))
    with pytest.raises(InputError, match="missing member.*mask.png"):
        members = encode_sample(s)
        del members["mask.png"]
        decode_members(s.key, members)


def test_shard_round_trip_and_reproducible(tmp_path, ellipsoid_samples):
    infos = []
    for name in ("a", "b"):
        with ShardWriter(tmp_path / name / "x-000000.tar") as w:
            for s in ellipsoid_samples:
                w.write(s)
        infos.append(w.info)
    assert infos[0].n_samples == len(ellipsoid_samples)
    assert infos[0].keys == [s.key for s in ellipsoid_samples]
    digest = "sha256:" + hashlib.sha256((tmp_path / "a" / "x-000000.tar").read_bytes()).hexdigest()
    assert infos[0].sha256 == digest == infos[1].sha256  # same samples, same bytes
    for a, b in zip(ellipsoid_samples, iter_shard(infos[0].path), strict=True):
        _assert_same(a, b)


def test_shard_writer_leaves_nothing_on_error(tmp_path, ellipsoid_samples):
    target = tmp_path / "x-000000.tar"
    with pytest.raises(RuntimeError, match="renderer died"):
        with ShardWriter(target) as w:
            w.write(ellipsoid_samples[0])
            w.write(ellipsoid_samples[1])
            raise RuntimeError("renderer died")
    assert list(tmp_path.iterdir()) == []

    # An existing shard of that name survives a failed rewrite untouched.
    with ShardWriter(target) as w:
        w.write(ellipsoid_samples[0])
    before = sha256_file(target)
    with pytest.raises(InputError, match="written twice"):
        with ShardWriter(target) as w:
            w.write(ellipsoid_samples[1])
            w.write(ellipsoid_samples[1])
    assert sha256_file(target) == before
    assert [p.name for p in tmp_path.iterdir()] == [target.name]


def _tar(path, members: dict):
    with tarfile.open(path, "w") as tar:
        for name, data in members.items():
            ti = tarfile.TarInfo(name)
            ti.size = len(data)
            tar.addfile(ti, io.BytesIO(data))


def test_reader_never_unpickles(tmp_path, ellipsoid_samples):
    s = ellipsoid_samples[1]
    members = encode_sample(s)
    buf = io.BytesIO()
    np.save(buf, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    _tar(tmp_path / "p.tar", {f"{s.key}.{k}": v for k, v in members.items()} | {f"{s.key}.depth.npy": buf.getvalue()})
    with pytest.raises(InputError, match="depth.npy.*allow_pickle"):
        list(iter_shard(tmp_path / "p.tar"))


def test_reader_refuses_paths_and_split_records(tmp_path, ellipsoid_samples):
    a, b = ellipsoid_samples[:2]
    _tar(tmp_path / "evil.tar", {"../outside.json": b"{}"})
    with pytest.raises(InputError, match="unexpected member '../outside.json'"):
        list(iter_records(tmp_path / "evil.tar"))
    ma, mb = encode_sample(a), encode_sample(b)
    _tar(tmp_path / "split.tar", {f"{a.key}.json": ma["json"], f"{b.key}.json": mb["json"], f"{a.key}.rgb.png": ma["rgb.png"]})
    with pytest.raises(InputError, match=f"{a.key} appears twice"):
        list(iter_records(tmp_path / "split.tar"))
    (tmp_path / "junk.tar").write_bytes(b"not a tar at all" * 10)
    with pytest.raises(InputError, match="junk.tar"):
        list(iter_records(tmp_path / "junk.tar"))


def test_write_berry_shards_chunks_and_replaces(tmp_path, ellipsoid_asset, ellipsoid_samples):
    bid = ellipsoid_asset.id
    infos = write_berry_shards(list(reversed(ellipsoid_samples)), tmp_path, bid, max_per_shard=4)
    assert [i.name for i in infos] == [f"{bid}-000000.tar", f"{bid}-000001.tar"]
    assert [i.n_samples for i in infos] == [4, 2]
    assert infos[0].keys == [s.key for s in ellipsoid_samples[:4]]  # view order, whatever the input order
    other = tmp_path / f"{bid}-x-000000.tar"  # a berry whose id extends this one's
    other.write_bytes(b"")
    infos = write_berry_shards(ellipsoid_samples, tmp_path, bid)  # now fits one shard: the stale one goes
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"{bid}-000000.tar", other.name])
    assert infos[0].n_samples == len(ellipsoid_samples)
    with pytest.raises(BerryError, match="belongs to berry"):
        write_berry_shards(ellipsoid_samples, tmp_path, "another")


def test_read_shard_info_matches_writer(tmp_path, ellipsoid_asset, ellipsoid_samples):
    from straw3d.dataset.shards import read_shard_info

    (info,) = write_berry_shards(ellipsoid_samples, tmp_path, ellipsoid_asset.id)
    again = read_shard_info(info.path, ellipsoid_asset.id)
    assert again.to_dict() == info.to_dict()
