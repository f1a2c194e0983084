"""The evaluation report: figures (the paper's Fig. 7-style distribution and per-theta plots) and
Markdown with Table I, epsilon per method, latency, and the paper's numbers on *its* data."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _method_order(methods):
    # Learned methods first, then the numerical variants: the comparison the paper draws.
    rank = lambda m: (0 if m.startswith("theta") else 1 if m.startswith("baseline") else 2, m)  # noqa: E731
    return sorted(methods, key=rank)


def write_figures(result: dict, out_dir) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    rows = [r for r in result["samples"] if all(m in r["epsilon"] for m in result["methods"])]
    methods = _method_order(result["methods"])
    figs = {}

    fig, ax = plt.subplots(figsize=(9, 0.6 * len(methods) + 1.8))
    data = [[r["epsilon"][m] for r in rows] for m in methods]
    ax.boxplot(data, orientation="horizontal", showmeans=True, meanline=False, widths=0.6,
               medianprops={"color": "C3", "linewidth": 2},
               meanprops={"marker": "D", "markerfacecolor": "C0", "markeredgecolor": "C0", "markersize": 5})
    ax.set_yticks(range(1, len(methods) + 1), methods, fontsize=8)
    for i, d in enumerate(data, start=1):
        ax.text(1.01, i, f"median {np.median(d):.1f}°, mean {np.mean(d):.1f}°", transform=ax.get_yaxis_transform(),
                va="center", fontsize=8)
    ax.set_xlabel("orientation error ε = acos(V_pred · V_gt) [deg]")
    ax.set_title(f"ε per method, {len(rows)} test views, folds {result['folds']} (red: median, blue ◆: mean)",
                 fontsize=9)
    fig.tight_layout()
    figs["epsilon_distribution"] = "epsilon_distribution.png"
    fig.savefig(out_dir / figs["epsilon_distribution"], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    thetas = np.array([r["theta_gt"] for r in rows])
    levels = np.unique(np.round(thetas, 1))
    for m in methods:
        e = np.array([r["epsilon"][m] for r in rows])
        med = [np.median(e[np.round(thetas, 1) == t]) for t in levels]
        ax.plot(levels, med, marker="o", label=m, linestyle="-" if not m.startswith("numerical") else "--")
    ax.set_xlabel("ground-truth θ [deg]")
    ax.set_ylabel("median ε [deg]")
    ax.set_title("median orientation error per θ value", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    figs["epsilon_per_theta"] = "epsilon_per_theta.png"
    fig.savefig(out_dir / figs["epsilon_per_theta"], dpi=110)
    plt.close(fig)

    allrows = result["samples"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, name in zip(axes[:2], ("e_top", "e_tip")):
        model = [r[name] for r in allrows]
        trivial = [r[name + "_trivial"] for r in allrows]
        hi = max(max(model), max(trivial))
        bins = np.linspace(0, hi, 25)
        ax.hist(trivial, bins=bins, alpha=0.5, label="mean training key point", color="grey")
        ax.hist(model, bins=bins, alpha=0.7, label="hourglass", color="C0")
        ax.axvline(np.median(model), color="C0", linestyle="--")
        ax.set_xlabel(f"{name} [px at 256]")
        ax.legend(fontsize=7)
    axes[2].hist([r["e_phi"] for r in allrows], bins=np.linspace(0, 180, 37), color="C2")
    axes[2].set_xlabel("e_φ [deg]")
    fig.suptitle("key point and in-plane angle errors (dashed: median)", fontsize=9)
    fig.tight_layout()
    figs["keypoint_errors"] = "keypoint_errors.png"
    fig.savefig(out_dir / figs["keypoint_errors"], dpi=110)
    plt.close(fig)
    return figs


def _ms(s, unit=""):
    if s["median"] is None:
        return "n/a"
    return f"{s['median']:.2f} ± {s['std']:.2f}{unit}"


def _gain_pct(supervised, baseline):
    """How much lower (%) the supervised median epsilon is than the baseline's; None if unknown."""
    if supervised is None or not baseline:
        return None
    return 100.0 * (1.0 - supervised / baseline)


def _per_fold_table(result: dict) -> list[str]:
    per = result.get("epsilon_per_fold") or {}
    if not per:
        return []
    folds = list(per)
    lines = ["Median ε per test fold [deg] (each fold's held-out berries):", "",
             "| method | " + " | ".join(f"fold {f}" for f in folds) + " |", "|---|" + "---|" * len(folds)]
    for m in _method_order(result["methods"]):
        cells = [per[f].get(m, {}).get("median") for f in folds]
        lines.append(f"| {m} | " + " | ".join("n/a" if c is None else f"{c:.2f}" for c in cells) + " |")
    sup, base = "theta regressor", "baseline (Wagner et al.)"
    if sup in result["methods"] and base in result["methods"]:
        gains = [_gain_pct(per[f].get(sup, {}).get("median"), per[f].get(base, {}).get("median")) for f in folds]
        gains = ["n/a" if g is None else f"{g:+.1f} %" for g in gains]
        lines.append("| θ regressor below baseline | " + " | ".join(gains) + " |")
    return lines + [""]


