"""Run files: every benchmark writes its raw figures, with the machine and its load, to one file.

``benchmarks/results/runs/<bench>-<UTC time>.json`` holds ``bench``, ``command``, ``date_utc``,
``commit`` at the start (and whether tracked files had uncommitted changes), ``uptime`` (the
``uptime`` line at the start and at the end: the load; ``loadavg`` the same as numbers),
``cpu_model``, ``cpus``, ``threads`` (what the benchmark
ran with), versions, ``parameters`` (every setting that shapes the figures, defaults included:
a script's parsed arguments, a shell benchmark's variables) and ``figures`` (whatever the
benchmark measured, unrounded). ``command`` is the whole command line as run. BENCHMARKS.md
quotes only figures found in such a file and names it.

From Python::

    from runfile import RunFile            # benchmarks/ is on sys.path when a script in it runs
    rf = RunFile("pipeline", threads=2, parameters=vars(args))  # records the start (uptime, time)
    ...
    path = rf.write({"views_per_s": ...})  # records the end and writes the file

From a shell script (train_bench.sh)::

    START=$(python benchmarks/runfile.py start)
    ...
    python benchmarks/runfile.py write train --start "$START" --figures FIGURES.json --command "..." \
        --parameters PARAMETERS.json

``interleaved(names, rounds)`` gives the order A B A B ... of a comparison measured in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RUNS_DIR = REPO / "benchmarks" / "results" / "runs"


def _git(*args) -> str | None:
    try:
        return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=20,
                              check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def commit() -> dict:
    """HEAD's sha and whether tracked files differ from it (figures of uncommitted code say so)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"sha": _git("rev-parse", "HEAD"), "dirty": bool(status) if status is not None else None}


def uptime() -> str:
    """The ``uptime`` line (time, up-time, users, load averages over 1, 5, 15 min)."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "load average: %.2f, %.2f, %.2f" % os.getloadavg()


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def moment(with_commit: bool = False) -> dict:
    out = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "uptime": uptime(),
           "loadavg": list(os.getloadavg())}
    if with_commit:  # the code that ran is the code at the start
        out["commit"] = commit()
    return out


def machine(threads=None) -> dict:
    info = {"host": platform.node(), "cpu_model": cpu_model(), "cpus": os.cpu_count(), "threads": threads,
            "python": platform.python_version(), "platform": platform.platform()}
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["gpu"] = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    return info


def interleaved(names, rounds: int) -> list:
    """``names`` repeated ``rounds`` times in turn: A B A B ... (each name once per round)."""
    return [n for _ in range(int(rounds)) for n in names]


def full_command() -> str:
    """This process's command line, the script named as run (``benchmarks/x.py --a 1``)."""
    return " ".join([sys.argv[0], *sys.argv[1:]])


def write_run(bench: str, figures: dict, start: dict | None = None, command: str | None = None,
              threads=None, out_dir: Path = RUNS_DIR, parameters: dict | None = None) -> Path:
    """Write one run file and return its path (written under a temporary name, then renamed)."""
    end = moment()
    start = start or end
    doc = {"bench": bench, "command": command or full_command(),
           "date_utc": start["date_utc"], "end_utc": end["date_utc"], "commit": start.get("commit") or commit(),
           "uptime": {"start": start["uptime"], "end": end["uptime"]},
           "loadavg": {"start": start["loadavg"], "end": end["loadavg"]}, **machine(threads),
           "parameters": parameters, "figures": figures}
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = start["date_utc"].replace("-", "").replace(":", "")
    path = out_dir / f"{bench}-{stamp}.json"
    n = 1
    while path.exists():
        n += 1
        path = out_dir / f"{bench}-{stamp}-{n}.json"
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=_jsonable) + "\n")
    tmp.replace(path)
    print(f"run file: {path.relative_to(REPO) if path.is_relative_to(REPO) else path}", flush=True)
    return path


def _jsonable(x):
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


class RunFile:
    """The start of a benchmark run (time, load); :meth:`write` adds the figures and the end."""

    def __init__(self, bench: str, threads=None, command: str | None = None, parameters: dict | None = None):
        self.bench, self.threads, self.command = bench, threads, command
        self.parameters = dict(parameters) if parameters is not None else None
        self.start = moment(with_commit=True)

    def write(self, figures: dict, **kw) -> Path:
        return write_run(self.bench, figures, start=self.start, command=self.command,
                         threads=kw.pop("threads", self.threads),
                         parameters=kw.pop("parameters", self.parameters), **kw)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="run files for shell benchmarks")
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("start", help="print the start record (JSON) to pass to `write --start`")
    w = sub.add_parser("write", help="write a run file")
    w.add_argument("bench")
    w.add_argument("--figures", required=True, help="JSON file with the figures")
    w.add_argument("--start", help="the JSON printed by `start`")
    w.add_argument("--command", help="the command that was run")
    w.add_argument("--threads", type=int)
    w.add_argument("--parameters", help="JSON file with every setting that shapes the figures")
    a = ap.parse_args(argv)
    if a.what == "start":
        print(json.dumps(moment(with_commit=True)))
        return 0
    figures = json.loads(Path(a.figures).read_text())
    write_run(a.bench, figures, start=json.loads(a.start) if a.start else None, command=a.command,
              threads=a.threads, parameters=json.loads(Path(a.parameters).read_text()) if a.parameters else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
