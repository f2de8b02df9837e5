#!/usr/bin/env bash
# Train the depth network on a GPU for a bounded time, then score it and the shipped one on the
# flight-pose set (docs/architecture.md, "Depth"). Needs a Python with the project and a CUDA torch.
#
#   bash scripts/gpu-depth.sh [OUT]        # OUT: $OUT, else data/gpu-depth
#
# NAVREN_GPU_MINUTES (default 8) bounds the training; NAVREN_GPU_FRAMES (default 4000) is the
# frames each render process draws (one process per core but one, seeds 101, 102, ...);
# NAVREN_GPU_DEVICE (default cuda) and NAVREN_FLIGHT_SET (default the shipped set) are for its test.
set -euo pipefail
out=${1:-${OUT:-data/gpu-depth}}
minutes=${NAVREN_GPU_MINUTES:-8}
frames=${NAVREN_GPU_FRAMES:-4000}
device=${NAVREN_GPU_DEVICE:-cuda}
fset=${NAVREN_FLIGHT_SET:-server/depth/flight_set}
py=${PYTHON:-python}
jobs=$(( $(nproc) > 2 ? $(nproc) - 1 : 1 ))
mkdir -p "$out"
if [ "$device" = cuda ]; then
  "$py" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA device for torch ' + torch.__version__)"
fi

echo "rendering $jobs x $frames frames"
t0=$(date +%s)
sets=()
for i in $(seq 1 "$jobs"); do
  OMP_NUM_THREADS=1 "$py" -m server.cli.main depth dataset --out "$out/data-$i" --n "$frames" --seed $((100 + i)) \
    > "$out/data-$i.log" 2>&1 &
  sets+=("$out/data-$i")
done
wait
echo "rendered in $(( $(date +%s) - t0 )) s"

"$py" -m server.cli.main depth train --data "${sets[@]}" --init server/depth/weights/depthnet --device "$device" --amp \
  --batch 256 --lr 1e-3 --epochs 40 --max-minutes "$minutes" --seed 0 --out "$out/depthnet" | tee "$out/train.json"

for m in shipped trained; do
  model=$([ "$m" = trained ] && echo "--model $out/depthnet" || true)
  # shellcheck disable=SC2086
  OMP_NUM_THREADS=2 "$py" -m server.cli.main bench depth --poses flight --set "$fset" $model --json "$out/bench-flight-$m.json"
done
echo "checkpoint $out/depthnet.{safetensors,json}; flight-pose scores $out/bench-flight-{shipped,trained}.json"
