#!/usr/bin/env bash
# GPU check for chemoswim on a machine with a real GPU (e.g. an NVIDIA H100): the adapter and
# its limits, the GPU parity suites at full length, the bench sweep (stored, in workgroup
# memory and matrix-free; MGS and CGS2; B = 1 ... 65,536; chain and ring), environment steps, the CPU baseline and a short GPU
# training run with its learning curve; results under OUT (default ./gpu-check-out).
#
# It runs what scripts/gpu-bundle.sh packed (and builds it first when neither is there and
# cargo is): .gpu-bin.tar.xz (binaries) and .gl/ (the Vulkan loader's
# Debian packages), both carried with the run. Budget: under 8 minutes (each part has its
# own timeout; a part that times out is recorded and the rest goes on).
#   on the device:  bash scripts/gpu-check.sh      (QUICK=1: a smoke run of every part)
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-./gpu-check-out}"
BIN_DIR="${BIN_DIR:-./.gpu-bin}"
QUICK="${QUICK:-0}"
mkdir -p "$OUT"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"
begin=$(date +%s)
BUDGET="${BUDGET:-470}"   # seconds for everything (the device run's 8 minutes, less its start)
stamp() { echo "[$(( $(date +%s) - begin )) s] $*" | tee -a "$OUT/log.txt"; }
# A part's timeout: its own limit, or what is left of the budget (1 s when it is spent:
# `timeout 0` would mean none).
within() { local left=$(( BUDGET - ($(date +%s) - begin) )); [ "$left" -lt "$1" ] && echo $(( left > 5 ? left : 1 )) || echo "$1"; }

