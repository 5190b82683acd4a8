#!/usr/bin/env python3
"""Rounds the 3×3 layers' weights to int8 (one step an output channel) for an
accuracy study of an int8 3×3 tier, and writes them, dequantised, as a
weights file that `fdscs eval --weights` / `fdscs run --weights` read.

    .venv-peers/bin/pip install onnx
    .venv-peers/bin/python benches/int8_3x3_rounding.py OUT.npz --mode gptq --act-order \
        --calibrate /tmp/demo ../shared/golden/synth_375x1242

(`/tmp/demo` from `fdscs demo --out /tmp/demo`: the project's own synthetic
scene at 1242×375.) OUT.npz is derived from the authors' weights: keep it
outside the repository. Every 3×3 layer but `u1u5_5` is rounded (or those
named by --layers).

Modes: `rtn` rounds each weight to the nearest step; `gptq` rounds them one
input tap at a time and spreads each rounding error over the taps not yet
rounded, weighted by the second moments H = E[x xᵀ] of the layer's 3×3 input
patches (Frantar et al., "GPTQ", 2022), measured on the calibration pairs by
ONNX Runtime running ../shared/peers' export of the network (375×1242 pairs
only). `--act-order` rounds the taps of largest E[x²] first.
docs/perf-log.md, "Session 27", has what it measured.
"""
import argparse
import os
import sys

import numpy as np

SHARED = os.environ.get("FDSCS_SHARED", os.path.join(os.path.dirname(__file__), "..", "..", "shared"))
LAYERS = ["cenc", "cenc1", "cenc2", "u1u1_5", "u2_5", "u1u1_4", "u2_4", "u1u1_3", "u2_3", "u1u1_2", "u2_2",
          "u1u1_1", "u2_1", "u4_2", "u1u5_2", "u4_3", "u1u5_3", "u4_4", "u1u5_4", "u4_5"]


def patch_moments(pairs):
    """H[layer] = mean over pixels of x xᵀ, x the 3×3 patch (ky, kx, channel) of the layer's zero-padded input."""
    import onnx
    import onnxruntime as ort
    from PIL import Image
    sys.path.insert(0, os.path.join(SHARED, "peers"))
    import peers
    model = onnx.load(os.path.join(SHARED, "peers", "fdscs_half_188x621.onnx"))
    inputs = {}
    weights = {i.name: i for i in model.graph.initializer}
    for node in model.graph.node:
        if node.op_type == "Conv" and list(weights[node.input[1]].dims)[2] == 3:
            inputs[node.name.split("/")[1]] = node.input[0]
    for name in set(inputs.values()):
        model.graph.output.append(onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, None))
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    moments = {}
    for pair in pairs:
        left = np.array(Image.open(os.path.join(pair, "left.png")).convert("RGB"))
        right = np.array(Image.open(os.path.join(pair, "right.png")).convert("RGB"))
        cv, lrl = peers.cost_volume(left, right)
        feed = {"cv": np.ascontiguousarray(cv.transpose(2, 0, 1)[None]),
                "lrl": np.ascontiguousarray(lrl.transpose(2, 0, 1)[None])}
        tensors = dict(zip(names, session.run(None, feed)))
        for layer, tensor in inputs.items():
            x = tensors[tensor][0]
            c, h, w = x.shape
            padded = np.pad(x, ((0, 0), (1, 1), (1, 1)))
            cols = np.stack([padded[:, ky:ky + h, kx:kx + w] for ky in range(3) for kx in range(3)])
            cols = cols.reshape(9 * c, h * w).astype(np.float64)
            moments[layer] = moments.get(layer, 0) + cols @ cols.T / cols.shape[1]
    return moments


def gptq(w, h, step, act_order, damp=0.01):
    """w: (taps, outputs) fp64; each output column on its own step."""
    n = w.shape[0]
    w, h = w.copy(), h.copy()
    dead = np.diag(h) == 0  # taps never active in calibration: rounded to nearest, no error spread
    h[dead, dead] = 1
    order = np.argsort(-np.diag(h), kind="stable") if act_order else np.arange(n)
    w, h = w[order], h[order][:, order]
    h += damp * np.mean(np.diag(h)) * np.eye(n)
    u = np.linalg.cholesky(np.linalg.inv(h)).T  # upper Cholesky factor of H⁻¹
    q = np.zeros_like(w)
    for i in range(n):
        q[i] = np.clip(np.round(w[i] / step), -127, 127) * step
        w[i + 1:] -= np.outer(u[i, i + 1:], (w[i] - q[i]) / u[i, i])
    return q[np.argsort(order)]


def fail(message):
    """Bad input: one `error:` line on stderr, exit status 1, nothing written."""
    sys.exit(f"error: {message}")


def check_pairs(pairs):
    """Each calibration pair: a folder with left.png and right.png at 375×1242 (the export's size)."""
    from PIL import Image
    for pair in pairs:
        for side in ("left.png", "right.png"):
            path = os.path.join(pair, side)
            if not os.path.isfile(path):
                fail(f"{pair}: no {side} (a calibration pair is a folder with left.png and right.png)")
            with Image.open(path) as image:
                if image.size != (1242, 375):
                    fail(f"{path}: {image.size[0]}x{image.size[1]}; the ONNX export takes 1242x375 pairs only")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--weights", default=os.path.join(SHARED, "weights", "bn600k.npz"))
    ap.add_argument("--mode", choices=["rtn", "gptq"], default="gptq")
    ap.add_argument("--act-order", action="store_true")
    ap.add_argument("--calibrate", nargs="*", default=[], help="375×1242 pair folders (left.png, right.png)")
    ap.add_argument("--layers", default=",".join(LAYERS))
    a = ap.parse_args()
    if a.mode == "gptq" and not a.calibrate:
        fail("--mode gptq needs --calibrate pairs")
    out = a.out if a.out.endswith(".npz") else a.out + ".npz"  # what np.savez writes
    if not os.path.isfile(a.weights):
        fail(f"{a.weights}: no such weights file")
    if os.path.exists(out) and os.path.samefile(out, a.weights):
        fail(f"{out} is the input weights file; write the rounded weights elsewhere")
    layers = a.layers.split(",")
    unknown = [layer for layer in layers if layer not in LAYERS + ["u1u5_5"]]
    if unknown:
        fail(f"--layers: {', '.join(unknown)} not a 3×3 layer ({', '.join(LAYERS)}, u1u5_5)")
    check_pairs(a.calibrate)
    weights = dict(np.load(a.weights))
    missing = [layer + "_w" for layer in layers if layer + "_w" not in weights]
    if missing:
        fail(f"{a.weights}: no {', '.join(missing)}")
    moments = patch_moments(a.calibrate) if a.mode == "gptq" else {}
    for layer in layers:
        w = weights[layer + "_w"]  # HWIO: rows (ky, kx, ci) match the patches
        flat = w.reshape(-1, w.shape[3]).astype(np.float64)
        step = np.abs(flat).max(0) / 127
        step[step == 0] = 1
        if a.mode == "rtn":
            q = np.clip(np.round(flat / step), -127, 127) * step
        else:
            q = gptq(flat, moments[layer], step, a.act_order)
        weights[layer + "_w"] = q.reshape(w.shape).astype(np.float32)
    np.savez(out, **weights)


if __name__ == "__main__":
    main()
