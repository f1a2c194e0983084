#!/usr/bin/env bash
# Training benchmark (issue 6, 11): render (or take) a synthetic dataset, train the key point detector,
# the theta regressor and the baseline on the folds of each draw (splits + training seeds), evaluate
# all methods on the same folds with `straw3d evaluate`, pool the draws with `straw3d pool-reports`,
# and write every figure to a run file, benchmarks/results/runs/train-MODE-<time>.json.
#
#   MODE=gpu  benchmarks/train_bench.sh   # = benchmarks/gpu_train.sh: the `paper` preset as printed
#   MODE=cpu  benchmarks/train_bench.sh   # the 2-core machine: cpu-small models on 3 folds (~40 min a draw)
#   MODE=tiny benchmarks/train_bench.sh   # the same steps at toy size, to check the script (~1 min)
#
# Every model trains a fixed number of epochs (no time limit): the figures must not depend on the
# machine's load. Environment: OUT (default build/train_bench-MODE), PY (default .venv/bin/python,
# else python3), DATASET (an already rendered dataset: skips synthesis and rendering -- the GPU
# machines have torch but no bpy, so render here with DATASET_ONLY=1, carry OUT/dataset, pass
# DATASET=... there), N_BERRIES, SEEDS (one draw per seed: splits and training seeds; default "0";
# the dataset is synthesised and rendered with DATA_SEED, default the first of SEEDS), FOLDS (k of
# the splits), RUN_FOLDS (which folds to train, e.g. "0 1 2"), SPLIT_BY (berry, the default; image:
# the other protocol; "berry image": both on the same data, in one run), KP_EPOCHS / REG_EPOCHS, THREADS (torch CPU threads),
# THETA_NUM x N_PHI (the view grid) and SAMPLES (Cycles) of the rendered dataset.
# Everything it makes goes under OUT; each draw's report is OUT/draw-SPLIT_BY-SEED/report/report.md,
# draws of one protocol pooled in OUT/pooled-SPLIT_BY/pooled.md.
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${PY:-}" ]]; then
  if [[ -x .venv/bin/python ]]; then PY=.venv/bin/python; else PY=python3; fi
fi
MODE=${MODE:-gpu}
OUT=${OUT:-build/train_bench-$MODE}
SEEDS=${SEEDS:-${SEED:-0}}
DATA_SEED=${DATA_SEED:-${SEEDS%% *}}
SPLIT_BY=${SPLIT_BY:-berry}
S3D=("$PY" -m straw3d)
# Training and evaluation only need torch, numpy, OpenCV, PIL, matplotlib and tqdm: call that
# command group alone, so a machine without bpy/trimesh (the GPU image) can run it.
TRAIN_CLI=("$PY" -c 'import sys
from straw3d.cli import Parser
from straw3d.commands import train as t
p = Parser(prog="straw3d"); t.register(p.add_subparsers())
a = p.parse_args(); sys.exit(a.func(a))')

case "$MODE" in
  tiny)
    N_BERRIES=${N_BERRIES:-4}; FOLDS=${FOLDS:-2}; RUN_FOLDS=${RUN_FOLDS:-0}
    THETA_NUM=${THETA_NUM:-3}; N_PHI=${N_PHI:-2}; SAMPLES=${SAMPLES:-2}
    KP_SET=(n_stacks=1 channels=16 depth=2 input_size=64 heatmap_size=16 sigma=0.5 epochs=${KP_EPOCHS:-2})
    REG_SET=(input_size=64 epochs=${REG_EPOCHS:-2})
    PRESET=cpu-small; DEVICE=cpu ;;
  cpu)
    # 24 berries x 84 views; 6 folds of 4 berries -> 336 held-out views per fold. 18 and 35 epochs:
    # what the earlier 420 s / 150 s caps gave on a quiet machine, now fixed.
    N_BERRIES=${N_BERRIES:-24}; FOLDS=${FOLDS:-6}; RUN_FOLDS=${RUN_FOLDS:-0 1 2}
    THETA_NUM=${THETA_NUM:-12}; N_PHI=${N_PHI:-7}; SAMPLES=${SAMPLES:-4}
    KP_SET=(epochs=${KP_EPOCHS:-18})
    REG_SET=(epochs=${REG_EPOCHS:-35})
    PRESET=cpu-small; DEVICE=cpu ;;
  gpu)
    # 10 berries x 42 views (theta 6 x phi 7; ~30 MB, small enough to carry to the GPU machine);
    # 5 folds grouped by berry -> 2 test berries (84 views). The `paper` preset as printed
    # (key points lr 1e-4, 6 epochs; regressors lr 1e-5, 6 epochs); only batch and loader sizes set.
    N_BERRIES=${N_BERRIES:-10}; FOLDS=${FOLDS:-5}; RUN_FOLDS=${RUN_FOLDS:-0}
    THETA_NUM=${THETA_NUM:-6}; N_PHI=${N_PHI:-7}; SAMPLES=${SAMPLES:-16}
    KP_SET=(batch_size=16 workers=6 ${KP_EPOCHS:+epochs=$KP_EPOCHS})
    REG_SET=(batch_size=32 workers=6 ${REG_EPOCHS:+epochs=$REG_EPOCHS})
    PRESET=paper; DEVICE=auto ;;
  *) echo "MODE must be gpu, cpu or tiny, not '$MODE'" >&2; exit 2 ;;
