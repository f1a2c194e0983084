"""``straw3d build``: photos and berry assets -> a verified dataset folder with its card.

Stages, each with its own progress bar:

1. *synthesise* (optional): procedural berries into the berries folder;
2. *reconstruct*: every photo set without an asset (or whose photos changed) -> add_berry;
3. *render*: every berry whose input hash differs from its record -> render, write shards;
4. *finalize*: remove what no berry claims, manifest, verify, dataset card.

Each berry is a job in a fresh process (local or Ray, ``executors.py``), retried once, and
isolated: a failing berry is reported, the others complete. See ``state.py`` for why a run
killed at any moment can simply be started again.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from straw3d import atomic
from straw3d.berries.asset import compute_content_hash, find_berries, load_berry, validate_id
from straw3d.errors import InputError, Straw3DError
from straw3d.pipeline import node_files, state
from straw3d.pipeline.config import BuildConfig
from straw3d.pipeline.executors import Job, make_executor, run_jobs
from straw3d.pipeline.fingerprint import code_version, photo_files, photos_hash, render_input_hash
from straw3d.pipeline.progress import stage_bar

log = logging.getLogger(__name__)

LOGS_DIR = "logs"
RECONSTRUCTED = ".straw3d-reconstructed"  # in the berries folder: photo hash of each asset we made


@dataclass
class BuildReport:
    dataset_dir: Path
    berries: list[str] = field(default_factory=list)  # in the finished dataset
    rendered: list[str] = field(default_factory=list)
    up_to_date: list[str] = field(default_factory=list)
    reconstructed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # berry -> error (after retries)
    attempts: dict[str, int] = field(default_factory=dict)
    # berry -> {"node", "seconds", "lost", "transfer"}: where its job last ran, and what moving its
    # files cost (ray executor without a shared file system: bytes sent, returned, seconds).
    jobs: dict[str, dict] = field(default_factory=dict)
    n_samples: int = 0
    views_rendered: int = 0
    problems: list[str] = field(default_factory=list)  # from verify_dataset
    stage_seconds: dict[str, float] = field(default_factory=dict)
    card: Path | None = None

    @property
    def ok(self) -> bool:
        return not self.failed and not self.problems and bool(self.berries)

    def summary(self) -> str:
        lines = [f"dataset {self.dataset_dir}: {len(self.berries)} berries, {self.n_samples} samples "
                 f"({len(self.rendered)} rendered, {len(self.up_to_date)} up to date, "
                 f"{len(self.reconstructed)} reconstructed)"]
        lines.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.stage_seconds.items()))
        moved = [j["transfer"] for j in self.jobs.values() if j.get("transfer", {}).get("sent_bytes")]
        if moved:
            nodes = {j["node"] for j in self.jobs.values() if j.get("node")}
            lines.append(f"  cluster: {len(nodes)} node(s); sent {sum(t['sent_bytes'] for t in moved) / 1e6:.2f} MB "
                         f"to them, got {sum(t.get('returned_bytes', 0) for t in moved) / 1e6:.2f} MB back")
        if self.card:
            lines.append(f"  dataset card: {self.card}")
        if self.failed:
            lines.append(f"FAILED: {len(self.failed)} berr{'y' if len(self.failed) == 1 else 'ies'}:")
            for bid, err in sorted(self.failed.items()):
                tries = self.attempts.get(bid)
                first, *rest = str(err).splitlines() or [""]
                lines.append(f"  - {bid}" + (f" ({tries} attempts)" if tries else "") + f": {first}")
                lines += [f"      {r}" for r in rest[:14]]
            lines.append(f"  logs: {self.dataset_dir / LOGS_DIR}/<berry>.log")
        if self.problems:
            lines.append(f"VERIFY: {len(self.problems)} problem(s):")
            lines += [f"  - {p}" for p in self.problems[:30]]
        return "\n".join(lines)


def build_dataset(cfg: BuildConfig, progress: bool = True, pythonpath: list[str] | None = None,
                  berry_dirs: list | None = None, view_indices: list[int] | None = None) -> BuildReport:
    """Bring ``cfg.out`` up to date with the berries, photos and render config of ``cfg``: the one
    path from berry assets to a dataset folder (``straw3d build``, ``render`` and ``demo``).

    Never raises for one berry's failure (it is in ``report.failed``); raises
    :class:`~straw3d.errors.Straw3DError` for problems of the whole run (bad config, locked folder).
    ``pythonpath``: extra import paths for the job processes (tests use it for their own jobs).
    ``berry_dirs``: render these asset folders instead of those in ``cfg.berries``;
    ``view_indices``: only these of each berry's planned views (same plan, same annotations).
    """
    out = Path(cfg.out)
    report = BuildReport(dataset_dir=out)
    if cfg.photos is None and cfg.synthetic is None and not cfg.berries.is_dir():
        raise InputError(cfg.berries, "berries folder does not exist (expected <folder>/<id>/berry.yaml): make "
                         "assets with `straw3d import-mesh` or `straw3d synth-berries`, or give --photos",
                         field="build.berries")
    with state.build_lock(out):
        state.clear_staging(out)
        (out / LOGS_DIR).mkdir(parents=True, exist_ok=True)
        cfg.berries.mkdir(parents=True, exist_ok=True)
        executor = None
        try:
            if cfg.synthetic is not None:
                t0 = time.time()
                _synthesise(cfg, progress)
                report.stage_seconds["synthesise"] = time.time() - t0
            recon_jobs = _plan_reconstruction(cfg, report)
            render_plan = None
            if recon_jobs:
                executor = _executor(cfg, pythonpath)
                t0 = time.time()
                _run_reconstruction(cfg, executor, recon_jobs, report, progress)
                report.stage_seconds["reconstruct"] = time.time() - t0
            render_plan = _plan_render(cfg, report, berry_dirs, view_indices)
            if render_plan["jobs"]:
                executor = executor or _executor(cfg, pythonpath)
                t0 = time.time()
                _run_render(cfg, executor, render_plan, report, progress)
                report.stage_seconds["render"] = time.time() - t0
        finally:
            if executor is not None:
                executor.close()
        t0 = time.time()
        _finalize(cfg, render_plan, report, progress)
        report.stage_seconds["finalize"] = time.time() - t0
        state.clear_staging(out)
    return report


def _executor(cfg: BuildConfig, pythonpath):
    return make_executor(cfg.executor, cfg.workers, cfg.address, pythonpath, shared_fs=cfg.shared_fs)


def _note_job(report: BuildReport, res) -> None:
    report.attempts[res.job.id] = res.attempts
    report.jobs[res.job.id] = {"node": res.node.get("id", ""), "seconds": round(res.seconds, 3), "lost": res.lost,
                               "transfer": dict(res.transfer)}


# ---- synthetic berries ----------------------------------------------------------------------

def _synthesise(cfg: BuildConfig, progress: bool) -> None:
    """Generate ``synthetic.n`` berries into the berries folder. synth_berries keeps a folder that
    already holds the same berry, so a rerun touches no asset (and so re-renders nothing)."""
    from straw3d.berries.synth import synth_berries

    syn = cfg.synthetic
    bar = stage_bar("synthesise", syn.n, enabled=progress)
    assets = synth_berries(syn.n, cfg.berries, syn.seed, faces=syn.faces, texture_px=syn.texture_px,
                           version=syn.version, options=syn.options(cfg.source))
    bar.update(len(assets))
    bar.close()


# ---- reconstruction --------------------------------------------------------------------------

def _photo_sets(photos_root: Path) -> list[Path]:
    return sorted(p for p in photos_root.iterdir() if p.is_dir() and not p.name.startswith(".") and photo_files(p))


def _plan_reconstruction(cfg: BuildConfig, report: BuildReport) -> list[tuple[Job, str]]:
    from photogrammetry.options import berry_options

    given = sorted(cfg.reconstruct.berries)
    if given and cfg.photos is None:
        raise InputError(cfg.source, f"inputs for berries {given} but no photos folder (build.photos)",
                         field=f"build.reconstruct.berries.{given[0]}")
    if cfg.photos is None:
        return []
    sets = _photo_sets(cfg.photos)
    missing = sorted(set(given) - {p.name for p in sets})
    if missing:
        raise InputError(cfg.source, f"no photo set {cfg.photos / missing[0]} (photo sets: "
                         f"{sorted(p.name for p in sets)})", field=f"build.reconstruct.berries.{missing[0]}")
    jobs = []
    for photos in sets:
        bid = photos.name
        try:
            validate_id(bid, photos)
        except InputError as e:
            report.failed[bid] = f"reconstruct: {e}"
            continue
        options = berry_options(cfg.reconstruct, bid)
        digest = photos_hash(photos, options)
        record = cfg.berries / RECONSTRUCTED / f"{bid}.json"
        has_asset = (cfg.berries / bid / "berry.yaml").is_file()
        try:
            made_from = json.loads(record.read_text()).get("photos_hash")
        except (OSError, ValueError):
            made_from = None
        # An asset we did not make from these photos (imported, hand-made) always wins.
        if has_asset and (made_from is None or made_from == digest):
            continue
        job = Job(bid, "straw3d.pipeline.jobs:reconstruct_berry_job",
                  {"photos_dir": str(photos.resolve()), "berry_id": bid, "berries_dir": str(cfg.berries.resolve()),
                   "options": options, "overwrite": has_asset},
                  log_path=str((cfg.out / LOGS_DIR / f"{bid}.log").resolve()), timeout_s=cfg.timeout_s,
                  # Without a shared disk the photos travel to the node and the new asset folder
                  # comes back into the berries folder (one rename).
                  paths={"photos_dir": node_files.IN, "berries_dir": node_files.OUT})
        jobs.append((job, digest))
    return jobs


def _run_reconstruction(cfg, executor, jobs, report, progress) -> None:
    digests = {job.id: d for job, d in jobs}
    bar = stage_bar("reconstruct", len(jobs), enabled=progress)

    def done(res):
        _note_job(report, res)
        if res.ok:
            atomic.write_json(cfg.berries / RECONSTRUCTED / f"{res.job.id}.json",
                              {"photos_hash": digests[res.job.id], "photos": res.job.kwargs["photos_dir"]})
            report.reconstructed.append(res.job.id)
        else:
            report.failed[res.job.id] = f"reconstruct: {res.error}"
            bar.set_postfix_str(f"{len(report.failed)} failed")
        bar.update(1)

    run_jobs(executor, [j for j, _ in jobs], cfg.retries, done)
    bar.close()


# ---- rendering ----------------------------------------------------------------------------

def _threads_per_job(cfg: BuildConfig, n_jobs: int) -> int:
    if cfg.render.threads:
        return cfg.render.threads
    if cfg.executor == "ray" and cfg.address:
        return 0  # unknown nodes: let Blender use each node's cores
    return max(1, (os.cpu_count() or 1) // max(1, min(cfg.workers, n_jobs)))


def _with_neighbours(cfg: BuildConfig, render: dict) -> dict:
    """A scene with neighbouring berries (render.scene) draws them from the berry folder: name that
    folder in the jobs' settings (a node must see it: executor ray with shared_fs false sees only its
    own berry and fails, naming the folder), and key the shards on those berries' content too."""
    scene = render.get("scene") or {}
    if not (scene.get("enabled") and scene["neighbours"]["count"][1] > 0):
        return render
    folder = Path(scene["neighbours"]["folder"] or cfg.berries).resolve()
    scene["neighbours"]["folder"] = str(folder)
    hashes = {}
    for d in find_berries(folder):
        try:
            hashes[d.name] = compute_content_hash(load_berry(d))
        except InputError as e:  # still a key: fixing the berry re-renders those it stands beside
            hashes[d.name] = f"unreadable: {e}"
    return {**render, "scene_neighbour_hashes": hashes}


