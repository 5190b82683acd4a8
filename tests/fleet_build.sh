#!/usr/bin/env bash
# The binary a fleet ships, built for x86-64-v3, gives the native build's bits:
# the exact path, and `--precision fast` capped to each tier without AMX
# that this CPU runs (avx512-bf16 and the int8 tiers) (the tiers pick their kernels at run time; every float
# step sums in an order that does not depend on the vector width). Run by
# tests/all.sh after the native build; prints a cargo-style result line.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${FDSCS_SHARED:-$(pwd)/../shared}"
weights="$shared/weights/bn600k.npz"
pairs=("$shared/data/kitti2015/000000" "$shared/golden/synth_37x261")
for need in "$weights" "${pairs[@]}"; do
  if [ ! -e "$need" ]; then
    if [ "${CI:-}" = true ] || [ "${CI:-}" = 1 ]; then
      echo "error: $need missing under CI" >&2
      exit 1
    fi
    echo "SKIPPED: fleet build check: $need not found (set FDSCS_SHARED)"
    [ -n "${FDSCS_SKIP_LOG:-}" ] && echo "fleet_build.sh: $need not found" >> "$FDSCS_SKIP_LOG"
    exit 0
  fi
done
RUSTFLAGS="-C target-cpu=x86-64-v3" cargo build --release --bin fdscs --target-dir target/x86-64-v3
native=target/release/fdscs
fleet=target/x86-64-v3/release/fdscs
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
# The tiers without AMX this CPU runs, by the native binary's own choice.
tiers=()
for tier in avx512-bf16 avx512-vnni avx-vnni avx2; do
  ran="$(FDSCS_ISA=$tier "$native" bench --synthetic 64x48 --runs 1 --json --precision fast --weights "$weights" 2>/dev/null |
    sed -n 's/.*"isa":"\([^"]*\)".*/\1/p')"
  [ "$ran" = "$tier" ] && tiers+=("$tier")
done
passed=0
failed=0
for pair in "${pairs[@]}"; do
  for mode in exact "${tiers[@]}"; do
    for bin in native fleet; do
      exe=$native
      [ $bin = fleet ] && exe=$fleet
      if [ "$mode" = exact ]; then
        "$exe" run "$pair/left.png" "$pair/right.png" -o "$out/$bin.png" --pfm "$out/$bin.pfm" --weights "$weights" --threads 2
      else
        FDSCS_ISA=$mode "$exe" run "$pair/left.png" "$pair/right.png" -o "$out/$bin.png" --pfm "$out/$bin.pfm" --weights "$weights" \
          --threads 2 --precision fast
      fi
    done
    if cmp -s "$out/native.pfm" "$out/fleet.pfm"; then
      echo "ok: $(basename "$pair") $mode: the x86-64-v3 build's disparity is the native build's, bit for bit"
      passed=$((passed + 1))
    else
      echo "FAILED: $(basename "$pair") $mode: the x86-64-v3 build's disparity differs from the native build's" >&2
      failed=$((failed + 1))
    fi
  done
done
echo "test result: $([ $failed = 0 ] && echo ok || echo FAILED). $passed passed; $failed failed (fleet build)"
[ $failed = 0 ]
