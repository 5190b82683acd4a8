"""The Python package against the engine: bit identity with `fdscs run` on the
shared pairs, every exception, odd strides, two engines in two threads.

Needs the weights and pairs of ../shared (or $FDSCS_SHARED) and the `fdscs`
binary ($FDSCS_BIN, else target/release/fdscs); outside CI a missing file is
a visible skip, under CI=true a failure.
"""

import os
import pathlib
import subprocess
import tempfile
import threading
import time

import numpy as np
import pytest
from PIL import Image

import fdscs

REPO = pathlib.Path(__file__).resolve().parents[2]
SHARED = pathlib.Path(os.environ.get("FDSCS_SHARED", REPO.parent / "shared"))
IN_CI = os.environ.get("CI") in ("true", "1")
PAIRS = [
    "kitti2015/000000",
    "kitti2012/000000",
    "middlebury2001/tsukuba",
    "middlebury2003/cones",
    "middlebury2014/Adirondack-2bt",
    "middlebury2014/Motorcycle-skimage",
]


def require(path):
    path = pathlib.Path(path)
    if not path.exists():
        if IN_CI:
            pytest.fail(f"required test file missing under CI: {path}")
        pytest.skip(f"{path} not found (set FDSCS_SHARED)")
    return path


@pytest.fixture(scope="module")
def weights():
    return require(os.environ.get("FDSCS_WEIGHTS", SHARED / "weights" / "bn600k.npz"))


@pytest.fixture(scope="module")
def cli():
    return require(os.environ.get("FDSCS_BIN", REPO / "target" / "release" / "fdscs"))


@pytest.fixture(scope="module")
def engine(weights):
    return fdscs.Engine(weights=weights, threads=2)


def load(path):
    return np.asarray(Image.open(require(path)).convert("RGB"))


def pair(name):
    case = SHARED / "data" / name
    return load(case / "left.png"), load(case / "right.png")


def read_pfm(path):
    data = pathlib.Path(path).read_bytes()
    head, rest = data.split(b"\n", 1)
    size, rest = rest.split(b"\n", 1)
    scale, rest = rest.split(b"\n", 1)
    assert head == b"Pf" and float(scale) < 0
    w, h = map(int, size.split())
    return np.frombuffer(rest, dtype="<f4").reshape(h, w)[::-1]


def run_cli(cli, weights, name, *extra):
    case = SHARED / "data" / name
    with tempfile.TemporaryDirectory() as tmp:
        pfm = pathlib.Path(tmp) / "d.pfm"
        cmd = [cli, "run", case / "left.png", case / "right.png", "-o", pathlib.Path(tmp) / "d.png"]
        cmd += ["--pfm", pfm, "--weights", weights, "--threads", "2", *extra]
        done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return read_pfm(pfm).copy(), {p.name: p.read_bytes() for p in pathlib.Path(tmp).iterdir()}


@pytest.mark.parametrize("name", PAIRS)
def test_disparity_is_the_cli_s_bit_for_bit(engine, cli, weights, name):
    left, right = pair(name)
    disp = engine.infer(left, right)
    assert disp.dtype == np.float32 and disp.shape == left.shape[:2]
    ref, _ = run_cli(cli, weights, name)
    assert np.array_equal(disp.view(np.uint32), ref.view(np.uint32)), f"{name}: differs from fdscs run"


def test_fast_precision_is_the_cli_s_bit_for_bit(weights, cli):
    eng = fdscs.Engine(weights=weights, threads=2, precision="fast")
    assert eng.precision in ("fast", "exact")
    assert (eng.notice is None) == (eng.precision == "fast")
    assert eng.tier in ("fp32", "neon-dotprod", "avx2", "avx-vnni", "avx512-vnni", "avx512-bf16", "amx")
    assert (eng.tier == "fp32") == (eng.precision == "exact")
    left, right = pair("kitti2015/000000")
    ref, _ = run_cli(cli, weights, "kitti2015/000000", "--precision", "fast")
    assert np.array_equal(eng.infer(left, right).view(np.uint32), ref.view(np.uint32))


