"""Where the per-berry jobs run: local worker processes, or tasks on a Ray cluster.

Both executors run the *same* thing for a job: :func:`run_job_process`, which starts a fresh
Python process (``straw3d.pipeline.job_main``) for it, enforces its timeout by killing the whole
process tree (the job and its Blender worker), and returns an outcome dict. The local executor
calls it from N threads; the Ray executor calls it inside Ray tasks, so on a cluster every node
runs jobs exactly as a laptop does and writes shards to the shared output path. Retries are the
driver's business (:func:`run_jobs`), never Ray's, so that both executors retry identically.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

from straw3d import REPO_ROOT
from straw3d.errors import Straw3DError
from straw3d.json_process import run_json_process



@dataclass
class Job:
    """One unit of work: call ``fn`` ("module:function") with ``kwargs`` in a fresh process."""

    id: str
    fn: str
    kwargs: dict = field(default_factory=dict)
    log_path: str | None = None
    timeout_s: float | None = None


@dataclass
class JobResult:
    job: Job
    ok: bool
    value: object = None
    error: str = ""
    attempts: int = 0
    seconds: float = 0.0
    errors: list[str] = field(default_factory=list)  # one per failed attempt


def run_job_process(fn: str, kwargs: dict, log_path: str | None = None, timeout_s: float | None = None,
                    pythonpath: list[str] | None = None, header: str = "") -> dict:
    """Run one job in a new interpreter; returns ``{"ok", "value" | "error", "seconds"}``.

    Never raises for a failing job: a crash, a non-zero exit and a timeout all come back as
    ``ok: False`` with a message (and the log's tail), so the caller decides about retries.
    """
    t0 = time.time()
    extra = [str(REPO_ROOT)] + [str(p) for p in pythonpath or []]
    env = {"PYTHONPATH": os.pathsep.join(extra + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))}
    out = run_json_process("straw3d.pipeline.job_main", {"fn": fn, "kwargs": kwargs}, timeout_s=timeout_s, env=env,
                           log_path=log_path, log_header=header, tail_bytes=1500)
    if out.timed_out:
        problem = f"timed out after {timeout_s:.0f} s (job process tree killed)"
    else:
        problem = None if out.returncode == 0 else f"job process exited with code {out.returncode}"
    result = out.result
    if result is not None and result.get("ok") and problem is None:
        result["seconds"] = time.time() - t0
        return result
    message = (result or {}).get("error") or problem or "job process wrote no result"
    if problem and result and result.get("error"):
        message = result["error"]
    if not (result and result.get("error")):
        tail = out.log_tail.decode(errors="replace").strip()
        if tail:
            message += f"\n  log tail ({out.log}):\n    " + "\n    ".join(tail.splitlines()[-12:])
    return {"ok": False, "error": message, "seconds": time.time() - t0}


class LocalExecutor:
    """``workers`` jobs at once, each in its own fresh process on this machine."""

    name = "local"

    def __init__(self, workers: int = 1, pythonpath: list[str] | None = None):
        self.workers = int(workers)
        self.pythonpath = pythonpath
        self._pool = cf.ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="straw3d-job")

    def submit(self, job: Job, header: str = "") -> cf.Future:
        return self._pool.submit(run_job_process, job.fn, job.kwargs, job.log_path, job.timeout_s,
                                 self.pythonpath, header)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """The same job processes, started by Ray tasks: on an existing cluster (``address``) or a
    private local instance on 127.0.0.1 (``address=None``), which is shut down on close."""

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None, pythonpath: list[str] | None = None,
                 cpus_per_job: float = 1.0):
        try:
            import ray
        except ImportError:
            raise Straw3DError("--executor ray needs Ray: pip install 'straw3d[ray]'") from None
        self._ray = ray
        self.workers = int(workers)
        self.pythonpath = pythonpath
        self._owns = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(address="local", num_cpus=max(self.workers, 1), include_dashboard=False,
                         _node_ip_address="127.0.0.1", log_to_driver=False)
                self._owns = True
        # max_retries=0: a failed job is retried by run_jobs, the same way as locally.
        self._remote = ray.remote(num_cpus=cpus_per_job, max_retries=0)(run_job_process)

    def submit(self, job: Job, header: str = "") -> cf.Future:
        ref = self._remote.remote(job.fn, job.kwargs, job.log_path, job.timeout_s, self.pythonpath, header)
        return ref.future()

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()


def make_executor(kind: str, workers: int, address: str | None = None, pythonpath=None):
    if kind == "local":
        return LocalExecutor(workers, pythonpath)
    if kind == "ray":
        return RayExecutor(workers, address, pythonpath)
    raise Straw3DError(f"unknown executor {kind!r}: expected local or ray")


def run_jobs(executor, jobs: Iterable[Job], retries: int = 1,
             on_result: Callable[[JobResult], None] | None = None) -> list[JobResult]:
    """Run every job, keeping at most ``executor.workers`` in flight; a failed job is tried again
    up to ``retries`` more times (fresh process each time). ``on_result`` is called once per job,
    in the driver's thread, when it has finally succeeded or failed."""
    queue = list(jobs)[::-1]
    attempts: dict[str, int] = {}
    errors: dict[str, list[str]] = {}
    seconds: dict[str, float] = {}
    in_flight: dict[cf.Future, Job] = {}
    results: list[JobResult] = []

    def start(job: Job) -> None:
        attempts[job.id] = attempts.get(job.id, 0) + 1
        header = (f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} job {job.id} ({job.fn}) "
                  f"attempt {attempts[job.id]} of {retries + 1} ===")
        in_flight[executor.submit(job, header)] = job

    while queue or in_flight:
        while queue and len(in_flight) < executor.workers:
            start(queue.pop())
        done, _ = cf.wait(list(in_flight), return_when=cf.FIRST_COMPLETED)
        for fut in done:
            job = in_flight.pop(fut)
            try:
                out = fut.result()
            except Exception as e:  # noqa: BLE001 - a Ray task lost with its node, say
                out = {"ok": False, "error": f"{type(e).__name__}: {e}", "seconds": 0.0}
            seconds[job.id] = seconds.get(job.id, 0.0) + float(out.get("seconds", 0.0))
            if out.get("ok"):
                res = JobResult(job, True, out.get("value"), "", attempts[job.id], seconds[job.id], errors.get(job.id, []))
            else:
                errors.setdefault(job.id, []).append(out.get("error", "unknown error"))
                if attempts[job.id] <= retries:
                    start(job)
                    continue
                res = JobResult(job, False, None, errors[job.id][-1], attempts[job.id], seconds[job.id], errors[job.id])
            results.append(res)
            if on_result:
                on_result(res)
    return results
