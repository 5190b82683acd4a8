#!/usr/bin/env bash
# What the C and Python interfaces add to a frame: alternating rounds of
# `fdscs bench` (Rust, in process), examples/c/stereo.c --runs, and a Python
# loop over fdscs.Engine.infer, same pair, same threads, so machine noise hits
# all three. Prints each round's medians and the ratios of the medians.
#
#   PY=target/test-venv/bin/python benches/embedding_overhead.sh [PAIR_DIR] [ROUNDS] [RUNS]
#
# Needs `cargo build --release --workspace` and the Python package installed in
# $PY's environment (tests/all.sh leaves one in target/test-venv) with pillow.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${FDSCS_SHARED:-../shared}"
pair="${1:-$shared/data/kitti2015/000000}"
rounds="${2:-3}"
runs="${3:-10}"
threads="${THREADS:-2}"
py="${PY:-target/test-venv/bin/python}"
export FDSCS_WEIGHTS="${FDSCS_WEIGHTS:-$shared/weights/bn600k.npz}"
out=$(mktemp -d)
cc -O2 -Wall -Werror examples/c/stereo.c -Iinclude -Ltarget/release -lfdscs -o "$out/stereo"
"$py" - "$pair" "$out" <<'PY'
import sys, numpy as np
from PIL import Image
pair, out = sys.argv[1:]
for side in ("left", "right"):
    img = np.asarray(Image.open(f"{pair}/{side}.png").convert("RGB"))
    with open(f"{out}/{side}.ppm", "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (img.shape[1], img.shape[0]) + img.tobytes())
PY
for r in $(seq "$rounds"); do
  rust=$(./target/release/fdscs bench "$pair/left.png" "$pair/right.png" --runs "$runs" --threads "$threads" --json |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["median_ms"])')
  c=$(LD_LIBRARY_PATH=target/release "$out/stereo" "$out/left.ppm" "$out/right.ppm" "$out/o.pfm" --threads "$threads" --runs "$runs" 2>&1 |
    sed -n 's/.*median \([0-9.]*\) ms.*/\1/p')
  python=$("$py" - "$pair" "$threads" "$runs" <<'PY'
import statistics, sys, time, numpy as np, fdscs
from PIL import Image
pair, threads, runs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
l, r = (np.asarray(Image.open(f"{pair}/{s}.png").convert("RGB")) for s in ("left", "right"))
eng = fdscs.Engine(threads=threads)
for _ in range(2):
    eng.infer(l, r)
times = []
for _ in range(runs):
    t = time.perf_counter(); eng.infer(l, r); times.append((time.perf_counter() - t) * 1e3)
print(f"{statistics.median(times):.3f}")
PY
)
  echo "round $r: rust $rust ms, c $c ms, python $python ms"
  echo "$rust $c $python" >> "$out/rounds"
done
python3 - "$out/rounds" <<'PY'
import statistics, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
rust, c, py = (statistics.median(col) for col in zip(*rows))
print(f"medians of round medians: rust {rust:.1f} ms, C {c:.1f} ms ({c / rust:.3f}x), Python {py:.1f} ms ({py / rust:.3f}x)")
for i, (a, b, p) in enumerate(rows, 1):
    print(f"  round {i}: C/rust {b / a:.3f}, Python/rust {p / a:.3f}")
PY
rm -rf "$out"
