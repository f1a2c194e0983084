"""The dataset card, ``DATASET_DIR/README.md``: what is in the dataset, how it was made, and
pictures a researcher looks at before training on it (figures in ``DATASET_DIR/card/``).

Everything is read back from the finished dataset (manifest and shards), not from the build's
memory, so the card describes the files as they are.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from straw3d import atomic
from straw3d.berries.keypoints import KEYPOINT_NAMES
from straw3d.dataset.manifest import is_keypoints_only_dataset, load_manifest
from straw3d.dataset.shards import iter_records

CARD_DIR = "card"


def read_annotations(dataset_dir) -> list[dict]:
    """Every sample's json annotation, in manifest shard order (images are not decoded)."""
    dataset_dir = Path(dataset_dir)
    out = []
    for shard in load_manifest(dataset_dir)["shards"]:
        for _, members in iter_records(dataset_dir / shard["path"]):
            out.append(json.loads(members["json"]))
    return out


def _save(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return f"{CARD_DIR}/{path.name}"


def plot_angles(metas: list[dict], path: Path) -> str:
    import matplotlib.pyplot as plt

    phi = [m["angles_deg"]["phi"] for m in metas]
    theta = [m["angles_deg"]["theta"] for m in metas]
    lo = _theta_low(theta)
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2), layout="constrained")
    ax[0].hist(phi, bins=36, range=(-180, 180), color="#c0392b")
    ax[0].set(xlabel="φ (roll), degrees", ylabel="samples", title="φ: in-plane angle", xlim=(-180, 180))
    ax[1].hist(theta, bins=36 if lo == 0 else 72, range=(lo, 90), color="#27ae60")
    ax[1].set(xlabel="θ (pitch), degrees", title="θ: out-of-plane angle", xlim=(lo, 90))
    return _save(fig, path)


def _theta_low(theta) -> float:
    """The θ axis starts at 0 (the paper's tip side) unless a view is on the calyx side (θ < 0)."""
    return -90.0 if len(theta) and min(theta) < 0 else 0.0


