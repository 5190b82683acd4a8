"""benches/int8_3x3_rounding.py, the int8 3×3 accuracy study's weight rounder
(docs/perf-log.md, "Session 27"): what `--mode rtn` writes, and its refusals
of bad input (one `error:` line, nothing written, the input file intact).
`--mode gptq` needs the `onnx` package, which this venv does not install;
its input checks run before it is imported, so they are tested here too.

Needs the weights of ../shared (or $FDSCS_SHARED); outside CI a missing file
is a visible skip, under CI=true a failure.
"""

import hashlib
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

REPO = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benches" / "int8_3x3_rounding.py"
SHARED = pathlib.Path(os.environ.get("FDSCS_SHARED", REPO.parent / "shared"))
IN_CI = os.environ.get("CI") in ("true", "1")


@pytest.fixture(scope="module")
def weights():
    path = pathlib.Path(os.environ.get("FDSCS_WEIGHTS", SHARED / "weights" / "bn600k.npz"))
    if not path.exists():
        if IN_CI:
            pytest.fail(f"required test file missing under CI: {path}")
        pytest.skip(f"{path} not found (set FDSCS_SHARED)")
    return path


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True)


def refused(result, says):
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error:") and says in lines[0], result.stderr


def test_rtn_rounds_each_output_to_its_own_int8_grid(weights, tmp_path):
    out = tmp_path / "rtn.npz"
    result = run(out, "--weights", weights, "--mode", "rtn")
    assert result.returncode == 0, result.stderr
    before, after = np.load(weights), np.load(out)
    assert sorted(before.files) == sorted(after.files)
    rounded = [name[:-2] for name in before.files if name.endswith("_w") and before[name].shape[:2] == (3, 3)]
    rounded.remove("u1u5_5")  # LOWPREC's outlier layer: the study keeps it fp32
    assert len(rounded) == 20
    for name in before.files:
        if name[:-2] not in rounded or not name.endswith("_w"):
            assert np.array_equal(before[name], after[name]), f"{name} changed"
            continue
        w = before[name].reshape(-1, before[name].shape[3]).astype(np.float64)
        q = after[name].reshape(w.shape).astype(np.float64)
        step = np.abs(w).max(0) / 127
        levels = q / step
        assert np.abs(levels - np.round(levels)).max() < 1e-3, f"{name}: off its grid"
        assert np.abs(levels).max() <= 127 + 1e-3, f"{name}: past ±127 steps"
        assert (np.abs(q - w) <= step / 2 * (1 + 1e-5) + 1e-7).all(), f"{name}: not the nearest step"


def test_writing_over_the_input_weights_is_refused(weights, tmp_path):
    copy = tmp_path / "weights.npz"
    shutil.copy(weights, copy)
    digest = hashlib.sha256(copy.read_bytes()).hexdigest()
    for out in (copy, tmp_path / "weights"):  # np.savez would add ".npz" to the second
        refused(run(out, "--weights", copy, "--mode", "rtn"), "is the input weights file")
        assert hashlib.sha256(copy.read_bytes()).hexdigest() == digest


def test_bad_arguments_are_one_error_line_and_write_nothing(weights, tmp_path):
    out = tmp_path / "out.npz"
    small = tmp_path / "small"
    small.mkdir()
    for side in ("left.png", "right.png"):
        Image.fromarray(np.zeros((200, 400, 3), np.uint8)).save(small / side)
    cases = [
        (["--weights", weights, "--mode", "rtn", "--layers", "cenc,nope"], "nope not a 3×3 layer"),
        (["--weights", weights, "--mode", "gptq"], "needs --calibrate pairs"),
        (["--weights", weights, "--calibrate", tmp_path / "absent"], "no left.png"),
        (["--weights", weights, "--calibrate", small], "1242x375 pairs only"),
        (["--weights", tmp_path / "absent.npz", "--mode", "rtn"], "no such weights file"),
    ]
    for args, says in cases:
        refused(run(out, *args), says)
        assert not out.exists()
