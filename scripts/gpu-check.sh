#!/usr/bin/env bash
# GPU check for chemoswim on a machine with a real GPU (e.g. an NVIDIA H100): runs the GPU
# parity tests and the bench sweep, writes the results under OUT (default ./gpu-check-out).
#
# With cargo on the machine it builds in release first; without (a bare device machine) it
# runs binaries built elsewhere and carried in BIN_DIR (default ./.gpu-bin), made with
#   cargo build --release && cargo test --release --no-run
#   mkdir -p .gpu-bin && cp target/release/chemoswim .gpu-bin/ &&
#   cp $(ls -t target/release/deps/gpu_parity-* | grep -v '\.d$' | head -1) .gpu-bin/gpu_parity
# Budget: well under 8 minutes (parity ~1 min, sweep ~3 min on an H100).
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-./gpu-check-out}"
BIN_DIR="${BIN_DIR:-./.gpu-bin}"
mkdir -p "$OUT"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"

if command -v cargo >/dev/null 2>&1; then
  cargo build --release 2>&1 | tail -2
  cargo test --release --no-run 2>&1 | tail -2
  BIN=target/release/chemoswim
  PARITY=$(ls -t target/release/deps/gpu_parity-* | grep -v '\.d$' | head -1)
else
  BIN="$BIN_DIR/chemoswim"
  PARITY="$BIN_DIR/gpu_parity"
fi
for f in "$BIN" "$PARITY"; do
  [ -x "$f" ] || { echo "missing executable $f" | tee "$OUT/error.txt"; exit 1; }
done

{
  date -u
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || echo "nvidia-smi: not available"
} > "$OUT/machine.txt"

# Parity tests must see the real adapter: CI=true makes a missing adapter a failure.
CI=true timeout 300 "$PARITY" --test-threads 1 --nocapture > "$OUT/parity.txt" 2>&1
echo "parity exit code $?" >> "$OUT/parity.txt"

{
  timeout 150 "$BIN" bench --backend gpu --swimmer chain --hinges 9 --sweep --steps 5 --repeats 5
  timeout 150 "$BIN" bench --backend gpu --matrix-free --swimmer chain --hinges 9 --sweep --steps 5 --repeats 5 | tail -n +2
  timeout 60 "$BIN" bench --backend gpu --swimmer ring --hinges 20 --batch 4096 --steps 5 --repeats 5 | tail -1
  # Environment steps (sensors, rewards, info on top of the simulator).
  timeout 60 "$BIN" bench --backend gpu --scenario configs/scenarios/skill-chain-forward.toml --batch 4096 --steps 5 --repeats 3 | tail -1
  timeout 60 "$BIN" bench --backend gpu --scenario configs/scenarios/vortex-chain.toml --batch 4096 --steps 5 --repeats 3 | tail -1
  timeout 60 "$BIN" bench --backend cpu --swimmer chain --hinges 9 --batch 64 --threads "$(nproc)" --steps 5 --repeats 5 | tail -1
} > "$OUT/bench.txt" 2>&1
cat "$OUT/machine.txt" "$OUT/bench.txt"
tail -3 "$OUT/parity.txt"
