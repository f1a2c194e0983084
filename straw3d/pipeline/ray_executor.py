"""The Ray executor: the same job processes as locally, started by Ray tasks on a cluster's nodes.

By default no node is assumed to share the driver's disk (docs/pipeline.md, "Clusters"): a
job's input paths are packed on the driver and put into Ray's object store, the task unpacks
them into a temporary folder on its node, runs the job there (:func:`run_job_process`, a fresh
process, which starts Blender), and returns what the job wrote (``node_files.OUT`` folders) with
its result; the driver unpacks that into its own folders and commits it exactly as a local
build does. Log bytes and progress travel while the job runs, through a small actor on the
driver's node that the driver drains. With ``shared_fs=True`` the paths are passed as they are
and every node must see them at the same place (the old mode; checked on the node).

Before any job, every node is asked which Straw3D it runs: a cluster whose nodes run another
version (or other sources, or another bpy: anything in ``fingerprint.code_version``) is refused,
because their shards would not match the input hashes the driver records. Each task checks
again on its node, for nodes that join later.

Only this module's plain functions run in Ray's long-lived worker processes (they are pickled
by reference and imported from the node's own install); bpy is never imported there.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import socket
import tempfile
import time

from straw3d import __version__
from straw3d.errors import Straw3DError
from straw3d.pipeline import node_files
from straw3d.pipeline.executors import Job, run_job_process

VERSION_CHECK_TIMEOUT_S = 180.0
INSTALL_HINT = (f"install this driver's Straw3D ({__version__}, the same commit) on every node: in a checkout "
                f"of that commit, `make ray-node HEAD=<head>:6379` (or pip install '.[ray]' and `ray start`); "
                f"docs/pipeline.md, 'Clusters'")


# ---- run on the nodes (inside Ray worker processes) -----------------------------------------

def node_info() -> dict:
    import ray

    ctx = ray.get_runtime_context()
    return {"id": ctx.get_node_id(), "ip": ray.util.get_node_ip_address(), "hostname": socket.gethostname(),
            "pid": os.getpid()}


def node_report() -> dict:
    """What this node runs: the version check compares ``code_version`` with the driver's."""
    import straw3d
    from straw3d.pipeline.fingerprint import code_version

    return {"node": node_info(), "straw3d": straw3d.__version__, "code_version": code_version(),
            "root": str(straw3d.REPO_ROOT)}


def version_problem(report: dict, expected: str) -> str | None:
    if report["code_version"] == expected:
        return None
    n = report["node"]
    return (f"node {n['id'][:12]} ({n['ip']}, host {n['hostname']}) runs straw3d {report['straw3d']} "
            f"(code {report['code_version']}, from {report['root']}); this driver runs straw3d {__version__} "
            f"(code {expected})")


class Monitor:
    """A mailbox on the driver's node: tasks push log chunks and progress, the driver drains."""

    def __init__(self):
        self._events: list = []

    def push(self, events: list) -> None:
        self._events.extend(events)

    def drain(self) -> list:
        events, self._events = self._events, []
        return events


def run_on_node(spec: dict, monitor, *inputs: bytes) -> dict:
    """One attempt of one job, as a Ray task on whichever node Ray chose."""
    report = node_report()
    problem = version_problem(report, spec["code_version"])
    node = report["node"]
    if problem:
        return {"ok": False, "error": f"{problem}: {INSTALL_HINT}", "seconds": 0.0, "node": node}
    key = spec["key"]
    header = spec["header"] + f"\n=== on node {node['id']} ({node['ip']}, host {node['hostname']}, ray worker pid {node['pid']}) ==="
    pending: list = []

    def progress(done: int, total: int) -> None:
        pending.append(("progress", key, spec["job_id"], done, total))

    def flush(tail: node_files.LogTail | None = None, wait: bool = False) -> None:
        if tail is not None:
            offset, data = tail.read_new()
            if data:
                pending.append(("log", key, offset, data))
        if pending:
            try:
                ref = monitor.push.remote(list(pending))
                if wait:
                    import ray

                    ray.get(ref, timeout=30)
            except Exception:  # noqa: BLE001 - the mailbox is only for liveness; the result carries all
                pass
            pending.clear()

    if spec["shared_fs"]:
        # The inputs, and the dataset folder (its logs/ folder, made by the driver) must be here.
        needed = [spec["kwargs"][k] for k, role in sorted(spec["paths"].items()) if role == node_files.IN]
        needed += [os.path.dirname(p) for p in [spec["log_path"]] if p]
        missing = [p for p in needed if not os.path.exists(p)]
        if missing:
            return {"ok": False, "seconds": 0.0, "node": node,
                    "error": f"{missing[0]} does not exist on node {node['id'][:12]} (host {node['hostname']}): "
                             f"shared_fs needs the berries and dataset folders at the same path on every node; "
                             f"leave out --shared-fs (build.shared_fs: false) to send them with each job"}
        out = run_job_process(spec["fn"], spec["kwargs"], spec["log_path"], spec["timeout_s"], spec["pythonpath"],
                              header, on_progress=progress, poll=flush)
        flush()
        out["node"] = node
        return out
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix=f"straw3d-{spec['job_id']}-") as tmp:
        kwargs, outs, log = node_files.localise(spec["kwargs"], spec["paths"], dict(zip(spec["inputs"], inputs)), tmp)
        unpack_s = time.time() - t0
        tail = node_files.LogTail(log)
        # Where the attempt runs reaches the driver's log before the job starts, even if this
        # node dies a moment later.
        log.write_text(header + "\n")
        flush(tail, wait=True)
        out = run_job_process(spec["fn"], kwargs, str(log), spec["timeout_s"], spec["pythonpath"], "",
                              on_progress=progress, poll=lambda: flush(tail))
        flush(tail)
        if not out.get("ok"):
            out["error"] = _driver_paths(out.get("error", ""), kwargs, spec["kwargs"], spec["paths"])
        t1 = time.time()
        if out.get("ok"):
            out["files"] = {k: node_files.pack_folder_contents(d) for k, d in outs.items()}
        out["log"] = log.read_bytes() if log.exists() else b""
        out["node_transfer"] = {"unpack_s": unpack_s, "pack_outputs_s": time.time() - t1}
    out["node"] = node
    return out


