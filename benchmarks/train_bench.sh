#!/usr/bin/env bash
# Training benchmark (issue 6): render (or take) a synthetic dataset, train the key point detector,
# the theta regressor and the baseline on berry-grouped folds, then print key point errors,
# epsilon per method and batch-1 latency from `straw3d evaluate` -- all methods on the same folds.
#
#   MODE=gpu  benchmarks/train_bench.sh   # = benchmarks/gpu_train.sh: paper-size models, time-capped
#   MODE=cpu  benchmarks/train_bench.sh   # the 2-core machine: cpu-small models on 3 folds (~45 min)
#   MODE=tiny benchmarks/train_bench.sh   # the same steps at toy size, to check the script (~30 s)
#
# Environment: OUT (default build/train_bench-MODE), PY (default .venv/bin/python, else python3),
# DATASET (an already rendered dataset: skips synthesis and rendering -- the GPU machines have torch
# but no bpy, so render here with DATASET_ONLY=1, carry OUT/dataset, pass DATASET=... there),
# N_BERRIES, SEED, FOLDS (k of the splits), RUN_FOLDS (which folds to train, e.g. "0 1 2"),
# KP_S / REG_S (training time caps in seconds per model), THREADS (torch CPU threads).
# Everything it makes goes under OUT; the report is OUT/report/report.md. Record the printed
# figures, with the machine, in benchmarks/results/train.md.
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${PY:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PY=.venv/bin/python; else PY=python3; fi
fi
MODE=${MODE:-gpu}
OUT=${OUT:-build/train_bench-$MODE}
SEED=${SEED:-0}
S3D=("$PY" -m straw3d)
# Training and evaluation only need torch, numpy, OpenCV, PIL, matplotlib and tqdm: call that
# command group alone, so a machine without bpy/trimesh (the GPU image) can run it.
TRAIN_CLI=("$PY" -c 'import argparse, sys
from straw3d.commands import train as t
p = argparse.ArgumentParser(prog="straw3d"); t.register(p.add_subparsers())
a = p.parse_args(); sys.exit(a.func(a))')

case "$MODE" in
  tiny)
    N_BERRIES=${N_BERRIES:-4}; FOLDS=${FOLDS:-2}; RUN_FOLDS=${RUN_FOLDS:-0}; THETA_NUM=3; N_PHI=2; SAMPLES=2
    KP_SET=(n_stacks=1 channels=16 depth=2 input_size=64 heatmap_size=16 sigma=0.5 epochs=2 max_train_s=${KP_S:-60})
    REG_SET=(input_size=64 epochs=2 max_train_s=${REG_S:-30})
    PRESET=cpu-small; DEVICE=cpu ;;
  cpu)
    # 24 berries x 84 views; 6 folds of 4 berries -> 336 held-out views per fold.
    N_BERRIES=${N_BERRIES:-24}; FOLDS=${FOLDS:-6}; RUN_FOLDS=${RUN_FOLDS:-0 1 2}; THETA_NUM=12; N_PHI=7; SAMPLES=4
    KP_SET=(max_train_s=${KP_S:-420} epochs=60)
    REG_SET=(max_train_s=${REG_S:-150} epochs=60)
    PRESET=cpu-small; DEVICE=cpu ;;
  gpu)
    # 10 berries x 42 views (theta 6 x phi 7; ~30 MB, small enough to carry to the GPU machine);
    # 5 folds grouped by berry -> 2 test berries (84 views).
    N_BERRIES=${N_BERRIES:-10}; FOLDS=${FOLDS:-5}; RUN_FOLDS=${RUN_FOLDS:-0}; THETA_NUM=6; N_PHI=7; SAMPLES=16
    KP_SET=(epochs=40 batch_size=16 workers=6 max_train_s=${KP_S:-200})
    REG_SET=(epochs=30 batch_size=32 workers=6 max_train_s=${REG_S:-60})
    PRESET=paper; DEVICE=auto ;;
  *) echo "MODE must be gpu, cpu or tiny, not '$MODE'" >&2; exit 2 ;;
esac
THREADS_ARG=(); [[ -n "${THREADS:-}" ]] && THREADS_ARG=(--threads "$THREADS")

mkdir -p "$OUT"
"$PY" - <<EOF
import os, torch
print("machine:", os.cpu_count(), "CPUs; torch", torch.__version__, "cuda:", torch.cuda.is_available(),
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
if [[ -n "${DATASET:-}" ]]; then
  # Work on a copy: the splits written below must not change the caller's dataset.
  mkdir -p "$OUT/data"; cp -r "$DATASET/." "$OUT/data/"; DATA=$OUT/data
fi
"${TRAIN_CLI[@]}" splits "$DATA" --folds "$FOLDS" --seed "$SEED" --overwrite
t1=$(date +%s)
echo "dataset: $((t1 - t0)) s"

rm -rf "$OUT/runs"
for K in $RUN_FOLDS; do
  for KIND in keypoints theta baseline; do
    if [[ $KIND == keypoints ]]; then SET=("${KP_SET[@]}"); else SET=("${REG_SET[@]}"); fi
    "${TRAIN_CLI[@]}" train "$KIND" --data "$DATA" --fold "$K" --out "$OUT/runs/$KIND-$K" --preset "$PRESET" \
      --seed "$SEED" --device "$DEVICE" "${THREADS_ARG[@]}" --set "${SET[@]}"
  done
done
t2=$(date +%s)
echo "training: $((t2 - t1)) s"

"${TRAIN_CLI[@]}" evaluate --data "$DATA" --runs "$OUT"/runs/* --out "$OUT/report" --device "$DEVICE" "${THREADS_ARG[@]}"
echo "total: $(( $(date +%s) - t0 )) s"
echo "==== $OUT/report/report.md ===="
cat "$OUT/report/report.md"
