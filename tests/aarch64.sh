#!/usr/bin/env bash
# The aarch64 (NEON) build, checked on an x86-64 machine under qemu-user: a
# porter's check, not part of tests/all.sh (its toolchain target is not on
# every machine, and qemu takes minutes). Results: docs/PERFORMANCE.md,
# "Building for other machines".
#   1. the kernels crate's tests (every SIMD kernel against its scalar
#      reference on ragged shapes; the x86-only tiers are compiled out);
#   2. the CLI on the small golden pairs, 1 and 2 threads, exact and
#      `--precision fast` (fp32 there, with a note): the aarch64 build's
#      disparity must be the native build's, bit for bit (the exact path's
#      sums run in an order that does not depend on the vector width, and
#      NEON's fmla is fused like x86's FMA);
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
for case in min_32x32 narrow_40x101 synth_37x261 synth_61x285; do
  pair="$shared/golden/$case"
  [ -f "$pair/left.png" ] || { echo "error: $pair/left.png not found" >&2; exit 1; }
  for threads in 1 2; do
    for precision in exact fast; do
      for bin in native arm; do
        exe=$native
        [ $bin = arm ] && exe=$arm
        $exe run "$pair/left.png" "$pair/right.png" -o "$out/$bin.png" --pfm "$out/$bin.pfm" --weights "$weights" \
          --threads "$threads" --precision "$precision" 2> "$out/$bin.err"
      done
      what="$case, $threads thread(s), $precision"
      expected="$out/native.pfm"
      if [ "$precision" = fast ]; then
        # No low-precision tier on aarch64 yet: fast runs fp32 and says so.
        verdict "$(grep -q '^note: no int8 tier on this CPU: running fp32' "$out/arm.err"; echo $?)" \
          "$what: the aarch64 build says it runs fp32" "$what: the aarch64 build ran fast without its note"
        FDSCS_ISA=fp32 $native run "$pair/left.png" "$pair/right.png" -o "$out/n.png" --pfm "$out/n.pfm" \
          --weights "$weights" --threads "$threads" --precision fast 2> /dev/null
        expected="$out/n.pfm"
      fi
      verdict "$(cmp -s "$expected" "$out/arm.pfm"; echo $?)" \
        "$what: the aarch64 disparity is the native fp32 one, bit for bit" \
        "$what: the aarch64 disparity differs from the native fp32 one"
    done
  done
done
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
