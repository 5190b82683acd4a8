#!/usr/bin/env bash
# The aarch64 (NEON) build, checked on an x86-64 machine under qemu-user: a
# porter's check, not part of tests/all.sh (its toolchain target is not on
# every machine, and qemu takes minutes). Results: docs/PERFORMANCE.md,
# "Building for other machines".
#   1. the kernels crate's tests (every SIMD kernel against its scalar
#      reference on ragged shapes; the x86-only tiers are compiled out);
#   2. the CLI on the small golden pairs, 1 and 2 threads, exact and
#      `--precision fast`: the aarch64 build's disparity must be the native
#      build's, bit for bit (the sums run in an order that does not depend
#      on the vector width, NEON's fmla is fused like x86's FMA, and the
#      int8 tiers' integer sums are exact): `exact` against the native
#      exact, `fast` (the `neon-dotprod` tier on qemu's default CPU, which
#      has FEAT_DotProd) against the native int8 tier, and `fast` on a core
#      without dotprod (`-cpu cortex-a72`: fp32, with a note) against the
#      native `FDSCS_ISA=fp32`; and `fast` on one KITTI pair (375×1242);
#   3. the C library: libfdscs.so built for aarch64, examples/c/stereo.c
#      cross-compiled against it, whose PFM must be the native CLI's, byte
#      for byte.
# Needs: rustup target add aarch64-unknown-linux-gnu;
#        apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user netpbm
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${FDSCS_SHARED:-$(pwd)/../shared}"
weights="${FDSCS_WEIGHTS:-$shared/weights/bn600k.npz}"
target=aarch64-unknown-linux-gnu
for tool in aarch64-linux-gnu-gcc qemu-aarch64 pngtopnm; do
  command -v "$tool" >/dev/null || { echo "error: $tool not found (see the header of $0)" >&2; exit 1; }
done
rustup target list --installed | grep -qx "$target" ||
  { echo "error: the $target standard library is missing: rustup target add $target" >&2; exit 1; }
[ -f "$weights" ] || { echo "error: $weights not found (set FDSCS_SHARED or FDSCS_WEIGHTS)" >&2; exit 1; }

# A generic ARMv8-A core (NEON is baseline), not the host's -C target-cpu=native.
export RUSTFLAGS="-C target-cpu=generic"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
export CARGO_PROFILE_RELEASE_DEBUG=0
dir=target/aarch64

echo "== kernels: SIMD against the scalar references, under qemu-aarch64"
cargo test --release -p fdscs-kernels --target "$target" --target-dir "$dir"

