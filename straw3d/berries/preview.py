"""A picture of a berry asset for a human: its vertices in three projections, coloured by the
texture and by the calyx label, with the key points and the berry axis drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from straw3d.berries.asset import BerryAsset
from straw3d.berries.calyx import sample_texture

# (horizontal, vertical, depth) berry-frame axes, +1 when the viewer is on the depth axis's
# positive side, and a title, per panel column.
VIEWS = ((0, 1, 2, 1.0, "front (x right, y up)"), (2, 1, 0, -1.0, "side (z right, y up)"),
         (0, 2, 1, 1.0, "from the top (x right, z down)"))


def preview_png(asset: BerryAsset, out_path) -> Path:
    """Write a PNG: top row textured, bottom row calyx (green) / fruit (red), three projections.

    Orthographic, faces painted far to near, Lambert-shaded by the face normal: crude, but
    enough to see that the calyx, the key points and the axis are where they should be.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from matplotlib.collections import PolyCollection
    from PIL import Image

    mesh = trimesh.load(asset.mesh_path, process=False)
    V = np.asarray(mesh.vertices)
    F = np.asarray(mesh.faces)
    tex = Image.open(asset.root / (asset.texture_lowres or _texture_name(asset))).convert("RGB")
    face_uv = np.asarray(mesh.visual.uv)[F].mean(axis=1)
    colours = sample_texture(np.asarray(tex), face_uv)
    is_calyx = np.zeros(len(F), dtype=bool)
    is_calyx[asset.calyx_face_indices()] = True
    labels = np.where(is_calyx[:, None], [0.15, 0.75, 0.15], [0.85, 0.15, 0.15])
    tri = V[F]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    fig, axes = plt.subplots(2, 3, figsize=(12, 8))
    for col, (h, v, depth, sign, title) in enumerate(VIEWS):
        toward_viewer = sign * normal[:, depth]
        order = np.argsort(sign * tri[:, :, depth].mean(axis=1))  # far faces first
        shade = (0.35 + 0.65 * np.abs(toward_viewer))[:, None]
        for row, c in enumerate((colours, labels)):
            ax = axes[row, col]
            polys = tri[order][:, :, [h, v]]
            ax.add_collection(PolyCollection(polys, facecolors=np.clip(c[order] * shade[order], 0, 1),
                                             edgecolors="none", antialiased=False))
            for name, marker in (("top", "^"), ("tip", "v")):
                p = asset.keypoints_3d[name]
                ax.scatter([p[h]], [p[v]], marker=marker, s=90, c="gold", edgecolors="k", zorder=5)
                ax.annotate(name, (p[h], p[v]), textcoords="offset points", xytext=(6, 6))
            ax.plot([asset.top[h], asset.tip[h]], [asset.top[v], asset.tip[v]], "k--", lw=0.8, zorder=4)
            ax.scatter([0], [0], marker="+", s=80, c="k", zorder=5)
            ax.autoscale_view()
            ax.set_aspect("equal")
            if (h, v) == (0, 2):
                ax.invert_yaxis()
            ax.set_title(("texture: " if row == 0 else "calyx (green) / fruit (red): ") + title, fontsize=9)
    fig.suptitle(f"berry '{asset.id}' ({asset.ripeness}); + = centre of mass (key points drawn on top)",
                 fontsize=11)
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=80)
    plt.close(fig)
    return out_path


def _texture_name(asset: BerryAsset) -> str:
    for line in (asset.mesh_path.with_suffix(".mtl")).read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "map_Kd":
            return parts[-1]
    raise FileNotFoundError(f"{asset.mesh_path}: no map_Kd in its material")