def _driver_paths(message: str, local: dict, driver: dict, paths: dict) -> str:
    """An error names the file the user knows: the driver's path, not this node's copy."""
    for key in sorted(paths, key=lambda k: -len(str(local.get(k, "")))):
        if local.get(key) and driver.get(key):
            message = message.replace(str(local[key]), str(driver[key]))
    return message


# ---- on the driver --------------------------------------------------------------------------

def _lost_errors(ray) -> tuple[type, ...]:
    """Failures of the machine, not of the job: the attempt is sent again (run_jobs)."""
    e = ray.exceptions
    return (e.WorkerCrashedError, e.NodeDiedError, e.ObjectLostError, e.LocalRayletDiedError)


class RayExecutor:
    """Jobs as Ray tasks: on an existing cluster (``address``) or a private local instance on
    127.0.0.1 (``address=None``), which is shut down on close. ``shared_fs``: pass paths as they
    are instead of sending files (every node must then see them at the same path)."""

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None, pythonpath: list[str] | None = None,
                 cpus_per_job: float = 1.0, shared_fs: bool = False):
        try:
            import ray
        except ImportError:
            raise Straw3DError("--executor ray needs Ray: pip install 'straw3d[ray]'") from None
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from straw3d.pipeline.fingerprint import code_version

        self._ray = ray
        self.workers = int(workers)
        self.pythonpath = pythonpath
        self.shared_fs = bool(shared_fs)
        self.address = address
        self._owns = False
        # A connection this executor opens, it closes (a private instance stops with it; a
        # cluster only loses this driver).
        if not ray.is_initialized():
            if address:
                try:
                    ray.init(address=address, log_to_driver=False)
                except (ConnectionError, RuntimeError, ValueError, ray.exceptions.AuthenticationError) as e:
                    hint = ("" if os.environ.get("RAY_AUTH_MODE") else
                            "; if the cluster uses Ray's token authentication (`make ray-head` does), run "
                            "with RAY_AUTH_MODE=token and its token in ~/.ray/auth_token or RAY_AUTH_TOKEN")
                    raise Straw3DError(f"cannot connect to the Ray cluster at {address} (--address): {e}{hint}") from None
            else:
                ray.init(address="local", num_cpus=max(self.workers, 1), include_dashboard=False,
                         _node_ip_address="127.0.0.1", log_to_driver=False)
            self._owns = True
        self.code_version = code_version()
        try:
            self.nodes = check_cluster(ray, self.code_version, address)
            here = ray.get_runtime_context().get_node_id()
            self._monitor = ray.remote(Monitor).options(
                num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=True)).remote()
        except BaseException:
            self.close()
            raise
        # max_retries=0: a failed job is retried by run_jobs, the same way as locally.
        self._task = ray.remote(run_on_node).options(num_cpus=cpus_per_job, max_retries=0)
        self._logs = node_files.LogAssembler()
        self._sent: dict[str, dict] = {}
        self._log_paths: dict[str, str | None] = {}  # attempt key -> the driver's log file

    def submit(self, job: Job, header: str = "", key: str = "") -> cf.Future:
        ray = self._ray
        inputs, refs, stats = [], [], {"sent_bytes": 0, "pack_s": 0.0, "submitted": time.time()}
        if not self.shared_fs:
            t0 = time.time()
            for k, role in sorted(job.paths.items()):
                if role == node_files.IN:
                    blob = node_files.pack(job.kwargs[k], job.include.get(k))
                    stats["sent_bytes"] += len(blob)
                    inputs.append(k)
                    refs.append(ray.put(blob))
            stats["pack_s"] = time.time() - t0
        self._sent[key] = stats
        if not self.shared_fs:
            self._log_paths[key] = job.log_path
        spec = {"key": key, "job_id": job.id, "fn": job.fn, "kwargs": job.kwargs, "paths": dict(job.paths),
                "inputs": inputs, "log_path": job.log_path, "timeout_s": job.timeout_s, "pythonpath": self.pythonpath,
                "header": header, "shared_fs": self.shared_fs, "code_version": self.code_version}
        stats["spec_bytes"] = len(json.dumps(spec))
        return self._task.remote(spec, self._monitor, *refs).future()

    def collect(self, job: Job, key: str, future: cf.Future) -> dict:
        stats = self._sent.pop(key, {})
        self._log_paths.pop(key, None)
        try:
            out = future.result()
        except _lost_errors(self._ray) as e:
            first = (str(e).strip().splitlines() or [""])[0].split(". This can happen")[0]
            msg = f"attempt lost with its node ({type(e).__name__}): {first}"
            self._logs.finish(key, job.log_path, note=f"=== {msg} ===")
            return {"ok": False, "lost": True, "error": msg, "seconds": 0.0, "transfer": stats}
        except Exception as e:  # noqa: BLE001 - a bug in the task itself: report it with the berry
            self._logs.finish(key, job.log_path, note=f"=== attempt failed in its Ray task: {type(e).__name__} ===")
            return {"ok": False, "error": f"{type(e).__name__}: {e}", "seconds": 0.0, "transfer": stats}
        if not self.shared_fs:
            whole = out.pop("log", b"")
            self._logs.finish(key, job.log_path, whole)
            stats["log_bytes"] = len(whole)
            files = out.pop("files", {}) or {}
            stats["returned_bytes"] = sum(len(b) for b in files.values())
            stats.update(out.pop("node_transfer", {}))
            t0 = time.time()
            try:
                for k, blob in sorted(files.items()):
                    node_files.install(blob, job.kwargs[k])
            except (OSError, ValueError, KeyError) as e:
                out = {"ok": False, "error": f"writing what the job sent back into {job.kwargs.get(k)}: {e}",
                       "seconds": out.get("seconds", 0.0), "node": out.get("node")}
            stats["install_s"] = time.time() - t0
        # From submit to here: the job's own seconds plus everything around it (scheduling,
        # sending, unpacking, packing, returning, installing): what benchmarks compare.
        stats["wall_s"] = time.time() - stats.pop("submitted", time.time())
        stats["job_s"] = float(out.get("seconds", 0.0))
        out["transfer"] = stats
        return out

    def events(self) -> list[tuple[str, int, int]]:
        if self._monitor is None:
            return []
        try:
            batch = self._ray.get(self._monitor.drain.remote(), timeout=60)
        except Exception:  # noqa: BLE001 - the mailbox's node is gone: results still carry logs
            self._monitor = None
            return []
        progress = []
        for ev in batch:
            if ev[0] == "log":
                _, key, offset, data = ev
                if key in self._log_paths:
                    self._logs.chunk(key, self._log_paths[key], offset, data)
            else:
                _, key, job_id, done, total = ev
                progress.append((job_id, done, total))
        return progress

    def close(self) -> None:
        monitor, self._monitor = getattr(self, "_monitor", None), None
        if monitor is not None:
            try:
                self._ray.kill(monitor)
            except Exception:  # noqa: BLE001 - already gone with its node
                pass
        if self._owns:
            self._ray.shutdown()
            self._owns = False


