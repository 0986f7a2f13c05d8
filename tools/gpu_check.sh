#!/usr/bin/env bash
# The GPU path end to end on the smoke manifest, against the CPU path, in one table.
#
#   tools/gpu_check.sh [OUT]        (default OUT: runs/gpu-check)
#
# Runs every stage of manifests/smoke.yaml twice: llvm_ad_rgb with --device cpu, then
# cuda_ad_rgb with --device cuda (renders on the GPU with Dr.Jit's CUDA backend, training and the
# learned evaluation with torch on CUDA), then one data-parallel train_r on the GPU(s) with
# NCCL. Prints a table: each stage, its seconds on each device, and where the two must agree
# (bench gpu-compare: renders within 2 %, training losses within 25 %). Under five minutes on a
# GPU machine with 16 cores. Needs an NVIDIA GPU and driver, and the project set up
# (make setup: torch's CUDA wheel, mitsuba); exits 2, saying why, where either is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${1:-runs/gpu-check}
MANIFEST=manifests/smoke.yaml

[ -x "$PY" ] || { echo "gpu_check: $PY not found: run make setup first" >&2; exit 2; }
command -v nvidia-smi >/dev/null || { echo "gpu_check: no nvidia-smi: not a GPU machine" >&2; exit 2; }
"$PY" - <<'EOF' || exit 2
import sys
import torch
import drjit as dr
if not torch.cuda.is_available():
    sys.exit(f"gpu_check: torch {torch.__version__} sees no CUDA device")
if not dr.has_backend(dr.JitBackend.CUDA):
    sys.exit("gpu_check: Dr.Jit has no CUDA backend on this machine")
print(f"gpu_check: {torch.cuda.get_device_name(0)}, torch {torch.__version__}, "
      f"{torch.cuda.device_count()} device(s)")
EOF

rm -rf "$OUT"
mkdir -p "$OUT"
SECONDS_JSON="$OUT/seconds.json"
echo "{}" > "$SECONDS_JSON"

stage_time() {  # device run-folder stage extra-args...
  local dev=$1 out=$2 stage=$3; shift 3
  local t0 t1
  t0=$(date +%s.%N)
  "$PY" -m pipeline "$stage" --manifest "$MANIFEST" --out "$out" --no-progress "$@" \
      > "$OUT/$dev-$stage.log" 2>&1 || { echo "gpu_check: $stage on $dev failed:" >&2;
                                          tail -20 "$OUT/$dev-$stage.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  "$PY" - "$SECONDS_JSON" "$stage" "$dev" "$t0" "$t1" <<'EOF'
import json, sys
path, stage, dev, t0, t1 = sys.argv[1:]
d = json.load(open(path))
d.setdefault(stage, {})[dev] = float(t1) - float(t0)
json.dump(d, open(path, "w"))
EOF
}

for stage in scenegen groundtruth train_r train_q eval; do
  stage_time cpu "$OUT/cpu" "$stage" --variant llvm_ad_rgb --device cpu
  stage_time gpu "$OUT/gpu" "$stage" --variant cuda_ad_rgb --device cuda
done

# Data-parallel training on the GPU(s): every process its own GPU (NCCL); one GPU gives one
# process, so this checks the NCCL path only where there are two.
GPUS=$("$PY" -c "import torch; print(torch.cuda.device_count())")
if [ "$GPUS" -ge 2 ]; then
  mkdir -p "$OUT/ddp"
  cp -r "$OUT/gpu/scenegen" "$OUT/gpu/groundtruth" "$OUT/gpu/manifest.resolved.yaml" "$OUT/ddp/"
  stage_time ddp "$OUT/ddp" train_r --variant cuda_ad_rgb --device cuda --train-processes 2
  echo "gpu_check: train_r data-parallel on 2 GPUs: $OUT/ddp/train_r"
else
  echo "gpu_check: 1 GPU: the 2-process NCCL training was not run (tests/distributed runs gloo)"
fi

"$PY" -m pipeline bench gpu-compare --cpu "$OUT/cpu" --gpu "$OUT/gpu" --seconds "$SECONDS_JSON"