def markdown(result: dict) -> str:
    t, tr, paper = result["table1"], result["trivial"], result["paper"]
    n = t["e_top"]["n"]
    lines = [
        "# Straw3D evaluation report", "",
        f"Dataset `{result['dataset']}` (manifest sha256 `{result['dataset_manifest_sha256'][:16]}…`), "
        f"presets {result['presets']}, test folds {result['folds']} of a {result['split']['k']}-fold split "
        f"grouped by berry (seed {result['split']['split_seed']}), {n} test views.", "",
        "**Different data.** The paper's numbers are on its own Straw3D (real scanned berries, its own "
        "renders) and its 10-fold split was *not grouped by berry*: views of one berry were in both train "
        "and test, which inflates its scores. Ours are on this dataset with no berry in both. Compare "
        "trends, not digits.", "",
        "## Table I: key points and in-plane angle (median ± std)", "",
        "| | e_top [px] | e_tip [px] | e_φ [deg] |", "|---|---|---|---|",
        f"| ours: stacked hourglass | {_ms(t['e_top'])} | {_ms(t['e_tip'])} | {_ms(t['e_phi'])} |",
        f"| ours: trivial (mean training key point) | {_ms(tr['e_top'])} | {_ms(tr['e_tip'])} | – |",
        f"| paper (its data) | {paper['e_top_px'][0]:.2f} ± {paper['e_top_px'][1]:.2f} | "
        f"{paper['e_tip_px'][0]:.2f} ± {paper['e_tip_px'][1]:.2f} | {paper['e_phi_deg'][0]:.2f} ± {paper['e_phi_deg'][1]:.2f} |",
        "", "Errors in pixels of the 256 × 256 image; key points decoded as the argmax of the pixel-wise "
        "maximum over the stacks' heatmaps with log-parabola sub-pixel refinement.", "",
        f"## Orientation error ε = acos(V_pred · V_gt) [deg], {result['epsilon_common_n']} views every method saw", "",
        "| method | median | mean | std |", "|---|---|---|---|",
    ]
    for m in _method_order(result["methods"]):
        s = result["epsilon"][m]
        lines.append(f"| {m} | {s['median']:.2f} | {s['mean']:.2f} | {s['std']:.2f} |" if s["median"] is not None
                     else f"| {m} | n/a | n/a | n/a |")
    lines += [f"| paper, supervised θ (its data) | ≈ {paper['epsilon_supervised_deg']} | | |",
              f"| paper, baseline (its data) | ≈ {paper['epsilon_baseline_deg']} | | |", ""]
    sup, base = result["epsilon"].get("theta regressor"), result["epsilon"].get("baseline (Wagner et al.)")
    gain = _gain_pct(sup and sup["median"], base and base["median"])
    if gain is not None:
        word = "lower" if gain >= 0 else "higher"
        lines += [f"θ regressor vs baseline: median ε {abs(gain):.1f} % {word} (paper: ≈ 27 % lower; target ≥ 25 % lower).", ""]
    lines += _per_fold_table(result)
    lines += ["Calibrated θ-formula parameters (least squares on the training folds' ground truth):", "",
              "| fold | variant | T [px @256] | α | ω | σ |", "|---|---|---|---|---|---|"]
    for fold, per in result["calibrated_params"].items():
        for v, p in per.items():
            lines.append(f"| {fold} | {v} | {p['T']:.1f} | {p['alpha']:.2f} | {p['omega']:.2f} | {p['sigma']:.2f} |")
    lines += ["", "Paper parameters: T = 170 px, α = 54, ω = 50, σ = 40.", "",
              "![ε distribution](epsilon_distribution.png)", "", "![median ε per θ](epsilon_per_theta.png)", "",
              "![key point errors](keypoint_errors.png)", "",
              "## Inference time per image (batch 1)", "", "| model | preset | input [px] | device | median [ms] |",
              "|---|---|---|---|---|"]
    for row in result["timing"]:
        lines.append(f"| {row['model']} | {row['preset']} | {row['input_px']} | {row['device']} | {row['median_ms']:.2f} |")
    lat = paper["latency_ms"]
    lines += [f"| paper: key points + θ (its data) | paper | 256 | {lat['device']} | {lat['keypoints']} + {lat['theta']} |",
              "", "Key point detector timed at the run's input size, from a 256 × 256 image "
              "(the resize is included).", ""]
    return "\n".join(lines)