esac
THREADS_ARG=(); [[ -n "${THREADS:-}" ]] && THREADS_ARG=(--threads "$THREADS")

mkdir -p "$OUT"
START=$("$PY" benchmarks/runfile.py start)
"$PY" - <<EOF
import os, torch
print("machine:", os.cpu_count(), "CPUs; torch", torch.__version__, "cuda:", torch.cuda.is_available(),
      torch.cuda.get_device_name() if torch.cuda.is_available() else "(no GPU)")
EOF

t0=$(date +%s)
DATA=${DATASET:-$OUT/dataset}
if [[ ! -f "$DATA/manifest.json" ]]; then
  "${S3D[@]}" synth-berries "$N_BERRIES" --out "$OUT/berries" --seed "$DATA_SEED" --faces 3000 --texture-px 512 --overwrite
  cat > "$OUT/render.yaml" <<EOF
render:
  samples: $SAMPLES
  theta: {start: 0.0, stop: 90.0, num: $THETA_NUM}
  n_phi: $N_PHI
EOF
  "${S3D[@]}" render "$OUT"/berries/*/ --out "$OUT/dataset" --config "$OUT/render.yaml" --seed "$DATA_SEED" \
    --device "$([[ $DEVICE == cpu ]] && echo cpu || echo auto)" --overwrite
fi
if [[ "${DATASET_ONLY:-0}" == 1 ]]; then echo "dataset in $DATA"; exit 0; fi
if [[ -n "${DATASET:-}" ]]; then
  # Work on a copy: the splits written below must not change the caller's dataset.
  rm -rf "$OUT/data"; mkdir -p "$OUT/data"; cp -r "$DATASET/." "$OUT/data/"; DATA=$OUT/data
fi
t1=$(date +%s)
echo "dataset: $((t1 - t0)) s"

REPORTS=()
for BY in $SPLIT_BY; do
  BY_REPORTS=()
  for S in $SEEDS; do
    D=$OUT/draw-$BY-$S
    rm -rf "$D"; mkdir -p "$D"
    "${TRAIN_CLI[@]}" splits "$DATA" --folds "$FOLDS" --seed "$S" --by "$BY" --overwrite
    cp "$DATA/splits.json" "$D/splits.json"
    for K in $RUN_FOLDS; do
      for KIND in keypoints theta baseline; do
        if [[ $KIND == keypoints ]]; then SET=("${KP_SET[@]}"); else SET=("${REG_SET[@]}"); fi
        "${TRAIN_CLI[@]}" train "$KIND" --data "$DATA" --fold "$K" --out "$D/runs/$KIND-$K" --preset "$PRESET" \
          --seed "$S" --device "$DEVICE" --splits "$D/splits.json" "${THREADS_ARG[@]}" --set "${SET[@]}"
      done
    done
    "${TRAIN_CLI[@]}" evaluate --data "$DATA" --runs "$D"/runs/* --out "$D/report" --device "$DEVICE" "${THREADS_ARG[@]}"
    REPORTS+=("$D/report"); BY_REPORTS+=("$D/report")
  done
  if (( ${#BY_REPORTS[@]} > 1 )); then
    "${TRAIN_CLI[@]}" pool-reports "${BY_REPORTS[@]}" --out "$OUT/pooled-$BY"
  fi
done
t2=$(date +%s)
echo "training and evaluation: $((t2 - t1)) s"
echo "{\"dataset_s\": $((t1 - t0)), \"train_and_evaluate_s\": $((t2 - t1)), \"total_s\": $(( $(date +%s) - t0 ))}" \
  > "$OUT/timings.json"
"$PY" benchmarks/train_figures.py "$OUT" > "$OUT/figures.json"
# Every variable that shapes the figures, defaults included, so that the run file says what ran.
PARAMS=(MODE SEEDS DATA_SEED SPLIT_BY N_BERRIES FOLDS RUN_FOLDS THETA_NUM N_PHI SAMPLES PRESET DEVICE THREADS DATASET)
ASSIGN=(); for k in "${PARAMS[@]}"; do ASSIGN+=("$k=${!k:-}"); done
"$PY" -c 'import json, sys
p = dict(a.split("=", 1) for a in sys.argv[2:])
p["KP_SET"], p["REG_SET"] = p.pop("KP_SET").split(), p.pop("REG_SET").split()
open(sys.argv[1], "w").write(json.dumps(p, indent=1))' "$OUT/parameters.json" "${ASSIGN[@]}" \
  "KP_SET=${KP_SET[*]}" "REG_SET=${REG_SET[*]}"
"$PY" benchmarks/runfile.py write "train-$MODE" --figures "$OUT/figures.json" --start "$START" \
  --threads "${THREADS:-0}" --parameters "$OUT/parameters.json" \
  --command "$(printf '%q ' "${ASSIGN[@]}")benchmarks/train_bench.sh"
echo "total: $(( $(date +%s) - t0 )) s"
for R in "${REPORTS[@]}"; do echo "==== $R/report.md ===="; cat "$R/report.md"; done
for P in "$OUT"/pooled-*/pooled.md; do [[ -f "$P" ]] && cat "$P"; done
exit 0
