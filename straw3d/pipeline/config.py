"""A Straw3D config file, read once (:class:`Straw3DConfig`): ``seed:``, ``render:``, ``build:``, ``train:``.

A config file describes one dataset completely (configs/straw3d.yaml), and optionally how its
models are trained::

    seed: 0                     # the dataset seed every per-view seed is derived from
    render: {...}               # straw3d.render.config.RenderConfig
    build:
      berries: berries          # a folder of berry assets (reconstructed assets are added here)
      photos: photos            # optional: one sub-folder of photos per berry
      out: build/straw3d        # the dataset folder
      executor: local           # local | ray
      address: null             # ray: an existing cluster's address (null: start a local one)
      shared_fs: false          # ray: true when every node sees berries and out at the same path
                                #   (false: each job's files travel with it, docs/pipeline.md)
      workers: 2                # berries in flight at once
      retries: 1                # a failed berry is tried 1 + retries times
      timeout_s: 3600           # wall-clock limit of one berry's job
      synthetic: {n: 127, seed: 0}   # optional: procedural berries generated into `berries`
      reconstruct:              # optional: photogrammetry.options.ReconstructConfig
        background: white       #   add_berry's settings for every photo set, and
        berries: {b1: {top: "photo_003.jpg:812,455"}}   # one berry's inputs by its id
      card: {contact_sheets: 4} # how many contact sheets the dataset card shows
    train:                      # optional: straw3d.train.presets.TrainConfig
      preset: paper             # paper | cpu-small
      keypoints: {epochs: 6}    # per model kind (keypoints, theta, baseline): settings replacing
                                #   the preset's, checked as `straw3d train --set` checks them

Every field declares its range or choices (straw3d.config_file); the whole file is checked
before anything runs (``build.reconstruct`` too), and an error names the file and the dotted field
(``render.samples``, ``build.reconstruct.berries.b1.top``).
The seed is read once, at the top; the build is given it (``BuildConfig.seed``).

Relative paths are resolved against the directory the command runs in (the repository root for
the make targets), not against the config file.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from photogrammetry.options import ReconstructConfig
from straw3d.berries.options import SyntheticConfig
from straw3d.config_file import (apply_sets, choice, flag, folder, given, load, overrides as mapping_of, read_config_file,
                                 reject_unknown, rng, section, set_fields, sets_source, text)
from straw3d.errors import InputError
from straw3d.render.config import RenderConfig
from straw3d.seeds import SEED_RANGE
from straw3d.train.presets import TrainConfig

EXECUTORS = ("local", "ray")
_EXPECTED = "a mapping with 'seed:', 'render:' and 'build:' sections"  # what a config file holds, for messages


@dataclass
class CardConfig:
    contact_sheets: int = rng(0, 1000, 4, integer=True)  # how many the dataset card shows


@dataclass
class BuildConfig:
    """The ``build:`` section; ``seed``, ``render`` and ``source`` are those of the
    :class:`Straw3DConfig` it is read from (one place holds them)."""

    berries: Path = folder(what="the folder of berry assets", help=(
        "folder of berry assets (reconstructed assets are added here)"))
    out: Path = folder(what="the dataset folder", help="the dataset folder")
    photos: Path | None = folder(None, optional=True, exists=True,
                                 what="photos folder (expected one sub-folder of photos per berry)",
                                 help="folder with one sub-folder of photos per berry")
    executor: str = choice(EXECUTORS, "local", help="local worker processes or Ray tasks")
    address: str | None = text(None, optional=True, what="a Ray address", only_with=("executor", "ray"),
                               help="Ray cluster address (none: a private local Ray instance)")
    shared_fs: bool = flag(False, only_with=("executor", "ray"), help=(
        "ray: every node sees the berries and dataset folders at the same path, so jobs read and write them in "
        "place (otherwise each job's files travel with it)"))
    workers: int = rng(1, 4096, 1, integer=True, help="berries in flight at once")
    retries: int = rng(0, 10, 1, integer=True, help="extra attempts for a failed berry")
    timeout_s: float = rng(0.0, 1e9, 3600.0, lo_open=True, help="seconds one berry's job may take")
    synthetic: SyntheticConfig | None = section(optional=True)
    # photogrammetry.options.ReconstructConfig: add_berry's settings for every photo set, and one
    # berry's inputs (top, tip, keep_work, ...) under berries.<id>; checked when the file is read
    reconstruct: ReconstructConfig = section(ReconstructConfig)
    card: CardConfig = section(CardConfig)
    # The Straw3DConfig this section belongs to: the seed, render settings and source are its
    # (read once, at the top; no copies here to go stale).
    config: Straw3DConfig | None = given(owner=True)

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def render(self) -> RenderConfig:
        return self.config.render

    @property
    def source(self) -> str | None:  # the config file this came from, for messages and the card
        return self.config.source

    @classmethod
    def from_yaml(cls, path, sets=(), **overrides) -> BuildConfig:
        """The ``build:`` part of :meth:`Straw3DConfig.from_yaml` (``sets``, ``overrides``: see there)."""
        return Straw3DConfig.from_yaml(path, sets=sets, **overrides).build_config()

    @classmethod
    def from_dict(cls, doc: dict, source=None, **overrides) -> BuildConfig:
        return Straw3DConfig.from_dict(doc, source, **overrides).build_config()

    def to_dict(self) -> dict:
        """The whole config as plain data, as written into the manifest and the dataset card."""
        return {
            "seed": self.seed,
            "render": self.render.to_dict(),
            "build": {
                "berries": str(self.berries), "out": str(self.out),
                "photos": str(self.photos) if self.photos else None,
                "executor": self.executor, "address": self.address, "shared_fs": self.shared_fs,
                "workers": self.workers,
                "retries": self.retries, "timeout_s": self.timeout_s,
                "synthetic": dataclasses.asdict(self.synthetic) if self.synthetic else None,
                "reconstruct": set_fields(self.reconstruct),
                "card": {"contact_sheets": self.card.contact_sheets},
            },
        }


@dataclass
class Straw3DConfig:
    """A Straw3D config file: one dataset and the models trained on it, read once, every field
    checked by straw3d.config_file.validate."""

    seed: int = rng(*SEED_RANGE, 0, integer=True, help="dataset seed (every per-view seed is derived from it)")
    render: RenderConfig = section(RenderConfig)
    build: BuildConfig | None = section(optional=True)
    train: TrainConfig = section(TrainConfig)
    source: str | None = given()

    @classmethod
    def from_yaml(cls, path, sets=(), **overrides) -> Straw3DConfig:
        """Read a config file; ``sets`` (``--set SECTION.KEY=VALUE`` items, config_file.apply_sets)
        change it before it is read; ``overrides`` (non-None values) replace ``seed`` or ``build:``
        fields."""
        path = Path(path)
        doc = apply_sets(read_config_file(path, _EXPECTED, empty_ok=True), sets)
        return cls.from_dict(doc, source=sets_source(path, sets), **overrides)

    @classmethod
    def from_dict(cls, doc: dict, source=None, **overrides) -> Straw3DConfig:
        doc = dict(doc)
        if "seed" in doc and doc["seed"] is None:
            del doc["seed"]  # ``seed:`` left empty: the default, as before one reader
        if overrides.get("seed") is not None:
            doc["seed"] = overrides["seed"]
        build = {k: v for k, v in overrides.items() if k != "seed" and v is not None}
        if build or "build" in doc:
            section_ = doc.get("build") or {}
            if not isinstance(section_, dict):
                raise InputError(source, f"expected a mapping of build settings, got {section_!r}", field="build")
            doc["build"] = {**section_, **build}
        cfg = load(cls, doc, source)
        cfg.source = str(source) if source is not None else None
        if cfg.build is not None:
            cfg.build.config = cfg
        return cfg

    @classmethod
    def train_section(cls, path) -> TrainConfig:
        """Only the ``train:`` section of the config file ``path``, checked (top-level keys too):
        what ``straw3d train --config`` needs, so training does not ask for the build's folders
        (``build.photos`` must exist for a build, not on the machine that trains)."""
        doc = read_config_file(path, _EXPECTED, empty_ok=True)
        reject_unknown(doc, {f.name for f in dataclasses.fields(cls)} - {"source"}, path, kind="section")
        return load(TrainConfig, doc.get("train"), path, "train")

    def build_config(self) -> BuildConfig:
        """The ``build:`` section (required for a build: the berries and the dataset folder)."""
        if self.build is None:
            raise InputError(self.source, "missing: the folder of berry assets is required", field="build.berries")
        return self.build
