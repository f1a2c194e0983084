"""Each stage's public face: the README's "Use it from Python" imports work, name what they say,
and importing a stage loads nothing heavy.

Mutant rejected: ``"render_berry": "straw3d.render.plan"`` in straw3d/render/__init__.py (a face
pointing at the wrong module): the README's import fails.
"""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_imports() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Use it from Python", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^from \S+ import .+$", section, flags=re.M)


def test_readme_imports_resolve_to_the_stage_functions():
    lines = _readme_imports()
    assert len(lines) == 5, lines
    for line in lines:
        package, names = re.match(r"from (\S+) import (.+)", line).groups()
        ns: dict = {}
        exec(line, ns)  # noqa: S102 - the README's own import line
        mod = sys.modules[package]
        for name in (n.strip() for n in names.split(",")):
            obj = ns[name]
            assert callable(obj) and obj.__name__ == name, (line, name, obj)
            assert name in mod.__all__, (package, name)


def _fresh_python(*lines: str) -> None:
    """Run ``lines`` in a new interpreter (nothing imported yet); fail with its error."""
    r = subprocess.run([sys.executable, "-c", "\n".join(lines)], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


STAGES = ("photogrammetry", "straw3d.render", "straw3d.train", "straw3d.dataset")


def test_no_public_name_is_also_a_submodule():
    """A public name that is also a submodule's would turn into the module once that submodule is
    imported (the import system binds it on the package). Mutant rejected: a module
    ``photogrammetry/capture.py`` beside the public ``capture`` (as before issue 24)."""
    import importlib
    import pkgutil

    for stage in STAGES:
        pkg = importlib.import_module(stage)
        subs = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
        assert not subs & set(pkg.__all__), (stage, subs & set(pkg.__all__))
        assert set(pkg.__all__) <= set(dir(pkg)), stage


def test_a_public_name_stays_the_function_after_its_module_loads():
    _fresh_python("import photogrammetry.photos_to_berry, photogrammetry.rig_capture",
                  "import photogrammetry",
                  "from photogrammetry import add_berry, capture",
                  "assert callable(add_berry) and photogrammetry.add_berry is add_berry, add_berry",
                  "assert callable(capture) and capture.__module__ == 'photogrammetry.rig_capture', capture",
                  "try:\n    photogrammetry.no_such_name\nexcept AttributeError as e:\n    assert 'no_such_name' in str(e)\n"
                  "else:\n    raise AssertionError('no AttributeError')")


def test_importing_a_stage_loads_nothing_heavy():
    _fresh_python("import sys",
                  "import photogrammetry, straw3d.dataset.sample, straw3d.render.config, straw3d.train.presets",
                  "heavy = sorted({'torch', 'pycolmap', 'open3d', 'bpy'} & set(sys.modules))",
                  "assert not heavy, heavy")
