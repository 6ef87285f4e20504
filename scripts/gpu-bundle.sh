#!/usr/bin/env bash
# Prepares, on the development machine, what scripts/gpu-check.sh needs on a bare device
# machine (no Rust toolchain, no network): the release binaries (the CLI, the CLI built with
# the `burn-gpu` feature, whose PPO updates run on burn's wgpu backend, and the GPU parity
# suites), stripped and packed into .gpu-bin.tar.xz, and the Vulkan loader's Debian packages
# in .gl/. Both are ignored by git; carry them with the run (".gpu-bin.tar.xz", ".gl").
#   scripts/gpu-bundle.sh            # then, on the device: bash scripts/gpu-check.sh
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
cargo build --release
cargo test --release --no-run --test gpu_parity --test gpu_plate --test gpu_wall --test gpu_contact --test gpu_fluid 2>&1 | tail -4
# Its own target folder, so that the main build is not redone.
CARGO_TARGET_DIR="$target-burn-gpu" cargo build --release --features burn-gpu
rm -rf .gpu-bin && mkdir -p .gpu-bin
cp "$target/release/chemoswim" .gpu-bin/
cp "$target-burn-gpu/release/chemoswim" .gpu-bin/chemoswim-burn-gpu
for suite in gpu_parity gpu_plate gpu_wall gpu_contact gpu_fluid; do
  # The newest build of each suite (cargo keeps older hashes beside it).
  cp "$(ls -t "$target"/release/deps/"$suite"-* | grep -v '\.d$' | head -1)" ".gpu-bin/$suite"
done
strip .gpu-bin/*
tar -cJf .gpu-bin.tar.xz .gpu-bin
ls -la .gpu-bin.tar.xz

# The Vulkan loader (the device has the NVIDIA driver, not always the loader).
if [ ! -d .gl ] || ! ls .gl/*.deb >/dev/null 2>&1; then
  mkdir -p .gl /tmp/amd64/partial
  o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
  # shellcheck disable=SC2086
  apt-get $o update -qq
  # shellcheck disable=SC2086
  (cd .gl && apt-get $o download libvulkan1)
fi
du -sh .gpu-bin.tar.xz .gl
