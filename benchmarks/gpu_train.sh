#!/usr/bin/env bash
# One prepared training benchmark for a GPU machine (issue 6, "GPU"): render a synthetic dataset,
# train the paper's S = 8 stacked hourglass, the theta regressor and the baseline on one
# berry-grouped fold within a few minutes, then print key point errors, epsilon per method and the
# batch-1 latency (CPU and GPU) from `straw3d evaluate`.
#
#   benchmarks/gpu_train.sh                 # GPU machine: paper-size models, time-capped
#   TINY=1 benchmarks/gpu_train.sh          # the same steps at toy size, to check it on a CPU
#
# Environment: OUT (default build/gpu_train), PY (default .venv/bin/python, else python3), KP_S /
# REG_S (training time caps in seconds), N_BERRIES, SEED, DATASET (an already rendered dataset:
# skips synthesis and rendering -- the GPU machines have torch but no bpy, so render here with
# `DATASET_ONLY=1 benchmarks/gpu_train.sh`, carry OUT/dataset, and pass DATASET=... there).
# Everything it makes goes under OUT; the report is OUT/report/report.md. Paste the printed
# figures, with the card, into benchmarks/results/train.md.
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${PY:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PY=.venv/bin/python; else PY=python3; fi
fi
OUT=${OUT:-build/gpu_train}
SEED=${SEED:-0}
S3D=("$PY" -m straw3d)
# Training and evaluation only need torch, numpy, OpenCV, PIL, matplotlib and tqdm: call that
# command group alone, so a machine without bpy/trimesh (the GPU image) can run it.
TRAIN_CLI=("$PY" -c 'import argparse, sys
from straw3d.commands import train as t
p = argparse.ArgumentParser(prog="straw3d"); t.register(p.add_subparsers())
a = p.parse_args(); sys.exit(a.func(a))')

if [[ "${TINY:-0}" == 1 ]]; then
  N_BERRIES=${N_BERRIES:-4}; FOLDS=2; THETA_NUM=3; N_PHI=2; SAMPLES=2
  KP_SET=(n_stacks=1 channels=16 depth=2 input_size=64 heatmap_size=16 sigma=0.5 epochs=2 max_train_s=${KP_S:-60})
  REG_SET=(input_size=64 epochs=2 max_train_s=${REG_S:-30})
  PRESET=cpu-small; DEVICE=cpu
else
  # 10 berries x 42 views (theta 6 x phi 7); 5 folds grouped by berry -> 2 test berries (84 views).
  N_BERRIES=${N_BERRIES:-10}; FOLDS=5; THETA_NUM=6; N_PHI=7; SAMPLES=16
  KP_SET=(epochs=40 batch_size=16 workers=6 max_train_s=${KP_S:-200})
  REG_SET=(epochs=30 batch_size=32 workers=6 max_train_s=${REG_S:-60})
  PRESET=paper; DEVICE=auto
fi

mkdir -p "$OUT"
"$PY" - <<EOF
import torch
print("torch", torch.__version__, "cuda:", torch.cuda.is_available(),
      torch.cuda.get_device_name() if torch.cuda.is_available() else "(no GPU)")
EOF

t0=$(date +%s)
DATA=${DATASET:-$OUT/dataset}
if [[ ! -f "$DATA/manifest.json" ]]; then
  "${S3D[@]}" synth-berries "$N_BERRIES" --out "$OUT/berries" --seed "$SEED" --faces 3000 --texture-px 512 --overwrite
  cat > "$OUT/render.yaml" <<EOF
render:
  samples: $SAMPLES
  theta: {start: 0.0, stop: 90.0, num: $THETA_NUM}
  n_phi: $N_PHI
EOF
  "${S3D[@]}" render "$OUT"/berries/*/ --out "$OUT/dataset" --config "$OUT/render.yaml" --seed "$SEED" \
    --device "$([[ $DEVICE == cpu ]] && echo cpu || echo auto)" --overwrite
fi
if [[ "${DATASET_ONLY:-0}" == 1 ]]; then echo "dataset in $DATA"; exit 0; fi
if [[ -n "${DATASET:-}" ]]; then mkdir -p "$OUT/data"; cp -r "$DATASET/." "$OUT/data/"; DATA=$OUT/data; fi
"${TRAIN_CLI[@]}" splits "$DATA" --folds "$FOLDS" --seed "$SEED" --overwrite
t1=$(date +%s)
echo "dataset: $((t1 - t0)) s"

rm -rf "$OUT/runs"
"${TRAIN_CLI[@]}" train keypoints --data "$DATA" --fold 0 --out "$OUT/runs/keypoints" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${KP_SET[@]}"
"${TRAIN_CLI[@]}" train theta --data "$DATA" --fold 0 --out "$OUT/runs/theta" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${REG_SET[@]}"
"${TRAIN_CLI[@]}" train baseline --data "$DATA" --fold 0 --out "$OUT/runs/baseline" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${REG_SET[@]}"
t2=$(date +%s)
echo "training: $((t2 - t1)) s"

"${TRAIN_CLI[@]}" evaluate --data "$DATA" --runs "$OUT"/runs/* --out "$OUT/report" --device "$DEVICE"
echo "total: $(( $(date +%s) - t0 )) s"
echo "==== $OUT/report/report.md ===="
cat "$OUT/report/report.md"
