"""benchmarks/runfile.py: what every run file must hold for BENCHMARKS.md to quote it."""

import importlib.util
import json

from straw3d import REPO_ROOT


def _runfile():
    spec = importlib.util.spec_from_file_location("runfile", REPO_ROOT / "benchmarks" / "runfile.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_run_file_records_figures_date_commit_load_cpu_and_threads(tmp_path):
    """Mutant rejected: a run file without the load at the start (only the end's)."""
    rf = _runfile()
    run = rf.RunFile("demo_bench", threads=2, command="bench --x 1")
    start = run.start["uptime"]
    path = run.write({"s_per_view": [0.5, 0.25]}, out_dir=tmp_path)
    doc = json.loads(path.read_text())
    assert path.parent == tmp_path and path.name.startswith("demo_bench-") and path.suffix == ".json"
    assert doc["figures"] == {"s_per_view": [0.5, 0.25]} and doc["command"] == "bench --x 1"
    assert doc["uptime"]["start"] == start and "load average" in doc["uptime"]["end"]
    assert len(doc["commit"]["sha"]) == 40 and isinstance(doc["commit"]["dirty"], bool)
    assert doc["cpus"] >= 1 and doc["cpu_model"] and doc["threads"] == 2 and doc["date_utc"].endswith("Z")
    # A second file of the same second does not overwrite the first.
    again = rf.write_run("demo_bench", {}, start=run.start, out_dir=tmp_path)
    assert again != path and path.exists()


def test_interleaved_order():
    assert _runfile().interleaved([1, 2], 3) == [1, 2, 1, 2, 1, 2]


def test_run_file_records_parameters_and_the_whole_command(tmp_path):
    """Mutant rejected: RunFile dropping ``parameters`` (the file would not say what ran)."""
    rf = _runfile()
    run = rf.RunFile("demo_bench", threads=1, parameters={"views": 24, "out": tmp_path})
    doc = json.loads(run.write({}, out_dir=tmp_path).read_text())
    assert doc["parameters"] == {"views": 24, "out": str(tmp_path)}
    assert doc["command"] == rf.full_command()


def test_every_benchmark_writes_through_runfile_with_its_parameters():
    """Every benchmark script with a ``main`` writes its run file through ``benchmarks/runfile.py``
    and hands it every parameter (its parsed arguments); no script writes run files of its own;
    shell benchmarks pass ``--parameters``. Mutant rejected: synthetic_to_real.py writing its own
    JSON beside runfile.py (it did, until issue 21)."""
    import ast

    bench = REPO_ROOT / "benchmarks"
    helpers = {"runfile.py", "train_figures.py"}  # the writer itself; figures printed for train_bench.sh
    checked = []
    for path in sorted(bench.glob("*.py")):
        if path.name in helpers:
            continue
        tree = ast.parse(path.read_text())
        if not any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body):
            continue
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "RunFile"]
        assert calls, f"{path.name} does not write a run file through runfile.RunFile"
        for c in calls:
            assert "parameters" in {k.arg for k in c.keywords}, f"{path.name}: RunFile(...) without parameters="
        text = path.read_text()
        assert "json.dumps(record" not in text and "results_dir /" not in text, f"{path.name} writes its own run file"
        checked.append(path.name)
    assert "synthetic_to_real.py" in checked and len(checked) >= 14, checked
    for sh in sorted(bench.glob("*.sh")):
        text = sh.read_text()
        if "runfile.py write" in text:
            assert "--parameters" in text, f"{sh.name}: runfile.py write without --parameters"
