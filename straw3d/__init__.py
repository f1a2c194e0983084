"""Straw3D: multi-view photos of strawberries -> a labelled fruit-pose dataset, and its models.

Importing this package never imports ``bpy``: Blender runs in worker processes (see
``docs/conventions.md``, "Processes").
"""

from pathlib import Path

__version__ = "0.1.0"
# The checkout (an editable install): where blender_scripts/, configs/ and samples/ live, and
# where worker processes start so that ``python -m blender_scripts...`` resolves.
REPO_ROOT = Path(__file__).resolve().parents[1]


def public_api(namespace: dict, exports: dict[str, str]) -> list[str]:
    """Give the stage package whose globals are ``namespace`` a PEP 562 ``__getattr__`` that
    imports each name of ``exports`` (public name -> the module defining it) on first use; returns
    the names, for ``__all__``.

    Lazily, because importing any module of a stage imports its package first: an eager
    re-export would load torch or pycolmap wherever one small module of the stage is needed. No
    public name is also a submodule's (``tests/test_public_api.py`` walks them): importing that
    submodule would bind the package attribute to the module.
    """
    import importlib

    package = namespace["__name__"]

    def __getattr__(name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(exports[name]), name)
        namespace[name] = value  # later look-ups find it without this function
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    namespace["__getattr__"], namespace["__dir__"] = __getattr__, __dir__
    return list(exports)