# The Vulkan loader, when the machine lacks it (the device tool's recipe).
if ! ldconfig -p 2>/dev/null | grep -q libvulkan && ls .gl/*.deb >/dev/null 2>&1; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
  stamp "unpacked the Vulkan loader from .gl/"
fi
icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
[ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ] && export VK_DRIVER_FILES="$icd"

if [ ! -x "$BIN_DIR/chemoswim" ] && [ ! -f .gpu-bin.tar.xz ] && command -v cargo >/dev/null 2>&1; then
  scripts/gpu-bundle.sh > "$OUT/build.txt" 2>&1 || { stamp "build failed"; exit 1; }
fi
if [ ! -x "$BIN_DIR/chemoswim" ] && [ -f .gpu-bin.tar.xz ]; then
  tar -xJf .gpu-bin.tar.xz
fi
BIN="$BIN_DIR/chemoswim"
for f in "$BIN" "$BIN_DIR/gpu_parity" "$BIN_DIR/gpu_plate" "$BIN_DIR/gpu_wall" "$BIN_DIR/gpu_contact" "$BIN_DIR/gpu_fluid"; do
  [ -x "$f" ] || { stamp "missing executable $f (run scripts/gpu-bundle.sh and carry .gpu-bin.tar.xz)"; exit 1; }
done

{
  date -u
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || echo "nvidia-smi: not available"
  nproc
  lscpu 2>/dev/null | grep -E "Model name|^Flags" | cut -c1-200
} > "$OUT/machine.txt"
"$BIN" adapters > "$OUT/adapters.txt" 2>&1
"$BIN" adapters --format json > "$OUT/adapters.json" 2>/dev/null
stamp "adapters: $(head -1 "$OUT/adapters.txt")"

# Parity suites: CI=true makes a missing adapter a failure; full length.
if [ "$QUICK" = 1 ]; then parity_env=""; else parity_env="CHEMOSWIM_FULL_PARITY=1"; fi
for suite in gpu_parity gpu_plate gpu_wall gpu_contact gpu_fluid; do
  env CI=true $parity_env timeout "$(within 150)" "$BIN_DIR/$suite" --test-threads 4 > "$OUT/$suite.txt" 2>&1
  stamp "$suite exit $? ($(grep -h 'test result' "$OUT/$suite.txt" | tail -1))"
done

# The bench sweep: one JSON object per row into bench.jsonl, the text table into bench.txt.
if [ "$QUICK" = 1 ]; then
  batches="1 16"; cgs2_batches="16"; env_batch=16; steps=1; repeats=1
else
  batches="1 16 256 4096 16384 65536"; cgs2_batches="4096 16384"; env_batch=4096; steps=5; repeats=5
fi
bench() { # label, timeout, args...
  local label=$1 limit; limit=$(within "$2"); shift 2
  [ "$limit" -gt 1 ] || { stamp "bench $label: skipped, out of budget"; return; }
  timeout "$limit" "$BIN" bench "$@" --format json >> "$OUT/bench.jsonl" 2>> "$OUT/bench-stderr.txt" \
    || stamp "bench $label: exit $?"
}
for swimmer in "chain --hinges 9" "ring --hinges 20"; do
  for mf in "" "--matrix-free"; do
    for b in $batches; do
      # shellcheck disable=SC2086
      bench "$swimmer $mf B=$b" 60 --backend gpu --swimmer $swimmer $mf --batch "$b" --steps "$steps" --repeats "$repeats"
    done
    # GMRES with classical Gram-Schmidt twice (fewer barriers) beside the default.
    for b in $cgs2_batches; do
      # shellcheck disable=SC2086
      bench "$swimmer $mf cgs2 B=$b" 60 --backend gpu --swimmer $swimmer $mf --orthogonalization cgs2 --batch "$b" \
        --steps "$steps" --repeats "$repeats"
    done
  done
  # The stored system in workgroup memory (refused by name where it does not fit: the ring),
  # and subgroup reductions, alone and together.
  for b in $cgs2_batches; do
    for variant in "--local-matrix" "--local-matrix --orthogonalization cgs2" "--subgroup-reductions" \
      "--local-matrix --subgroup-reductions"; do
      # shellcheck disable=SC2086
      bench "$swimmer $variant B=$b" 60 --backend gpu --swimmer $swimmer $variant \
        --batch "$b" --steps "$steps" --repeats "$repeats"
    done
  done
done
stamp "gpu bench sweep done"
for sc in skill-chain-forward vortex-chain skill-ring-forward static-source-chain-group-8 static-source-chain-group-8-apart; do
  bench "env $sc" 60 --backend gpu --scenario "configs/scenarios/$sc.toml" --batch "$env_batch" --steps "$steps" --repeats "$repeats"
done
bench "cpu baseline" 60 --backend cpu --swimmer chain --hinges 9 --batch 64 --threads "$(nproc)" --steps "$steps" --repeats "$repeats"
stamp "env and cpu benches done"

# A short GPU training run and its learning curve; then the same with the PPO update on
# burn's wgpu backend (the `burn-gpu` build) for its update time beside the CPU's.
config=configs/skills/chain-forward-gpu.toml
if [ "$QUICK" = 1 ]; then
  stop_after=1
  config="$OUT/chain-forward-gpu-quick.toml"
  sed 's/^batch = 4096/batch = 8/; s/^rollout_steps = 16 .*/rollout_steps = 4/; s/^minibatch = 8192/minibatch = 32/' \
    configs/skills/chain-forward-gpu.toml > "$config"
else
  stop_after=20
fi
timeout "$(within 120)" "$BIN" train --backend gpu --config "$config" --runs "$OUT/runs" \
  --stop-after "$stop_after" > "$OUT/train.json" 2> "$OUT/train-stderr.txt"
stamp "train exit $?"
run=$(ls -d "$OUT"/runs/chain-forward-gpu 2>/dev/null | head -1)
[ -n "$run" ] && "$BIN" plot "$run" >> "$OUT/log.txt" 2>&1
if [ -x "$BIN_DIR/chemoswim-burn-gpu" ]; then
  timeout "$(within 90)" "$BIN_DIR/chemoswim-burn-gpu" train --backend gpu --config "$config" --runs "$OUT/runs-burn-gpu" \
    --stop-after $(( stop_after / 2 > 0 ? stop_after / 2 : 1 )) > "$OUT/train-burn-gpu.json" 2> "$OUT/train-burn-gpu-stderr.txt"
  stamp "train (burn-gpu) exit $?"
fi
stamp "done"
cat "$OUT/machine.txt" "$OUT/adapters.txt"
