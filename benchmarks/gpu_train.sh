#!/usr/bin/env bash
# One prepared training benchmark for a GPU machine (issue 6, "GPU"): render a synthetic dataset,
# train the paper's S = 8 stacked hourglass, the theta regressor and the baseline on one
# berry-grouped fold within a few minutes, then print key point errors, epsilon per method and the
# batch-1 latency (CPU and GPU) from `straw3d evaluate`.
#
#   benchmarks/gpu_train.sh                 # GPU machine: paper-size models, time-capped
#   TINY=1 benchmarks/gpu_train.sh          # the same steps at toy size, to check it on a CPU
#
# Environment: OUT (default build/gpu_train), PY (default .venv/bin/python), KP_S / REG_S (training
# time caps in seconds), N_BERRIES, SEED. Everything it makes goes under OUT; the report is
# OUT/report/report.md. Paste the printed figures, with the card, into benchmarks/results/train.md.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PY:-.venv/bin/python}
OUT=${OUT:-build/gpu_train}
SEED=${SEED:-0}
S3D=("$PY" -m straw3d)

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
if [[ ! -f "$OUT/dataset/manifest.json" ]]; then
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
"${S3D[@]}" splits "$OUT/dataset" --folds "$FOLDS" --seed "$SEED" --overwrite
t1=$(date +%s)
echo "dataset: $((t1 - t0)) s"

rm -rf "$OUT/runs"
"${S3D[@]}" train keypoints --data "$OUT/dataset" --fold 0 --out "$OUT/runs/keypoints" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${KP_SET[@]}"
"${S3D[@]}" train theta --data "$OUT/dataset" --fold 0 --out "$OUT/runs/theta" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${REG_SET[@]}"
"${S3D[@]}" train baseline --data "$OUT/dataset" --fold 0 --out "$OUT/runs/baseline" --preset "$PRESET" \
  --seed "$SEED" --device "$DEVICE" --set "${REG_SET[@]}"
t2=$(date +%s)
echo "training: $((t2 - t1)) s"

"${S3D[@]}" evaluate --data "$OUT/dataset" --runs "$OUT"/runs/* --out "$OUT/report" --device "$DEVICE"
echo "total: $(( $(date +%s) - t0 )) s"
echo "==== $OUT/report/report.md ===="
cat "$OUT/report/report.md"