def _plan_render(cfg: BuildConfig, report: BuildReport, berry_dirs=None, view_indices=None) -> dict:
    """Which berries exist, which are up to date, and a render job for each of the others."""
    render = cfg.render.to_dict()
    code = code_version()
    keyed = _with_neighbours(cfg, render)
    views = None if view_indices is None else [int(i) for i in view_indices]
    assets, hashes, jobs = {}, {}, []
    dirs: dict[str, Path] = {}
    for d in find_berries(cfg.berries) if berry_dirs is None else [Path(b) for b in berry_dirs]:
        try:
            asset = load_berry(d)
            digest = render_input_hash(asset, keyed, cfg.seed, code, views)
        except (InputError, OSError) as e:
            if d.name not in report.failed:
                report.failed[d.name] = f"bad berry asset: {e}"
            continue
        if asset.id in assets:
            report.failed[asset.id] = f"berry id {asset.id!r} is used by two folders: {dirs[asset.id]} and {d}"
            continue
        assets[asset.id], hashes[asset.id], dirs[asset.id] = asset, digest, d
    for bid in [b for b in assets if b in report.failed]:  # duplicates: neither is trusted
        del assets[bid]
    for bid, asset in sorted(assets.items()):
        if state.is_current(cfg.out, state.load_record(cfg.out, bid), hashes[bid]):
            report.up_to_date.append(bid)
            continue
        staging = state.staging_dir(cfg.out, bid, 0)
        jobs.append(Job(bid, "straw3d.pipeline.jobs:render_berry_job",
                        {"berry_dir": str(Path(asset.root).resolve()), "render": render, "seed": cfg.seed,
                         "staging": str(staging.resolve()),
                         "log_path": str((cfg.out / LOGS_DIR / f"{bid}.log").resolve()),
                         "threads": 0, **({"view_indices": views} if views is not None else {})},
                        log_path=str((cfg.out / LOGS_DIR / f"{bid}.log").resolve()), timeout_s=cfg.timeout_s,
                        paths={"berry_dir": node_files.IN, "staging": node_files.OUT, "log_path": node_files.LOG},
                        # only the files the asset's hash covers: not its qa/ folder, say
                        include={"berry_dir": [p.relative_to(asset.root).as_posix() for p in asset.files()]}))
    for job in jobs:  # fewer berries than workers: give each Blender the idle cores
        job.kwargs["threads"] = _threads_per_job(cfg, len(jobs))
    return {"assets": assets, "hashes": hashes, "jobs": jobs, "view_indices": views,
            "n_views": cfg.render.n_views if views is None else len(views)}