def test_fdscs_isa_caps_the_tier(weights, monkeypatch):
    monkeypatch.setenv("FDSCS_ISA", "fp32")
    eng = fdscs.Engine(weights=weights, threads=1, precision="fast")
    assert (eng.precision, eng.tier) == ("exact", "fp32")
    assert "FDSCS_ISA" in eng.notice
    monkeypatch.setenv("FDSCS_ISA", "avx9")
    with pytest.raises(ValueError, match="FDSCS_ISA"):
        fdscs.Engine(weights=weights, threads=1, precision="fast")


def test_odd_strides_give_the_contiguous_result(engine):
    left, right = pair("middlebury2001/tsukuba")
    want = engine.infer(left, right)
    h, w, _ = left.shape
    padded = np.zeros((h, w + 5, 4), np.uint8)  # row and pixel strides that are not 3·w and 3
    padded[:, :w, :3] = left
    flipped = np.ascontiguousarray(right[::-1])[::-1]  # negative row stride
    cases = [
        (padded[:, :w, :3], right),
        (np.asfortranarray(left), np.asfortranarray(right)),
        (left, flipped),
        (left[:, :, [0, 1, 2]], right.copy(order="F")),
    ]
    for l, r in cases:
        assert not (l.flags.c_contiguous and r.flags.c_contiguous)
        got = engine.infer(l, r)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_out_is_written_in_place(engine):
    left, right = pair("middlebury2001/tsukuba")
    want = engine.infer(left, right)
    out = np.full(left.shape[:2], -1.0, np.float32)
    assert engine.infer(left, right, out=out) is out
    assert np.array_equal(out.view(np.uint32), want.view(np.uint32))
    for bad in (np.zeros((5, 5), np.float32), np.zeros(left.shape[:2], np.float64), out.T, [[0.0]]):
        with pytest.raises(ValueError, match="out"):
            engine.infer(left, right, out=bad)


def test_an_output_sharing_memory_with_an_input_is_refused_and_the_input_kept(engine):
    left, right = pair("middlebury2001/tsukuba")
    h, w = left.shape[:2]
    # One block of memory holds the left image and, over it, the output.
    block = np.zeros(h * w * 4, np.uint8)
    inside = block[: h * w * 3].reshape(h, w, 3)
    inside[:] = left
    out = block.view(np.float32).reshape(h, w)
    with pytest.raises(fdscs.InvalidInputError, match="out shares memory with left, right"):
        engine.infer(inside, right, out=out)
    assert np.array_equal(inside, left)
    # Two outputs overlapping by half, and a read-only output: each named.
    spare = np.zeros(2 * h * w, np.float32)
    a, b = spare[: h * w].reshape(h, w), spare[h * w // 2 : h * w // 2 + h * w].reshape(h, w)
    with pytest.raises(fdscs.InvalidInputError, match="confidence_out shares memory"):
        engine.infer_with_confidence(left, right, out=a, confidence_out=b)
    frozen = np.zeros((h, w), np.float32)
    frozen.flags.writeable = False
    with pytest.raises(fdscs.InvalidInputError, match="out: .*not writeable"):
        engine.infer(left, right, out=frozen)


def test_the_lr_check_is_the_cli_s(engine, cli, weights):
    name = "kitti2015/000000"
    left, right = pair(name)
    checked = engine.infer(left, right, lr_check=1.5)
    ref, _ = run_cli(cli, weights, name, "--lr-check", "--lr-threshold", "1.5")
    assert np.array_equal(checked.view(np.uint32), ref.view(np.uint32)), "differs from fdscs run --lr-check"
    invalid = np.isposinf(checked)
    assert 0 < invalid.sum() < checked.size // 4
    plain = engine.infer(left, right)
    assert np.array_equal(checked[~invalid].view(np.uint32), plain[~invalid].view(np.uint32))
    out = np.zeros_like(plain)
    assert engine.infer(left, right, out=out, lr_check=1.5) is out and np.array_equal(out, checked)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="threshold"):
            engine.infer(left, right, lr_check=bad)


