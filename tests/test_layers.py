"""Data flows forward: every import of the library against the layer table of docs/architecture.md.

The table is read from the doc (written once, there); the imports are parsed with ``ast``, never
executed, so the check costs nothing and sees imports inside functions too.

Mutant rejected: ``from straw3d.render.config import RenderConfig`` added inside a function of
straw3d/dataset/verify.py (dataset -> render, an upward import): the test names the file, the
line and the two layers. And ``from straw3d.berries.asset import _keypoint`` added to
photogrammetry/rig_capture.py (a private name across modules, as capture.py once took
``_obj_side_files``): the private-names check names it.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
PACKAGES = ("straw3d", "photogrammetry", "blender_scripts")


def layer_table(text: str) -> tuple[dict[str, str], dict[str, set[str]]]:
    """({path prefix: layer}, {layer: layers it may import}) from the doc's "Layers" table."""
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    paths, allowed = {}, {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] in ("layer", "") or set(cells[0]) <= {"-"}:
            continue
        layer, modules, may = cells
        for p in re.findall(r"`([^`]+)`", modules):
            paths[p] = layer
        allowed[layer] = set() if may in ("—", "-") else {m.strip() for m in may.split(",")}
    return paths, allowed


def layer_of(rel: str, paths: dict[str, str]) -> str | None:
    best = max((p for p in paths if rel == p or (p.endswith("/") and rel.startswith(p))), key=len, default=None)
    return paths.get(best) if best else None


def module_file(name: str) -> str | None:
    """The repository path of a project module (``a.b`` -> ``a/b.py`` or ``a/b/__init__.py``)."""
    parts = name.split(".")
    for rel in ("/".join(parts) + ".py", "/".join(parts) + "/__init__.py"):
        if (ROOT / rel).is_file():
            return rel
    return None


def imported_files(path: Path, tree: ast.AST | None = None) -> list[tuple[int, str, str]]:
    """(line, module as written, its file) for every import of a project module in ``path``
    (only those inside ``tree``, a node of that file's syntax tree, when given)."""
    rel = path.relative_to(ROOT).as_posix()
    package = rel.rsplit("/", 1)[0].replace("/", ".")
    out = []
    for node in ast.walk(tree if tree is not None else ast.parse(path.read_text(), filename=rel)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the importing file's package
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            # ``from pkg import name``: name is a submodule when such a file exists.
            names = [f"{base}.{a.name}" if module_file(f"{base}.{a.name}") else base for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in PACKAGES:
                target = module_file(name) or module_file(name.rsplit(".", 1)[0])
                if target:
                    out.append((node.lineno, name, target))
    return out


def violations(text: str) -> list[str]:
    paths, allowed = layer_table(text)
    problems = []
    files = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
    for f in files:
        rel = f.relative_to(ROOT).as_posix()
        src = layer_of(rel, paths)
        if src is None:
            problems.append(f"{rel}: in no layer of docs/architecture.md (add it to the table)")
            continue
        for line, name, target in imported_files(f):
            dst = layer_of(target, paths)
            if dst is None:
                problems.append(f"{rel}:{line}: imports {name} ({target}), which is in no layer")
            elif dst != src and dst not in allowed[src]:
                problems.append(f"{rel}:{line}: {src} imports {dst} ({name}); {src} may import "
                                f"{', '.join(sorted(allowed[src])) or 'nothing'}")
    return problems


def test_every_import_follows_the_layer_table():
    assert violations(DOC.read_text()) == []


def test_the_table_is_read_and_the_check_bites():
    """The doc's table really is what the check uses: forbidding an edge the code uses fails it."""
    text = DOC.read_text()
    paths, allowed = layer_table(text)
    assert {"base", "geometry", "berries", "dataset", "render", "photogrammetry", "train", "pipeline"} <= set(allowed)
    assert allowed["geometry"] == set() and "render" not in allowed["dataset"] and "train" not in allowed["dataset"]
    assert layer_of("straw3d/dataset/importers/coco.py", paths) == "dataset"
    assert layer_of("straw3d/processes.py", paths) == "base"
    row = next(ln for ln in text.splitlines() if ln.startswith("| render |"))
    narrowed = text.replace(row, row.replace("| dataset, berries,", "| berries,"))
    found = violations(narrowed)
    assert found and all(": render imports dataset (" in p for p in found), found


def test_no_module_imports_another_modules_private_names():
    """What a module keeps private (``_name``) stays its own: a helper two stages need is public
    and lives below both (as ``berries.asset.obj_side_files`` for the virtual capture)."""
    found = []
    for f in sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] in PACKAGES:
                found += [f"{f.relative_to(ROOT)}:{node.lineno}: {node.module}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert found == []