def _run_render(cfg, executor, plan, report, progress) -> None:
    """One bar counting views: moved by the jobs' own progress reports (from whichever node)
    and set to each berry's sample count when its shards are committed."""
    jobs = plan["jobs"]
    per_berry = plan["n_views"]
    bar = stage_bar("render", len(jobs) * per_berry, unit="view", enabled=progress)
    views: dict[str, int] = {}
    closed: set[str] = set()

    def show() -> None:
        bar.n = sum(views.values())
        bar.set_postfix_str(f"{len(closed)}/{len(jobs)} berries done"
                            + (f", {len(report.failed)} failed" if report.failed else ""), refresh=False)
        bar.refresh()

    def moved(bid: str, done: int, total: int) -> None:
        if bid not in closed:  # a late report of an attempt that already ended changes nothing
            views[bid] = min(int(done), per_berry)
            show()

    def done(res):
        bid = res.job.id
        closed.add(bid)
        _note_job(report, res)
        if res.ok:
            try:
                state.commit_berry(cfg.out, bid, Path(res.job.kwargs["staging"]), plan["hashes"][bid],
                                   res.value["shard_infos"], res.value.get("device") or "", res.node.get("id", ""))
                report.rendered.append(bid)
                report.views_rendered += int(res.value["n_samples"])
                views[bid] = int(res.value["n_samples"])
            except (Straw3DError, OSError, KeyError) as e:
                report.failed[bid] = f"writing shards: {e}"
        else:
            report.failed[bid] = f"render: {res.error}"
        if bid in report.failed:
            views[bid] = 0
            bar.total -= per_berry
        shutil.rmtree(res.job.kwargs["staging"], ignore_errors=True)
        show()

    run_jobs(executor, jobs, cfg.retries, done, moved)
    bar.close()


