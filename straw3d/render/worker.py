"""Run code that needs Blender in a fresh worker process.

bpy never runs in the calling process: pymeshlab (and anything else bundling an older Embree)
breaks ``import bpy`` once loaded, and a fresh process per chunk of work keeps Blender's memory
from growing over long runs. Scripts live in ``blender_scripts/`` and import bpy first.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from straw3d.errors import Straw3DError


class BlenderWorkerError(Straw3DError):
    pass


def run_blender_script(module: str, job: dict, timeout_s: float | None = None, threads: int | None = None,
                       log_path=None, poll=None, poll_interval_s: float = 0.5) -> dict:
    """Run ``python -m <module> JOB.json RESULT.json`` in a new interpreter and return RESULT.

    ``module`` is a module of ``blender_scripts`` (e.g. ``"blender_scripts.render_views"``); it
    reads the job JSON and writes its result JSON. Stdout/stderr go to ``log_path`` when given.
    ``poll()``, when given, is called every ``poll_interval_s`` while the worker runs (progress).
    Raises :class:`BlenderWorkerError` with the log's tail when the worker fails or times out.
    """
    with tempfile.TemporaryDirectory(prefix="straw3d-job-") as tmp:
        job_path = Path(tmp) / "job.json"
        result_path = Path(tmp) / "result.json"
        job_path.write_text(json.dumps(job))
        env = dict(os.environ)
        if threads:
            env["STRAW3D_BLENDER_THREADS"] = str(int(threads))
        log = Path(log_path) if log_path else Path(tmp) / "worker.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "ab") as log_file:
            proc = subprocess.Popen(
                [sys.executable, "-m", module, str(job_path), str(result_path)],
                stdout=log_file, stderr=subprocess.STDOUT, env=env,
                cwd=Path(__file__).resolve().parents[2],
            )
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            try:
                while True:
                    remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
                    step = remaining if not poll else min(poll_interval_s, remaining or poll_interval_s)
                    try:
                        proc.wait(timeout=step)
                        break
                    except subprocess.TimeoutExpired:
                        if deadline is not None and time.monotonic() >= deadline:
                            raise
                        poll()
                failed = proc.returncode != 0 and f"exit code {proc.returncode}"
            except subprocess.TimeoutExpired:
                failed = f"timed out after {timeout_s:.0f} s"
            finally:
                if proc.poll() is None:  # timed out or interrupted: never leave a Blender behind
                    proc.kill()
                    proc.wait()
            if poll and not failed:
                poll()
        if failed or not result_path.exists():
            tail = log.read_bytes()[-3000:].decode(errors="replace")
            raise BlenderWorkerError(f"Blender worker {module} failed ({failed or 'no result'}); log {log}:\n{tail}")
        return json.loads(result_path.read_text())
