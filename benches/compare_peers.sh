#!/usr/bin/env bash
# Side-by-side timing of fdscs against the peers of ../shared/peers/peers.py
# (ONNX Runtime running the same network, numpy's cost volume, OpenCV SGBM), alternating rounds on
# the same pair with the same thread count, so that machine noise hits both.
#
#   python3 -m venv .venv-peers && .venv-peers/bin/pip install -r ../shared/peers/requirements.txt
#   PEERS_PYTHON=.venv-peers/bin/python [PRECISION=fast] benches/compare_peers.sh [PAIR_DIR] [ROUNDS]
#
# PRECISION (exact | fast, default exact) is passed to `fdscs bench --precision`.
# FDSCS_BIN times another build (e.g. an x86-64-v3 one) instead of building target/release;
# FDSCS_ISA caps its tier as usual.
# Prints each round and the ratio of the medians of the per-round medians.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${FDSCS_SHARED:-../shared}"
pair="${1:-$shared/data/kitti2015/000000}"
rounds="${2:-3}"
threads="${THREADS:-2}"
precision="${PRECISION:-exact}"
py="${PEERS_PYTHON:-python3}"
weights="${FDSCS_WEIGHTS:-$shared/weights/bn600k.npz}"
bin="${FDSCS_BIN:-./target/release/fdscs}"
if [ -z "${FDSCS_BIN:-}" ]; then cargo build --release --quiet; fi
out=$(mktemp -d)
for r in $(seq "$rounds"); do
  "$bin" bench "$pair/left.png" "$pair/right.png" --runs 10 --threads "$threads" --weights "$weights" --precision "$precision" --json > "$out/fdscs_$r.json"
  "$py" "$shared/peers/peers.py" --left "$pair/left.png" --right "$pair/right.png" --threads "$threads" --runs 10 \
    --only ort-network numpy-cost sgbm-3way --json "$out/peers_$r.json" > /dev/null
done
python3 - "$out" "$rounds" <<'PY'
import json, statistics, sys
d, rounds = sys.argv[1], int(sys.argv[2])
rows = []
isa = "?"
for r in range(1, rounds + 1):
    f = json.load(open(f"{d}/fdscs_{r}.json"))
    isa = f.get("isa", "?")
    p = json.load(open(f"{d}/peers_{r}.json"))
    stages = {l["name"]: l["ms"] for l in f["layers"]}
    pre = sum(stages.get(n, 0) for n in ("half_res_yuv", "census", "upsample"))
    rows.append((f["median_ms"], f["median_ms"] - pre, p["ort-network_ms"], p["sgbm-3way_ms"], f["peak_rss_mb"],
                 p["numpy-cost_ms"]))
    print(f"round {r}: fdscs frame {rows[-1][0]:.1f} ms (network+cost {rows[-1][1]:.1f}), "
          f"ORT network {rows[-1][2]:.1f} ms, numpy cost volume {rows[-1][5]:.1f} ms, SGBM 3-way {rows[-1][3]:.1f} ms, "
          f"fdscs peak RSS {rows[-1][4]:.1f} MB")
med = [statistics.median(c) for c in zip(*rows)]
# ORT + numpy per round (the Python user's whole pipeline), then its median.
ort_numpy = statistics.median(r[2] + r[5] for r in rows)
print(f"median: fdscs frame {med[0]:.1f} ms, network+cost {med[1]:.1f} ms; ORT network {med[2]:.1f} ms; "
      f"numpy cost volume {med[5]:.1f} ms; SGBM {med[3]:.1f} ms")
print(f"ratio ORT network / fdscs network+cost: {med[2] / med[1]:.2f}x; ORT network / fdscs whole frame: {med[2] / med[0]:.2f}x")
print(f"ratio (ORT network + numpy cost volume) / fdscs whole frame: {ort_numpy / med[0]:.2f}x")
print(f"ratio SGBM 3-way / fdscs whole frame: {med[3] / med[0]:.2f}x "
      f"(rounds {min(r[3] / r[0] for r in rows):.2f}-{max(r[3] / r[0] for r in rows):.2f}x; tier {isa})")
PY
