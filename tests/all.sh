#!/usr/bin/env bash
# The whole test suite, one command: the Rust workspace (engine, kernels, and
# the C library driven from C), the embedder's dependency check, the Python
# package in a fresh virtual environment, then the Rust suite again with the
# GPU backend. Golden data, weights and pairs come from ../shared or
# $FDSCS_SHARED. Exits non-zero at the first failure.
set -euo pipefail
cd "$(dirname "$0")/.."
export FDSCS_SHARED="${FDSCS_SHARED:-$(pwd)/../shared}"

step() { printf '\n== %s\n' "$*"; }

# Every skipped check is logged here by the tests (tests/common/skips.rs) and
# listed at the end, pass or fail: cargo hides what passing tests print.
export FDSCS_SKIP_LOG="$(pwd)/target/test-skips.log"
mkdir -p target && : > "$FDSCS_SKIP_LOG"
# Every runner's output is also kept here, for the closing count.
RESULTS="$(pwd)/target/test-results.log"
: > "$RESULTS"
summary() {
  if [ -s "$FDSCS_SKIP_LOG" ]; then
    printf '\n== skipped checks (%s):\n' "$(wc -l < "$FDSCS_SKIP_LOG")"
    sort "$FDSCS_SKIP_LOG" | uniq -c | sed 's/^ *\([0-9]*\) /  [x\1] /'
  else
    printf '\n== no check was skipped\n'
  fi
  # One closing line over every runner: cargo's "test result:" lines and pytest's summary.
  python3 - "$RESULTS" "$FDSCS_SKIP_LOG" <<'PY'
import re, sys
text = open(sys.argv[1], errors="replace").read()
passed = failed = 0
for m in re.finditer(r"test result: \w+\. (\d+) passed; (\d+) failed", text):
    passed, failed = passed + int(m[1]), failed + int(m[2])
for line in text.splitlines():
    if re.match(r"^=*\s*\d+ (passed|failed)", line.strip("= ")) or re.search(r"\d+ passed in [\d.]+s", line):
        passed += sum(int(n) for n in re.findall(r"(\d+) passed", line))
        failed += sum(int(n) for n in re.findall(r"(\d+) failed", line))
skipped = len({l.split(": ", 1)[0] for l in open(sys.argv[2]) if l.strip()})
print(f"\ntotal: {passed} passed, {failed} failed, {skipped} skipped")
PY
}
trap summary EXIT

step "build: the CLI, libfdscs.so and libfdscs.a (target/release)"
cargo build --release --workspace

step "Rust and C tests (default build)"
cargo test --release --workspace 2>&1 | tee -a "$RESULTS"

if [ "$(uname -m)" = x86_64 ]; then
  # The binary a fleet ships: built for x86-64-v3, it still picks each tier
  # at run time (AVX2, AVX-VNNI, AVX512-VNNI, AVX512-BF16), bit for bit the reference.
  step "kernels built for x86-64-v3: the fp32, int8 and bf16 tier kernels"
  RUSTFLAGS="-C target-cpu=x86-64-v3" cargo test --release -p fdscs-kernels --target-dir target/x86-64-v3 \
    --test int8_vs_reference --test simd_vs_reference --test bf16_vs_reference 2>&1 | tee -a "$RESULTS"
  step "the x86-64-v3 binary gives the native build's bits (exact, and each tier without AMX)"
  tests/fleet_build.sh 2>&1 | tee -a "$RESULTS"
fi

step "what an embedder links: no network or terminal code"
for package in fdscs fdscs-capi; do
  flags=(-p "$package" -e normal)
  [ "$package" = fdscs ] && flags+=(--no-default-features)
  if cargo tree "${flags[@]}" | grep -E '\b(ureq|rustls|aws-lc-rs|indicatif)\b'; then
    echo "error: cargo tree ${flags[*]} pulls in the crates above" >&2
    exit 1
  fi
done
cargo tree --manifest-path python/Cargo.toml -e normal | grep -E '\b(ureq|rustls|aws-lc-rs|indicatif)\b' && {
  echo "error: the Python package pulls in the crates above" >&2
  exit 1
}
echo "ok: no ureq, rustls, aws-lc-rs or indicatif"

step "Python package: pip install ./python in a fresh venv, then pytest"
venv=target/test-venv
python3 -m venv --clear "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check numpy pytest pillow
# The engine's compiled dependencies are shared with the Rust build above.
CARGO_TARGET_DIR="$(pwd)/target" "$venv/bin/pip" install --quiet --disable-pip-version-check ./python
FDSCS_BIN="$(pwd)/target/release/fdscs" "$venv/bin/python" -m pytest -q -p no:cacheprovider python/tests 2>&1 |
  tee -a "$RESULTS"

step "Rust tests with the GPU backend (feature wgpu)"
cargo test --release --workspace --features wgpu 2>&1 | tee -a "$RESULTS"
