"""Where the per-berry jobs run: local worker processes, or tasks on a Ray cluster.

Both executors run the *same* thing for a job: :func:`run_job_process`, which starts a fresh
Python process (``straw3d.pipeline.job_main``) for it, enforces its timeout by killing the whole
process tree (the job and its Blender worker), and returns an outcome dict. The local executor
calls it from N threads; the Ray executor (``ray_executor.py``) calls it inside Ray tasks, on
nodes that need not share the driver's disk (the job's files travel with it, ``node_files.py``).
Retries are the driver's business (:func:`run_jobs`), never Ray's, so that both executors retry
identically.

An executor is a small interface, all of it called from the driver's thread by :func:`run_jobs`:

- ``workers``: how many jobs to keep in flight;
- ``submit(job, header, key) -> concurrent.futures.Future``: start one attempt (``key`` names it);
- ``collect(job, key, future) -> dict``: the attempt's outcome, ``{"ok", "value" | "error",
  "seconds"}`` plus ``"node"`` (where it ran), ``"transfer"`` (bytes and seconds spent moving
  files) and ``"lost": True`` when the attempt died with its machine rather than of its own fault;
- ``events() -> [(job_id, done, total)]``: progress reported by running jobs since the last call;
- ``close()``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import queue as queue_mod
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from straw3d import REPO_ROOT
from straw3d.errors import Straw3DError
from straw3d.processes import run_json_process

# A job lost with its node (not its own failure) is sent again this many times at most, on top
# of its retries, so that a shrinking cluster cannot fail a healthy berry.
MAX_LOST = 3
EVENT_INTERVAL_S = 0.5


@dataclass
class Job:
    """One unit of work: call ``fn`` ("module:function") with ``kwargs`` in a fresh process.

    ``paths`` names the keyword arguments that are paths on the driver's disk, by role
    (``node_files.IN`` / ``OUT`` / ``LOG``), so that an executor whose machines do not share that
    disk can carry them; ``include`` lists, per ``IN`` folder, the only files the job needs.
    """

    id: str
    fn: str
    kwargs: dict = field(default_factory=dict)
    log_path: str | None = None
    timeout_s: float | None = None
    paths: dict[str, str] = field(default_factory=dict)
    include: dict[str, list[str]] = field(default_factory=dict)


@dataclass
class JobResult:
    job: Job
    ok: bool
    value: object = None
    error: str = ""
    attempts: int = 0
    seconds: float = 0.0
    errors: list[str] = field(default_factory=list)  # one per failed attempt
    node: dict = field(default_factory=dict)  # where the last attempt ran: {"id", "ip", "hostname"}
    transfer: dict = field(default_factory=dict)  # of the last attempt: bytes and seconds moving files
    lost: int = 0  # attempts lost with their node (sent again, not counted in attempts)


def local_node() -> dict:
    host = socket.gethostname()
    return {"id": f"local:{host}", "ip": "127.0.0.1", "hostname": host}


def run_job_process(fn: str, kwargs: dict, log_path: str | None = None, timeout_s: float | None = None,
                    pythonpath: list[str] | None = None, header: str = "",
                    on_progress: Callable[[int, int], None] | None = None,
                    poll: Callable[[], None] | None = None) -> dict:
    """Run one job in a new interpreter; returns ``{"ok", "value" | "error", "seconds"}``.

    Never raises for a failing job: a crash, a non-zero exit and a timeout all come back as
    ``ok: False`` with a message (and the log's tail), so the caller decides about retries.
    ``on_progress(done, total)`` is called as the job reports progress; ``poll()`` every
    :data:`EVENT_INTERVAL_S` while it runs.
    """
    from straw3d.pipeline.job_main import PROGRESS_ENV

    t0 = time.time()
    extra = [str(REPO_ROOT)] + [str(p) for p in pythonpath or []]
    env = {"PYTHONPATH": os.pathsep.join(extra + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))}
    with tempfile.TemporaryDirectory(prefix="straw3d-progress-") as tmp:
        progress_file = Path(tmp) / "progress.json"
        env[PROGRESS_ENV] = str(progress_file)
        seen = [None]

        def forward() -> None:
            if on_progress is not None:
                try:
                    p = json.loads(progress_file.read_text())
                except (OSError, ValueError):
                    return
                if (p["done"], p["total"]) != seen[0]:
                    seen[0] = (p["done"], p["total"])
                    on_progress(int(p["done"]), int(p["total"]))
            if poll is not None:
                poll()

        out = run_json_process("straw3d.pipeline.job_main", {"fn": fn, "kwargs": kwargs}, timeout_s=timeout_s, env=env,
                               log_path=log_path, log_header=header, tail_bytes=1500,
                               poll=forward if (on_progress or poll) else None, poll_interval_s=EVENT_INTERVAL_S)
        if on_progress or poll:
            forward()  # what the job reported after the last poll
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
        self._events: queue_mod.SimpleQueue = queue_mod.SimpleQueue()
        self._node = local_node()

    def submit(self, job: Job, header: str = "", key: str = "") -> cf.Future:
        def progress(done: int, total: int) -> None:
            self._events.put((job.id, done, total))

        return self._pool.submit(run_job_process, job.fn, job.kwargs, job.log_path, job.timeout_s,
                                 self.pythonpath, header, progress)

    def collect(self, job: Job, key: str, future: cf.Future) -> dict:
        try:
            out = future.result()
        except Exception as e:  # noqa: BLE001 - a bug in the runner itself: report it with the berry
            out = {"ok": False, "error": f"{type(e).__name__}: {e}", "seconds": 0.0}
        out["node"] = self._node
        return out

    def events(self) -> list[tuple[str, int, int]]:
        out = []
        while True:
            try:
                out.append(self._events.get_nowait())
            except queue_mod.Empty:
                return out

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def make_executor(kind: str, workers: int, address: str | None = None, pythonpath=None, shared_fs: bool = False):
    if kind == "local":
        return LocalExecutor(workers, pythonpath)
    if kind == "ray":
        from straw3d.pipeline.ray_executor import RayExecutor

        return RayExecutor(workers, address, pythonpath, shared_fs=shared_fs)
    raise Straw3DError(f"unknown executor {kind!r}: expected local or ray")


def run_jobs(executor, jobs: Iterable[Job], retries: int = 1,
             on_result: Callable[[JobResult], None] | None = None,
             on_progress: Callable[[str, int, int], None] | None = None) -> list[JobResult]:
    """Run every job, keeping at most ``executor.workers`` in flight; a failed job is tried again
    up to ``retries`` more times (fresh process each time), and an attempt lost with its node up
    to :data:`MAX_LOST` more times besides. ``on_result`` is called once per job, in the driver's
    thread, when it has finally succeeded or failed; ``on_progress(job_id, done, total)`` as
    running jobs report progress."""
    queue = list(jobs)[::-1]
    attempts: dict[str, int] = {}
    lost: dict[str, int] = {}
    errors: dict[str, list[str]] = {}
    seconds: dict[str, float] = {}
    in_flight: dict[cf.Future, tuple[Job, str]] = {}
    results: list[JobResult] = []

    def start(job: Job, resend: bool = False) -> None:
        if resend:
            lost[job.id] = lost.get(job.id, 0) + 1
        else:
            attempts[job.id] = attempts.get(job.id, 0) + 1
        n, k = attempts[job.id], lost.get(job.id, 0)
        header = (f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} job {job.id} ({job.fn}) "
                  f"attempt {n} of {retries + 1}" + (f", sent again after {k} lost" if k else "") + " ===")
        key = f"{job.id}#{n}.{k}"
        in_flight[executor.submit(job, header, key)] = (job, key)

    while queue or in_flight:
        while queue and len(in_flight) < executor.workers:
            start(queue.pop())
        done, _ = cf.wait(list(in_flight), timeout=EVENT_INTERVAL_S, return_when=cf.FIRST_COMPLETED)
        for job_id, n_done, total in executor.events():
            if on_progress:
                on_progress(job_id, n_done, total)
        for fut in done:
            job, key = in_flight.pop(fut)
            out = executor.collect(job, key, fut)
            seconds[job.id] = seconds.get(job.id, 0.0) + float(out.get("seconds", 0.0))
            if out.get("ok"):
                res = JobResult(job, True, out.get("value"), "", attempts[job.id], seconds[job.id],
                                errors.get(job.id, []), out.get("node") or {}, out.get("transfer") or {},
                                lost.get(job.id, 0))
            else:
                errors.setdefault(job.id, []).append(out.get("error", "unknown error"))
                if out.get("lost") and lost.get(job.id, 0) < MAX_LOST:
                    start(job, resend=True)
                    continue
                if attempts[job.id] <= retries:
                    start(job)
                    continue
                res = JobResult(job, False, None, errors[job.id][-1], attempts[job.id], seconds[job.id], errors[job.id],
                                out.get("node") or {}, out.get("transfer") or {}, lost.get(job.id, 0))
            results.append(res)
            if on_result:
                on_result(res)
    return results
