"""``straw3d build`` on a real multi-node Ray cluster (``ray.cluster_utils.Cluster``: a head with
no CPUs and two 1-CPU worker nodes, tests/fixtures/ray_cluster.py) whose nodes do not see the
berries and dataset folders (they are empty bind mounts in the nodes' mount namespace), and on
the same cluster with --shared-fs where they do. Tiny renders (2 x 2 views at 64 px)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml
from fixtures.pipeline import TESTS_DIR, TINY_RENDER, copy_berries

from straw3d import __version__
from straw3d.dataset.manifest import load_manifest
from straw3d.dataset.shards import iter_records
from straw3d.dataset.verify import verify_dataset
from straw3d.pipeline import node_files
from straw3d.pipeline.build import build_dataset
from straw3d.pipeline.config import BuildConfig
from straw3d.pipeline.executors import Job, LocalExecutor, run_jobs
from straw3d.pipeline.ray_executor import RayExecutor

pytestmark = pytest.mark.blender
REPO = Path(__file__).resolve().parents[1]
BERRIES = ("b0", "b1", "b2")
VIEWS = 4


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory, tiny_berries_src):
    """The three tiny berries built by the local executor: what every cluster build must equal."""
    root = tmp_path_factory.mktemp("local_reference")
    berries = copy_berries(tiny_berries_src, root / "berries")
    cfg = BuildConfig.from_dict({"seed": 11, "render": TINY_RENDER,
                                 "build": {"berries": str(berries), "out": str(root / "ds"), "workers": 2}})
    report = build_dataset(cfg, progress=False)
    assert report.ok, report.summary()
    return load_manifest(root / "ds")


def _config_file(path: Path, berries: Path, out: Path, **build) -> Path:
    path.write_text(yaml.safe_dump({"seed": 11, "render": TINY_RENDER,
                                    "build": {"berries": str(berries), "out": str(out), "workers": 2, **build}}))
    return path


def _build(cfg_file: Path, *args, cwd=REPO, wait=True, timeout=400):
    cmd = [sys.executable, "-m", "straw3d", "build", "--config", str(cfg_file), "--no-progress", *args]
    if not wait:
        return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _shards(manifest: dict, berries=BERRIES) -> list[tuple[str, str]]:
    return [(s["name"], s["sha256"]) for s in manifest["shards"] if s["berry_id"] in berries]


def _samples_on_disk(out: Path) -> list[str]:
    return sorted(k for shard in sorted((out / "shards").glob("*.tar")) for k, _ in iter_records(shard))


# ---- the job runner on nodes without the driver's disk -------------------------------------

@pytest.mark.parametrize("where", ["local", "cluster"])
def test_files_travel_with_the_job_and_progress_and_log_reach_the_driver_while_it_runs(where, tmp_path,
                                                                                      request):
    """A job that can only finish once the driver has seen its progress and its log line (it
    waits for a file the test's progress callback creates). On the cluster its input folder
    travels to the node and its output folder comes back; the node does not see the driver's
    files. Mutants seen to fail: no progress forwarding from the node (the job is never
    released), LogAssembler.finish appending the whole log again (the line is there twice), the
    cluster started without the bind mount (the node sees the probe)."""
    if where == "cluster":
        cluster = request.getfixturevalue("unshared_cluster")
        driver_dir, shared = cluster.hidden / f"jobs-{os.getpid()}", cluster.shared
        executor = RayExecutor(workers=2, address=cluster.address, pythonpath=[TESTS_DIR])
    else:
        cluster, driver_dir, shared = None, tmp_path / "driver", tmp_path
        executor = LocalExecutor(workers=2, pythonpath=[TESTS_DIR])
    src = driver_dir / "src"
    src.mkdir(parents=True)
    for name in ("a.txt", "b.txt"):
        (src / name).write_text(f"contents of {name}\n")
    probe = driver_dir / "probe.txt"
    probe.write_text("only the driver sees this on the cluster")
    jobs = []
    for i in range(2):
        jobs.append(Job(f"j{i}", "fixtures.pipeline:ship_job",
                        {"src": str(src), "out_dir": str(driver_dir / f"out{i}"), "release": str(shared / f"{where}-go{i}"),
                         "probe": str(probe)}, log_path=str(driver_dir / "logs" / f"j{i}.log"), timeout_s=200,
                        paths={"src": node_files.IN, "out_dir": node_files.OUT}))
    seen = []

    def on_progress(job_id, done, total):
        seen.append((job_id, done, total))
        log = driver_dir / "logs" / f"{job_id}.log"
        if done == 1 and log.exists() and "ship_job: 2 files on host" in log.read_text():
            (shared / f"{where}-go{job_id[1:]}").touch()

    try:
        results = {r.job.id: r for r in run_jobs(executor, jobs, retries=0, on_progress=on_progress)}
    finally:
        executor.close()
    for i in range(2):
        res = results[f"j{i}"]
        assert res.ok, res.error
        assert res.value["names"] == ["a.txt", "b.txt"]
        assert (f"j{i}", 1, 2) in seen and (f"j{i}", 2, 2) in seen
        out = driver_dir / f"out{i}"
        assert json.loads((out / "names.json").read_text()) == ["a.txt", "b.txt"]
        assert (out / "copies" / "b.txt").read_text() == "CONTENTS OF B.TXT\n"
        log = (driver_dir / "logs" / f"j{i}.log").read_text()
        assert log.count("ship_job: 2 files on host") == 1 and log.count(f"job j{i} (fixtures.pipeline:ship_job)") == 1
        if cluster is None:
            assert res.value["sees_probe"] and res.node["id"].startswith("local:")
        else:
            assert not res.value["sees_probe"]  # the node really does not share the driver's disk
            assert res.node["id"] in cluster.workers
            assert f"=== on node {res.node['id']}" in log
            assert res.transfer["sent_bytes"] > 0 and res.transfer["returned_bytes"] > 0
            assert not list(out.glob(f"{node_files.INCOMING_PREFIX}*"))


# ---- whole builds -----------------------------------------------------------------------------

def test_build_on_a_cluster_without_shared_disk_equals_the_local_build(unshared_cluster, local_reference,
                                                                       tiny_berries_src):
    """Berries and dataset folder where no node can see them; every berry renders on a worker
    node; shards, samples and annotations are byte-identical to the local executor's, the node of
    each berry is in the manifest, its record and its log, and a rerun renders nothing.
    Mutant seen to fail: the driver not unpacking the returned shards (the build fails: no shards)."""
    base = unshared_cluster.hidden / "identical"
    berries = copy_berries(tiny_berries_src, base / "berries")
    out = base / "ds"
    cfg = _config_file(base.parent / "identical.yaml", berries, out)
    proc = _build(cfg, "--address", unshared_cluster.address)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    manifest = load_manifest(out)
    assert _shards(manifest) == _shards(local_reference) and len(manifest["shards"]) == 3
    assert manifest["samples"] == local_reference["samples"]
    assert _samples_on_disk(out) == sorted(f"{b}__{v:03d}" for b in BERRIES for v in range(VIEWS))
    assert verify_dataset(out) == []
    nodes = manifest["extra"]["build"]["render_nodes"]
    assert sorted(nodes) == list(BERRIES) and set(nodes.values()) <= set(unshared_cluster.workers)
    assert manifest["extra"]["build"]["shared_fs"] is False
    for b in BERRIES:
        assert json.loads((out / "state" / f"{b}.json").read_text())["node"] == nodes[b]
        log = (out / "logs" / f"{b}.log").read_text()
        # the node's header, the job's own line and Blender's output, streamed back from the node
        assert log.count(f"=== on node {nodes[b]}") == 1 and "job process pid" in log
        assert "Blender" in log or "Saved:" in log, log[-2000:]
    again = _build(cfg, "--address", unshared_cluster.address)
    assert again.returncode == 0 and "0 rendered, 3 up to date" in again.stdout, again.stdout + again.stderr


def test_shared_fs_mode_on_the_same_cluster(unshared_cluster, local_reference, tiny_berries_src):
    """--shared-fs where the nodes see the folders gives the local build's shards; where they do
    not, each berry fails with a message that names the missing folder and the option.
    Mutant seen to fail: no check on the node (the job's own bare error about berry.yaml)."""
    base = unshared_cluster.shared / "sharedfs"
    berries = copy_berries(tiny_berries_src, base / "berries", ids={"b0", "b1"})
    cfg = _config_file(base / "c.yaml", berries, base / "ds", shared_fs=True)
    proc = _build(cfg, "--address", unshared_cluster.address)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    manifest = load_manifest(base / "ds")
    assert _shards(manifest) == _shards(local_reference, ("b0", "b1"))
    assert manifest["extra"]["build"]["shared_fs"] is True
    assert set(manifest["extra"]["build"]["render_nodes"].values()) <= set(unshared_cluster.workers)

    hidden = unshared_cluster.hidden / "sharedfs-wrong"
    berries = copy_berries(tiny_berries_src, hidden / "berries", ids={"b0"})
    cfg = _config_file(hidden.parent / "wrong.yaml", berries, hidden / "ds", retries=0)
    proc = _build(cfg, "--address", unshared_cluster.address, "--shared-fs")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "does not exist on node" in proc.stderr and "leave out --shared-fs" in proc.stderr, proc.stderr


def test_a_node_running_another_straw3d_is_refused(unshared_cluster, tmp_path, tiny_berries_src):
    """One more node whose workers import another Straw3D (a copy of the package with another
    version, first on that node's PYTHONPATH, as a stale install would be): the build refuses to
    start, names the node and both versions, and says what to install; nothing is rendered.
    Mutant seen to fail: version_problem finding no difference (the build runs on that node)."""
    fake = tmp_path / "other_install"
    shutil.copytree(REPO / "straw3d", fake / "straw3d", ignore=shutil.ignore_patterns("__pycache__"))
    init = fake / "straw3d" / "__init__.py"
    init.write_text(init.read_text().replace(f'__version__ = "{__version__}"', '__version__ = "0.0.1"'))
    node = unshared_cluster.add(env={"PYTHONPATH": str(fake)})
    try:
        base = unshared_cluster.hidden / "version"
        berries = copy_berries(tiny_berries_src, base / "berries", ids={"b0"})
        cfg = _config_file(base.parent / "version.yaml", berries, base / "ds")
        # From outside the checkout: Ray puts the driver's working folder first on every
        # worker's path, which would hide the node's own install behind this checkout.
        proc = _build(cfg, "--address", unshared_cluster.address, cwd=tmp_path)
    finally:
        unshared_cluster.remove(node)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    err = proc.stderr
    assert "refusing to build on nodes that run another Straw3D" in err, err
    assert f"node {node[:12]}" in err and "runs straw3d 0.0.1" in err and f"this driver runs straw3d {__version__}" in err
    assert f"install this driver's Straw3D ({__version__}, the same commit) on every node" in err
    assert "make ray-node HEAD=" in err and "Traceback" not in err
    assert not (base / "ds" / "state").exists() or not list((base / "ds" / "state").glob("*.json"))


def test_photo_sets_travel_to_the_node_for_reconstruction(unshared_cluster, tmp_path):
    """A photo set the nodes cannot see reaches the node with its job: the reconstruction there
    counts its 3 (too few) photos, and the error names the driver's folder, not the node's copy.
    Mutant seen to fail: the node's error passed on unchanged (it names the node's copy)."""
    base = unshared_cluster.hidden / "photos"
    photos = base / "photos" / "newberry"
    photos.mkdir(parents=True)
    for i in range(3):
        (photos / f"{i:03d}.jpg").write_bytes(b"\xff\xd8\xff\xe0 truncated")
    cfg = _config_file(base.parent / "photos.yaml", base / "berries", base / "ds", retries=0,
                       photos=str(base / "photos"))
    proc = _build(cfg, "--address", unshared_cluster.address)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "- newberry (1 attempts): reconstruct: InputError:" in proc.stderr, proc.stderr
    assert f"{photos}: found 3 photos" in proc.stderr, proc.stderr
    assert "=== on node " in (base / "ds" / "logs" / "newberry.log").read_text()


# Last in this module: it takes a worker node away from the module's cluster.
def test_a_node_removed_mid_build_and_the_build_still_completes(unshared_cluster, local_reference,
                                                                tiny_berries_src):
    """b0's job process is caught the moment it starts on a worker node (the process table is
    watched, not the log, which arrives a second later, when a tiny job may be done) and frozen,
    so that it cannot finish first; then its node is removed. b0 is sent again to the other node
    and the build completes with the local build's shards, every sample once, verify clean.
    Mutant seen to fail: run_jobs not sending a lost attempt again (with retries 0, b0 fails)."""
    base = unshared_cluster.hidden / "nodeloss"
    berries = copy_berries(tiny_berries_src, base / "berries")
    out = base / "ds"
    cfg = _config_file(base.parent / "nodeloss.yaml", berries, out, retries=0)
    proc = _build(cfg, "--address", unshared_cluster.address, wait=False)
    try:
        caught = _catch_job("b0", set(unshared_cluster.workers), proc, deadline=time.time() + 300)
        assert caught is not None, "b0's job did not start on a worker node within 300 s"
        job, victim = caught
        frozen = _freeze(job)
        assert frozen, f"b0's job (pid {job.pid}) ended before it could be frozen"
        unshared_cluster.remove(victim)
        for p in frozen:
            _kill(p)
        stdout, stderr = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stdout + stderr
    manifest = load_manifest(out)
    assert _shards(manifest) == _shards(local_reference)
    assert _samples_on_disk(out) == sorted(f"{b}__{v:03d}" for b in BERRIES for v in range(VIEWS))
    assert verify_dataset(out) == []
    survivor = unshared_cluster.workers[0]
    assert manifest["extra"]["build"]["render_nodes"]["b0"] == survivor != victim
    text = (out / "logs" / "b0.log").read_text()
    assert f"=== on node {victim}" in text and f"=== on node {survivor}" in text
    assert "attempt lost with its node (NodeDiedError)" in text and "attempt 1 of 1, sent again after 1 lost" in text


def _catch_job(berry: str, nodes: set[str], build: subprocess.Popen, deadline: float):
    """(job process, node id) of ``berry``'s render job once it runs under one of ``nodes``'
    raylets: a ``straw3d.pipeline.job_main`` process whose job file names the berry."""
    while time.time() < deadline:
        assert build.poll() is None, "the build ended before a node could be removed: " + build.stderr.read()
        for p in psutil.process_iter(["cmdline"]):
            cmd = p.info["cmdline"] or []
            if "straw3d.pipeline.job_main" not in cmd:
                continue
            try:
                node = next((a.split("=", 1)[1] for q in p.parents() for a in q.cmdline()
                             if a.startswith("--node_id=")), None)
                job = json.loads(Path(cmd[cmd.index("straw3d.pipeline.job_main") + 1]).read_text())
            except (psutil.Error, OSError, ValueError, IndexError):
                continue
            if node in nodes and Path(job["kwargs"].get("berry_dir", "")).name == berry:
                return p, node
        time.sleep(0.01)
    return None


def _freeze(top: psutil.Process) -> list[psutil.Process]:
    """SIGSTOP a process, then its descendants (it cannot start more while stopped)."""
    try:
        top.send_signal(signal.SIGSTOP)
        procs = [top] + top.children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    for p in procs[1:]:
        try:
            p.send_signal(signal.SIGSTOP)
        except psutil.NoSuchProcess:
            pass
    return procs


def _kill(p: psutil.Process) -> None:
    try:
        p.kill()
        p.wait(timeout=10)
    except (psutil.NoSuchProcess, psutil.TimeoutExpired):
        pass