# ---- finalize -----------------------------------------------------------------------------

def _prune_copies(out: Path, keep: set[str]) -> None:
    """Berry copies and contact sheets of berries no longer in the dataset."""
    from straw3d.dataset.manifest import BERRIES_DIR, CONTACT_SHEETS_DIR

    for d in sorted((out / BERRIES_DIR).iterdir()) if (out / BERRIES_DIR).is_dir() else []:
        if d.name not in keep:
            shutil.rmtree(d, ignore_errors=True) if d.is_dir() else d.unlink()
    for p in sorted((out / CONTACT_SHEETS_DIR).glob("*.png")) if (out / CONTACT_SHEETS_DIR).is_dir() else []:
        if p.stem not in keep:
            p.unlink()


def _finalize(cfg: BuildConfig, plan: dict | None, report: BuildReport, progress: bool) -> None:
    from straw3d.dataset.manifest import MANIFEST
    from straw3d.dataset.verify import verify_dataset
    from straw3d.dataset.writer import finalize_dataset
    from straw3d.pipeline.card import write_dataset_card

    out = Path(cfg.out)
    assets = (plan or {}).get("assets", {})
    keep = {b for b in assets if b not in report.failed and (b in report.rendered or b in report.up_to_date)}
    bar = stage_bar("finalize", 3, unit="step", enabled=progress)
    state.prune(out, keep)
    _prune_copies(out, keep)
    if not keep:
        (out / MANIFEST).unlink(missing_ok=True)
        bar.close()
        if not report.failed:
            raise Straw3DError(f"{cfg.berries}: no berry assets found (and no photo sets in {cfg.photos}); "
                               f"nothing to build")
        return
    records = {b: state.load_record(out, b) for b in sorted(keep)}
    infos = [i for b, rec in records.items() for i in state.shard_infos(out, rec)]
    seeds = {"dataset_seed": int(cfg.seed),
             "derivation": "straw3d.seeds.derive_seed(seed, 'render', berry_id, view_index)"}
    if cfg.synthetic is not None:
        seeds["synthetic"] = {"n": cfg.synthetic.n, "seed": cfg.synthetic.seed,
                              "derivation": "straw3d.seeds.derive_seed(seed, 'synth', index)"}
    extra = {"build": {"code_version": code_version(), "executor": cfg.executor, "workers": cfg.workers,
                       "input_hashes": {b: r.input_hash for b, r in records.items()},
                       "render_devices": {b: r.device for b, r in records.items()},
                       # the Ray node id (or local:<host>) that rendered each berry
                       "render_nodes": {b: r.node for b, r in records.items()},
                       "shared_fs": bool(cfg.shared_fs),
                       "failed": dict(sorted(report.failed.items()))}}
    if (plan or {}).get("view_indices") is not None:
        extra["view_indices"] = plan["view_indices"]
    bar.set_postfix_str("manifest, contact sheets")
    finalize_dataset(out, infos, [assets[b] for b in sorted(keep)], cfg.to_dict(), seeds, extra=extra)
    bar.update(1)
    bar.set_postfix_str("verify")
    report.problems = verify_dataset(out)
    bar.update(1)
    report.berries = sorted(keep)
    report.n_samples = sum(r.n_samples for r in records.values())
    bar.set_postfix_str("dataset card")
    report.card = write_dataset_card(out, failed=report.failed, problems=report.problems,
                                     n_contact_sheets=cfg.card.contact_sheets)
    bar.update(1)
    bar.close()