def check_cluster(ray, expected: str, address: str | None = None) -> list[dict]:
    """Ask every live node which Straw3D it runs; raise when any differs from ``expected``."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    where = f"the Ray cluster at {address}" if address else "the local Ray instance"
    remote = ray.remote(node_report)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = {remote.options(num_cpus=0, max_retries=0,
                           scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote(): n
            for n in nodes}
    ready, waiting = ray.wait(list(refs), num_returns=len(refs), timeout=VERSION_CHECK_TIMEOUT_S)
    problems, reports = [], []
    for ref in ready:
        n = refs[ref]
        try:
            rep = ray.get(ref)
        except _lost_errors(ray) + (ray.exceptions.TaskUnschedulableError,):
            continue  # left the cluster while we asked (or just before): it runs nothing of ours
        except ray.exceptions.RayError as e:
            cause = (str(e).strip().splitlines() or [type(e).__name__])[-1]
            problems.append(f"node {n['NodeID'][:12]} ({n['NodeManagerAddress']}) cannot run straw3d: {cause}")
            continue
        reports.append(rep)
        p = version_problem(rep, expected)
        if p:
            problems.append(p)
    for ref in waiting:
        n = refs[ref]
        problems.append(f"node {n['NodeID'][:12]} ({n['NodeManagerAddress']}) did not answer the version check "
                        f"within {VERSION_CHECK_TIMEOUT_S:.0f} s")
    if problems:
        raise Straw3DError(f"{where}: refusing to build on nodes that run another Straw3D:\n  "
                           + "\n  ".join(problems) + f"\n{INSTALL_HINT}")
    if not reports:
        raise Straw3DError(f"{where}: no live node answered")
    return reports
