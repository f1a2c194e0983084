"""The build key's code version covers every module that shapes a sample (issue 21, item 4).

The modules are found by import, as tests/test_layers.py reads them (parsed with ``ast``, nothing
imported): from the job function the build's render step names (``_plan_render`` in
straw3d/pipeline/build.py: its top-level imports and those inside the function), through every
project module that reaches, following also the module names written as strings (a worker started
as ``python -m blender_scripts.render_views``). A package's ``__init__`` runs on import too but is
not followed (straw3d/pipeline/__init__.py loads the build driver, which writes no sample byte).
So the next module the render path imports must be in ``fingerprint._CODE_DIRS``, or this fails
naming it.

Mutant rejected (tried once, reverted): ``straw3d/seeds.py`` left out of ``_CODE_DIRS`` (a change
to ``derive_seed`` changes every view's seed and no shard would be rendered again): the coverage
test fails naming straw3d/seeds.py.
"""

from __future__ import annotations

import ast
import re
import shutil

from test_layers import ROOT, imported_files, module_file

import straw3d
from straw3d.pipeline import fingerprint

RENDER_STEP = ("straw3d/pipeline/build.py", "_plan_render")  # where the build names its render job
_JOB_FN = re.compile(r"^((?:straw3d|blender_scripts)(?:\.\w+)+):(\w+)$")  # "module:function", a Job's fn
_MODULE = re.compile(r"^(?:straw3d|blender_scripts)(?:\.\w+)+$")  # a module named in a string


def _tree(rel: str) -> ast.Module:
    return ast.parse((ROOT / rel).read_text(), filename=rel)


def _function(tree: ast.Module, name: str) -> ast.FunctionDef:
    return next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)


def _strings(node: ast.AST) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str)]


def _named_modules(node: ast.AST) -> list[str]:
    """Files of the project modules a string in ``node`` names (``"blender_scripts.render_views"``)."""
    return [f for s in _strings(node) if _MODULE.match(s) and (f := module_file(s))]


def _reached(rel: str, node: ast.AST) -> list[str]:
    return [target for _, _, target in imported_files(ROOT / rel, node)] + _named_modules(node)


def render_job_functions() -> list[tuple[str, str]]:
    """(module file, function) of each job the build's render step starts."""
    rel, fn = RENDER_STEP
    found = [_JOB_FN.match(s) for s in _strings(_function(_tree(rel), fn))]
    return [(module_file(m[1]), m[2]) for m in found if m]


def sample_modules() -> set[str]:
    """Every project file the render jobs reach by import (and by module name)."""
    todo, jobs = [], render_job_functions()
    for rel, fn in jobs:
        tree = _tree(rel)
        top = ast.Module(body=[n for n in tree.body if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                         ast.ClassDef))], type_ignores=[])
        todo += [rel] + _reached(rel, top) + _reached(rel, _function(tree, fn))
    seen = set()
    while todo:
        rel = todo.pop()
        if rel not in seen:
            seen.add(rel)
            if rel not in {r for r, _ in jobs}:  # a job module: only its job's imports (walked above)
                todo += _reached(rel, _tree(rel))
    return seen


def test_every_module_the_render_job_reaches_is_in_the_code_hash():
    assert render_job_functions() == [("straw3d/pipeline/jobs.py", "render_berry_job")]
    found = sample_modules()
    # The walk reaches the worker (by its module name), the job schema and the seeds.
    assert {"blender_scripts/render_views.py", "blender_scripts/scene.py", "straw3d/blender_jobs.py",
            "straw3d/seeds.py", "straw3d/render/views.py", "straw3d/dataset/writer.py"} <= found
    # photogrammetry is another job's (reconstruct_berry_job), not reached from the render job.
    assert not any(f.startswith("photogrammetry/") for f in found)
    hashed = set(fingerprint.code_files())
    missing = sorted(f for f in found if f.split("/")[0] in ("straw3d", "blender_scripts") and f not in hashed)
    assert missing == [], f"shape samples but are not in fingerprint._CODE_DIRS: {missing}"


def test_code_version_follows_a_change_to_a_hashed_file(tmp_path, monkeypatch):
    """One byte of straw3d/seeds.py changes the key (so every berry renders again)."""
    for rel in fingerprint.code_files():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, tmp_path / rel)
    monkeypatch.setattr(straw3d, "REPO_ROOT", tmp_path)
    base = fingerprint.code_version.__wrapped__()
    assert fingerprint.code_version.__wrapped__() == base
    with open(tmp_path / "straw3d" / "seeds.py", "a") as f:
        f.write("\n")
    assert fingerprint.code_version.__wrapped__() != base