def plot_keypoint_heatmaps(metas: list[dict], path: Path) -> str:
    import matplotlib.pyplot as plt

    w, h = metas[0]["image_size"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2), layout="constrained")
    for a, name in zip(ax, KEYPOINT_NAMES):
        uv = np.array([m["keypoints"][name][:2] for m in metas], dtype=float)
        hist, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=32, range=[[-0.5, h - 0.5], [-0.5, w - 0.5]])
        im = a.imshow(hist, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma")
        a.set(title=f"{name} key point (u, v), all views", xlabel="u (px)", ylabel="v (px)")
        fig.colorbar(im, ax=a, fraction=0.046, label="samples")
    return _save(fig, path)


def visibility_rates(metas: list[dict]) -> dict[str, float]:
    return {name: float(np.mean([m["keypoints"][name][2] for m in metas])) for name in KEYPOINT_NAMES}


def plot_visibility(metas: list[dict], path: Path) -> str:
    import matplotlib.pyplot as plt

    theta = np.array([m["angles_deg"]["theta"] for m in metas])
    lo = _theta_low(theta)
    edges = np.linspace(lo, 90, 10 if lo == 0 else 19)
    centres = (edges[:-1] + edges[1:]) / 2
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    for name, colour in zip(KEYPOINT_NAMES, ("#8e44ad", "#e67e22")):
        vis = np.array([m["keypoints"][name][2] for m in metas], dtype=float)
        idx = np.clip(np.digitize(theta, edges) - 1, 0, len(centres) - 1)
        rate = [vis[idx == i].mean() if np.any(idx == i) else np.nan for i in range(len(centres))]
        ax.plot(centres, rate, "o-", color=colour, label=f"{name} ({vis.mean():.0%} overall)")
    ax.set(xlabel="θ (pitch), degrees", ylabel="visible fraction", ylim=(-0.03, 1.03),
           title="Key point visibility (ray cast) by θ")
    ax.legend()
    return _save(fig, path)


def _view_near(samples, theta: float = 45.0):
    """The sample whose theta is closest to ``theta`` (the first for photo crops)."""
    return min(samples, key=lambda x: abs(x.meta.get("angles_deg", {}).get("theta", theta) - theta))


def plot_procedural_vs_scanned(dataset_dir: Path, berries: list[dict], path: Path, per_row: int = 6) -> tuple[str, str]:
    """A sheet: a row of procedural berries above a row of scanned (or reconstructed) ones, each
    its view nearest theta = 45 degrees, for judging the procedural berries' realism at a glance.
    Returns (markdown image path, a sentence on what the sheet holds)."""
    import cv2

    from straw3d.dataset.shards import iter_shard

    kinds = {"procedural": [b for b in berries if b.get("source") == "synthetic"],
             "scanned": [b for b in berries if b.get("source") != "synthetic" and b.get("kind") != "photo"]}
    tile, label_h = 160, 22
    rows = []
    for kind, group in kinds.items():
        pick = [group[int(i)] for i in np.unique(np.linspace(0, len(group) - 1, min(per_row, len(group))).round())] \
            if group else []
        strip = np.full((label_h + tile, per_row * tile, 3), 32, np.uint8)
        cv2.putText(strip, f"{kind}: {len(group)} in this dataset" + ("" if group else " (none)"), (6, 16),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (240, 240, 240), 1, cv2.LINE_AA)
        for k, b in enumerate(pick):
            shard = next(iter(sorted((dataset_dir / "shards").glob(f"{b['id']}-*.tar"))), None)
            if shard is None:
                continue
            s = _view_near(list(iter_shard(shard)))
            strip[label_h:, k * tile:(k + 1) * tile] = cv2.resize(s.rgb, (tile, tile), interpolation=cv2.INTER_AREA)
            cv2.putText(strip, b["id"][-14:], (k * tile + 4, label_h + tile - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        (220, 220, 220), 1, cv2.LINE_AA)
        rows.append(strip)
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    atomic.write_bytes(path, buf.tobytes())
    n_p, n_s = len(kinds["procedural"]), len(kinds["scanned"])
    if n_p and n_s:
        note = f"{min(per_row, n_p)} of {n_p} procedural berries above {min(per_row, n_s)} of {n_s} scanned ones."
    elif n_p:
        note = ("No scanned berry in this dataset to compare with: render one beside the procedural ones "
                "(e.g. the bundled YCB scan, `straw3d import-mesh samples/ycb_012_strawberry/textured.obj`).")
    else:
        note = "No procedural berry in this dataset (`straw3d synth-berries --version 2` makes some)."
    return f"{CARD_DIR}/{path.name}", note


def _table(rows: list[list[str]], header: list[str]) -> str:
    def esc(x):
        return str(x).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def write_dataset_card(dataset_dir, failed: dict | None = None, problems: list[str] | None = None,
                       n_contact_sheets: int = 4) -> Path:
    """Write ``README.md`` and its figures from the dataset's manifest and shards; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    dataset_dir = Path(dataset_dir)
    manifest = load_manifest(dataset_dir)
    metas = read_annotations(dataset_dir)
    figs = dataset_dir / CARD_DIR
    figs.mkdir(exist_ok=True)
    berries = manifest["berries"]
    photos = is_keypoints_only_dataset(manifest)
    ripeness: dict[str, int] = {}
    for b in berries:
        ripeness[b.get("ripeness", "unknown")] = ripeness.get(b.get("ripeness", "unknown"), 0) + 1
    vis = visibility_rates(metas) if metas else {}
    per = ", ".join(sorted({str(b["n_samples"]) for b in berries}, key=int))
    counts = ([["photos", len(berries)], ["berries (crops)", manifest["n_samples"]], ["shards", manifest["n_shards"]],
               ["berries per photo", per]] if photos else
              [["berries", len(berries)], ["samples", manifest["n_samples"]], ["shards", manifest["n_shards"]],
               ["views per berry", per], ["ripeness", ", ".join(f"{k}: {v}" for k, v in sorted(ripeness.items()))]])
    n_absent = manifest.get("extra", {}).get("n_absent") if photos else None
    counts += [["image size", "×".join(map(str, metas[0]["image_size"])) if metas else "-"],
               ["top visible", f"{vis.get('top', 0):.1%}"], ["tip visible", f"{vis.get('tip', 0):.1%}"],
               # An imported photo's key point nobody labelled: absent (docs/dataset_format.md), not "hidden".
               *([["not labelled (absent)", ", ".join(f"{name} {int(n_absent.get(name, 0))}" for name in KEYPOINT_NAMES)]]
                 if isinstance(n_absent, dict) else []),
               ["created (UTC)", manifest.get("created_utc", "")]]
    what = ("Crops of annotated photos (`straw3d import-annotations`, docs/real_images.md) with top/tip key "
            "points as annotated and **no 3D pose** (no θ, no V), for " if photos else
            "Rendered views of strawberries with exact top/tip key points and pose ground truth, for ")
    lines = [
        "# Straw3D dataset card", "",
        what + "fruit-pose estimation (Le Louëdec & Cielniak, *Key Point-based Orientation Estimation of "
        "Strawberries for Robotic Fruit Picking*). Format: `docs/dataset_format.md`; conventions "
        "(φ = roll, θ = pitch, OpenCV cameras): `docs/conventions.md`.", "",
        "## Counts", "",
        _table(counts, ["", ""]), "",
    ]
    if failed:
        lines += ["## Berries that failed in the last build (not in this dataset)", "",
                  _table([[b, str(e).splitlines()[0][:200]] for b, e in sorted(failed.items())], ["berry", "error"]), ""]
    if problems:
        lines += ["## Verification problems", ""] + [f"- {p}" for p in problems[:50]] + [""]
    else:
        lines += ["`straw3d verify` found no problems when this card was written.", ""]
    posed = [m for m in metas if "angles_deg" in m]
    if photos:
        extra = manifest.get("extra", {})
        lines += [f"{extra.get('n_masked', 0)} of {manifest['n_samples']} crops masked (outline or mask file), "
                  f"{extra.get('n_calyx_masked', 0)} with the calyx cut out; {extra.get('n_skipped', 0)} annotations "
                  "skipped on import (`manifest.json` extra.skipped)." + (f" Note: {extra['note']}" if extra.get("note") else ""),
                  ""]
    if posed:
        lines += ["## Pose distribution", "", f"![phi and theta histograms]({plot_angles(posed, figs / 'angles.png')})", ""]
    if metas:
        lines += ["## Key points", "",
                  f"![key point position heatmaps]({plot_keypoint_heatmaps(metas, figs / 'keypoint_heatmaps.png')})", ""]
    if posed:
        lines += [f"![key point visibility]({plot_visibility(posed, figs / 'visibility.png')})", ""]
    if not photos and berries:
        img, note = plot_procedural_vs_scanned(dataset_dir, berries, figs / "procedural_vs_scanned.png")
        lines += ["## Procedural and scanned berries", "", note, "", f"![procedural and scanned berries]({img})", ""]
    sheets = [b for b in berries if (dataset_dir / b.get("contact_sheet", "")).is_file()]
    if sheets and n_contact_sheets:
        pick = [sheets[int(i)] for i in np.unique(np.linspace(0, len(sheets) - 1, min(n_contact_sheets, len(sheets))).round())]
        lines += ["## Contact sheets", "", f"{len(pick)} of {len(sheets)} (all in `contact_sheets/`).", ""]
        lines += [f"### {b['id']}\n\n![{b['id']}]({b['contact_sheet']})\n" for b in pick]
    lines += ["## Source scans and licences", "",
              _table([[b["id"], b.get("source", ""), b.get("licence", ""), b.get("attribution", ""),
                       b.get("ripeness", ""), b.get("n_samples", "")] for b in berries],
                     ["berry", "source", "licence", "attribution", "ripeness", "samples"]), "",
              "## Seeds", "", "```yaml", yaml.safe_dump(manifest.get("seeds", {}), sort_keys=False).rstrip(), "```", "",
              "## Software", "", _table([[k, v] for k, v in manifest.get("software", {}).items()], ["package", "version"]), "",
              "## Config", "", "```yaml", yaml.safe_dump(manifest.get("config", {}), sort_keys=False).rstrip(), "```", ""]
    if manifest.get("extra", {}).get("build"):
        lines += [f"Code version: `{manifest['extra']['build'].get('code_version', '')}`.", ""]
    path = dataset_dir / "README.md"
    atomic.write_text(path, "\n".join(lines))
    return path