def test_the_confidence_map_is_the_cli_s(engine, cli, weights):
    name = "kitti2015/000000"
    left, right = pair(name)
    disp, conf = engine.infer_with_confidence(left, right)
    assert conf.dtype == np.float32 and conf.shape == left.shape[:2]
    assert ((conf > 0) & (conf <= 1)).all()
    assert np.array_equal(disp.view(np.uint32), engine.infer(left, right).view(np.uint32))
    with tempfile.TemporaryDirectory() as tmp:
        png = pathlib.Path(tmp) / "c.png"
        run_cli(cli, weights, name, "--confidence", png)
        written = np.asarray(Image.open(png)).astype(np.uint32)
    # The PNG stores round(65535 · c), the product in float32, halves away from zero.
    scaled = (conf * np.float32(65535)).astype(np.float64)
    assert np.array_equal(written, np.floor(scaled + 0.5).astype(np.uint32))
    out, cout = np.zeros_like(disp), np.zeros_like(conf)
    got = engine.infer_with_confidence(left, right, out=out, confidence_out=cout, lr_check=1.0)
    assert got[0] is out and got[1] is cout
    assert np.array_equal(cout, conf), "the check leaves the rating as it is"
    assert np.isposinf(out).any()
    with pytest.raises(ValueError, match="confidence_out"):
        engine.infer_with_confidence(left, right, confidence_out=np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match="one array"):
        engine.infer_with_confidence(left, right, out=out, confidence_out=out)


def test_max_disparity_is_the_cli_s(engine, cli, weights):
    name = "kitti2015/000000"
    left, right = pair(name)
    deep = engine.infer(left, right, max_disparity=400.0)
    ref, _ = run_cli(cli, weights, name, "--max-disparity", "400")
    assert np.array_equal(deep.view(np.uint32), ref.view(np.uint32))
    within = engine.infer(left, right, max_disparity=200.0)
    assert np.array_equal(within.view(np.uint32), engine.infer(left, right).view(np.uint32))
    with pytest.raises(ValueError, match="largest disparity"):
        engine.infer(left, right, max_disparity=-1.0)


def test_bad_arrays_are_value_errors(engine):
    left, right = pair("middlebury2001/tsukuba")
    bad = [
        (left.astype(np.float32), right, "uint8"),
        (left[:, :, 0], right, "H×W×3"),
        (np.zeros(left.shape[:2] + (4,), np.uint8), right, "H×W×3"),
        (left.tolist(), right, "list"),
        (left, right[:-1], "one size"),
        (left[:16, :16], right[:16, :16], "at least 32"),
    ]
    for l, r, needle in bad:
        with pytest.raises(ValueError, match=needle) as info:
            engine.infer(l, r)
        assert isinstance(info.value, fdscs.InvalidInputError) and isinstance(info.value, fdscs.Error)


def test_option_errors(weights):
    for kwargs, needle in [
        ({"precision": "half"}, "precision"),
        ({"threads": 0}, "threads"),
        ({"threads": 5000}, "threads"),
        ({"max_pixels": 0}, "max_pixels"),
    ]:
        with pytest.raises(ValueError, match=needle):
            fdscs.Engine(weights=weights, **kwargs)
    small = fdscs.Engine(weights=weights, threads=1, max_pixels=100 * 100)
    left, right = pair("middlebury2001/tsukuba")
    with pytest.raises(fdscs.InvalidInputError, match="over the limit"):
        small.infer(left, right)


def test_weights_errors(tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="not found") as info:
        fdscs.Engine(weights=tmp_path / "absent.npz")
    assert isinstance(info.value, fdscs.WeightsNotFoundError) and isinstance(info.value, fdscs.Error)
    # The usual lookup, with nothing anywhere.
    monkeypatch.setenv("FDSCS_WEIGHTS", "")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "nowhere"))
    monkeypatch.setenv("HOME", str(tmp_path / "nowhere"))
    with pytest.raises(fdscs.WeightsNotFoundError):
        fdscs.Engine()
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip archive" * 10)
    with pytest.raises(fdscs.WeightsError, match="archive") as info:
        fdscs.Engine(weights=junk)
    assert not isinstance(info.value, ValueError)
    # An unreadable "file" (a folder): the base class, neither ValueError nor FileNotFoundError.
    with pytest.raises(fdscs.Error) as info:
        fdscs.Engine(weights=tmp_path)
    assert type(info.value) is fdscs.Error and str(tmp_path) in str(info.value)