echo "== the CLI: the aarch64 build's disparity against the native build's"
cargo build --release --bin fdscs --target "$target" --target-dir "$dir"
(unset RUSTFLAGS CARGO_PROFILE_RELEASE_DEBUG; cargo build --release --bin fdscs)
arm="qemu-aarch64 -L /usr/aarch64-linux-gnu $dir/$target/release/fdscs"
arm_nodot="qemu-aarch64 -cpu cortex-a72 -L /usr/aarch64-linux-gnu $dir/$target/release/fdscs"
native=target/release/fdscs
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
passed=0
failed=0
# verdict STATUS OK-TEXT FAILED-TEXT: counts and prints one check (STATUS 0 = ok).
verdict() {
  if [ "$1" = 0 ]; then
    echo "ok: $2"
    passed=$((passed + 1))
  else
    echo "FAILED: $3" >&2
    failed=$((failed + 1))
  fi
}
# run EXE PAIR THREADS PRECISION NAME [ENV…]: the disparity as $out/NAME.pfm, stderr as $out/NAME.err.
run() {
  local exe=$1 pair=$2 threads=$3 precision=$4 name=$5
  shift 5
  env "$@" $exe run "$pair/left.png" "$pair/right.png" -o "$out/$name.png" --pfm "$out/$name.pfm" \
    --weights "$weights" --threads "$threads" --precision "$precision" -v 2> "$out/$name.err"
}
for case in min_32x32 narrow_40x101 synth_37x261 synth_61x285; do
  pair="$shared/golden/$case"
  [ -f "$pair/left.png" ] || { echo "error: $pair/left.png not found" >&2; exit 1; }
  for threads in 1 2; do
    what="$case, $threads thread(s)"
    run "$native" "$pair" "$threads" exact native
    run "$arm" "$pair" "$threads" exact arm
    verdict "$(cmp -s "$out/native.pfm" "$out/arm.pfm"; echo $?)" \
      "$what, exact: the aarch64 disparity is the native one, bit for bit" \
      "$what, exact: the aarch64 disparity differs from the native one"
    # fast: the int8 tier on both sides (the native build's best int8 tier: they all give the same bits).
    run "$native" "$pair" "$threads" fast native
    run "$arm" "$pair" "$threads" fast arm
    tier=$(sed -n 's/^note: running the \([a-z0-9-]*\) tier.*/\1/p' "$out/native.err")
    verdict "$(grep -q '^note: running the neon-dotprod tier (fast precision)' "$out/arm.err"; echo $?)" \
      "$what, fast: the aarch64 build runs neon-dotprod" "$what, fast: the aarch64 build ran another tier"
    case "$tier" in
      avx512-vnni | avx-vnni | avx2) ok=0 ;;
      *) ok=1 ;;
    esac
    verdict "$ok" "$what, fast: the native build runs an int8 tier ($tier)" \
      "$what, fast: the native build ran $tier, not an int8 tier"
    verdict "$(cmp -s "$out/native.pfm" "$out/arm.pfm"; echo $?)" \
      "$what, fast: the neon-dotprod disparity is the native $tier one, bit for bit" \
      "$what, fast: the neon-dotprod disparity differs from the native $tier one"
    # fast on an ARMv8.0 core without dotprod: fp32, and a note saying so.
    run "$native" "$pair" "$threads" fast native FDSCS_ISA=fp32
    run "$arm_nodot" "$pair" "$threads" fast arm
    verdict "$(grep -q '^note: no int8 tier on this CPU: running fp32' "$out/arm.err"; echo $?)" \
      "$what, fast without dotprod: the aarch64 build says it runs fp32" \
      "$what, fast without dotprod: the aarch64 build ran without its note"
    verdict "$(cmp -s "$out/native.pfm" "$out/arm.pfm"; echo $?)" \
      "$what, fast without dotprod: the aarch64 disparity is the native fp32 one, bit for bit" \
      "$what, fast without dotprod: the aarch64 disparity differs from the native fp32 one"
  done
done
# One KITTI-sized pair (375×1242: pixels past d = 127, many bands and chunks), fast only (qemu takes minutes).
kitti="$shared/data/kitti2015/000000"
if [ -f "$kitti/left.png" ]; then
  run "$native" "$kitti" 2 fast native
  run "$arm" "$kitti" 2 fast arm
  verdict "$(cmp -s "$out/native.pfm" "$out/arm.pfm"; echo $?)" \
    "KITTI 000000, 2 threads, fast: the neon-dotprod disparity is the native int8 tier's, bit for bit" \
    "KITTI 000000, 2 threads, fast: the neon-dotprod disparity differs from the native int8 tier's"
else
  verdict 1 "" "$kitti/left.png not found"
fi
echo "== the C library: examples/c/stereo.c on the aarch64 libfdscs.so"
cargo build --release -p fdscs-capi --target "$target" --target-dir "$dir"
aarch64-linux-gnu-gcc -O2 -Wall -Werror examples/c/stereo.c -Iinclude -L"$dir/$target/release" -lfdscs -o "$out/stereo"
for case in narrow_40x101 synth_61x285; do
  pair="$shared/golden/$case"
  pngtopnm "$pair/left.png" > "$out/l.ppm"
  pngtopnm "$pair/right.png" > "$out/r.ppm"
  FDSCS_WEIGHTS="$weights" qemu-aarch64 -L /usr/aarch64-linux-gnu -E LD_LIBRARY_PATH="$dir/$target/release" \
    "$out/stereo" "$out/l.ppm" "$out/r.ppm" "$out/c.pfm" --threads 2
  $native run "$pair/left.png" "$pair/right.png" -o "$out/n.png" --pfm "$out/n.pfm" --weights "$weights" --threads 2
  verdict "$(cmp -s "$out/n.pfm" "$out/c.pfm"; echo $?)" \
    "$case: the C example on the aarch64 library writes the native CLI's PFM, byte for byte" \
    "$case: the C example on the aarch64 library writes another PFM than the native CLI"
done
echo "test result: $([ $failed = 0 ] && echo ok || echo FAILED). $passed passed; $failed failed (aarch64 build)"
[ $failed = 0 ]