def test_depth_is_the_cli_s(engine, cli, weights):
    name = "kitti2015/000000"
    left, right = pair(name)
    disp = engine.infer(left, right)
    z = fdscs.depth(disp, 721.5377, 0.5372)
    assert z.dtype == np.float32 and z.shape == disp.shape
    with tempfile.TemporaryDirectory() as tmp:
        case = SHARED / "data" / name
        out = pathlib.Path(tmp) / "z.pfm"
        cmd = [cli, "run", case / "left.png", case / "right.png", "-o", pathlib.Path(tmp) / "d.png", "--depth", out]
        cmd += ["--focal", "721.5377", "--baseline", "0.5372", "--weights", weights]
        done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert np.array_equal(z.view(np.uint32), read_pfm(out).view(np.uint32))
    assert np.array_equal(fdscs.depth(np.asfortranarray(disp), 721.5377, 0.5372), z)  # any strides
    assert fdscs.depth(np.array([[0.0, -1.0, 2.0]], np.float32), 10.0, 0.5).tolist() == [[0.0, 0.0, 2.5]]
    for focal, baseline in [(0.0, 0.5), (10.0, -1.0), (float("nan"), 0.5)]:
        with pytest.raises(ValueError, match="positive"):
            fdscs.depth(disp, focal, baseline)
    with pytest.raises(ValueError, match="float32"):
        fdscs.depth(disp.astype(np.float64), 10.0, 0.5)


def test_the_gil_is_released_while_the_network_runs(weights):
    eng = fdscs.Engine(weights=weights, threads=1)
    left, right = pair("kitti2015/000000")
    window, ticks = {}, []

    def worker():
        window["start"] = time.perf_counter()
        eng.infer(left, right)
        window["end"] = time.perf_counter()

    t = threading.Thread(target=worker)
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
    t.join()
    inside = [x for x in ticks if window["start"] < x < window["end"]]
    span = (max(inside) - min(inside)) if inside else 0.0
    # Holding the GIL, the main thread could run only in switch-interval slices (5 ms).
    assert span > 0.5 * (window["end"] - window["start"]), (span, window)


def test_two_engines_in_two_threads_beat_one_after_the_other(weights):
    if (os.cpu_count() or 1) < 2:
        if IN_CI:
            pytest.fail("CI needs two cores to show two engines overlapping")
        pytest.skip("one core: threads cannot overlap")
    engines = [fdscs.Engine(weights=weights, threads=1) for _ in range(2)]
    left, right = pair("kitti2015/000000")
    for e in engines:
        e.infer(left, right)  # buffers for this size
    results = [None, None]

    def job(i):
        results[i] = engines[i].infer(left, right)

    # Up to eight rounds, stopping at the first that overlaps: a shared CI
    # machine sometimes lends one core for a second; the GIL held would never overlap.
    ratios = []
    while len(ratios) < 8 and not (ratios and min(ratios) < 0.8):
        t0 = time.perf_counter()
        job(0)
        job(1)
        sequential = time.perf_counter() - t0
        threads = [threading.Thread(target=job, args=(i,)) for i in range(2)]
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        ratios.append((time.perf_counter() - t0) / sequential)
        assert np.array_equal(results[0], results[1])
    # Two cores run the two one-thread engines at once: ~0.55 of the sequential time.
    assert min(ratios) < 0.8, ratios


def test_version_and_repr(engine):
    assert fdscs.__version__.count(".") == 2
    assert engine.precision == "exact" and engine.notice is None and engine.threads == 2
    assert "Engine" in repr(engine)


@pytest.mark.parametrize("readme", ["README.md", "python/README.md"])
def test_the_readme_s_python_lines_give_the_cli_s_disparity(cli, weights, monkeypatch, readme):
    # The README's ```python block, run as a reader would paste it, on a shared pair.
    readme = (REPO / readme).read_text()
    start = readme.index("```python\n") + len("```python\n")
    block = readme[start : readme.index("```", start)]
    monkeypatch.setenv("FDSCS_WEIGHTS", str(weights))
    name = "kitti2015/000000"
    left, right = pair(name)
    scope = {"left": left, "right": right}
    exec(compile(block, "README.md", "exec"), scope)
    ref, _ = run_cli(cli, weights, name)
    assert np.array_equal(scope["disp"].view(np.uint32), ref.view(np.uint32)), "the README's disparity differs"
    depth = scope.get("z", scope.get("depth"))
    assert np.array_equal(depth, fdscs.depth(ref, 721.5, 0.54))
