//! `fdscs._native`: the engine for Python. The package's `__init__.py` re-exports
//! it; `fdscs/_native.pyi` is its typed face.
//!
//! Arrays: H×W×3 uint8 in (C-contiguous arrays are read in place, others are
//! copied row by row into a buffer the engine keeps), H×W float32 out. The GIL
//! is released while the network runs, so engines in different Python threads
//! run at once. Errors are the package's exception classes (`fdscs.errors`).

use fdscs::{Engine as RustEngine, EngineOptions, Error, ErrorKind, Image, LrCheck, Model, Outputs, Precision};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::Mutex;

/// The engine and the buffers that carry strided input to its packed layout.
struct Slot {
    engine: RustEngine,
    left: Vec<u8>,
    right: Vec<u8>,
}

/// The exception class `name` of `fdscs.errors`, raised with `message`.
fn raise(py: Python<'_>, name: &str, message: String) -> PyErr {
    match py.import("fdscs.errors").and_then(|m| m.getattr(name)) {
        Ok(class) => PyErr::from_type(class.cast_into().expect("fdscs.errors holds exception classes"), message),
        Err(e) => e,
    }
}

/// The exception for an engine error: `ValueError`s for bad input,
/// `FileNotFoundError` for missing weights, `fdscs.Error` for the rest.
fn engine_error(py: Python<'_>, e: Error) -> PyErr {
    let class = match e.kind() {
        ErrorKind::WeightsNotFound => "WeightsNotFoundError",
        // A decode failure of an input array cannot happen here: arrays are not decoded.
        ErrorKind::BadImage | ErrorKind::InvalidArgument => "InvalidInputError",
        ErrorKind::BadWeights => "WeightsError",
        ErrorKind::Io | ErrorKind::Unsupported | ErrorKind::Other => "Error",
    };
    raise(py, class, e.to_string())
}

/// An engine call's result, with a caught panic as `fdscs.Error` (never a
/// `PanicException` through the caller's `except Exception`).
fn guarded<T>(py: Python<'_>, r: std::thread::Result<fdscs::Result<T>>) -> PyResult<T> {
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(engine_error(py, e)),
        Err(_) => Err(raise(py, "Error", "internal error in fdscs (please report)".into())),
    }
}

fn invalid(py: Python<'_>, message: String) -> PyErr {
    raise(py, "InvalidInputError", message)
}

/// Describes an object for an error message: numpy dtype and shape, or its type.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    match obj.cast::<PyUntypedArray>() {
        Ok(a) => format!(
            "an array of dtype {} and shape {:?}",
            a.dtype().str().map_or("?".into(), |s| s.to_string()),
            a.shape()
        ),
        Err(_) => format!("a {}", obj.get_type().name().map_or("?".into(), |n| n.to_string())),
    }
}

/// An H×W×3 uint8 array, checked.
fn rgb_array<'py>(py: Python<'py>, obj: &Bound<'py, PyAny>, side: &str) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let wrong = || invalid(py, format!("{side}: expected an H×W×3 uint8 array (RGB), got {}", describe(obj)));
    let arr = obj.cast::<PyArray3<u8>>().map_err(|_| wrong())?;
    if arr.shape()[2] != 3 {
        return Err(wrong());
    }
    Ok(arr.clone())
}

/// The array's pixels as one packed slice: in place when C-contiguous, else copied into `buf`.
fn packed<'a>(arr: &'a numpy::PyReadonlyArray3<'_, u8>, buf: &'a mut Vec<u8>) -> &'a [u8] {
    // `as_slice` also accepts Fortran order (memory order, not row-major): only C order is read in place.
    if let Some(slice) = arr.is_c_contiguous().then(|| arr.as_slice().ok()).flatten() {
        return slice;
    }
    buf.clear();
    buf.extend(arr.as_array().iter().copied());
    buf
}

/// A stereo engine: the authors' FDSCS model, its buffers and its threads.
///
/// One engine per camera (buffers are kept for the last image size); engines
/// are independent and run concurrently in different threads. Calls on one
/// engine from several threads run one after the other.
#[pyclass(module = "fdscs._native", name = "Engine", frozen)]
struct PyEngine {
    slot: Mutex<Slot>,
    precision: &'static str,
    tier: &'static str,
    notice: Option<String>,
    threads: usize,
    max_pixels: usize,
}

/// An H×W float32 array.
type Map<'py> = Bound<'py, PyArray2<f32>>;

#[pymethods]
impl PyEngine {
    #[new]
    #[pyo3(signature = (weights=None, threads=None, precision="exact", max_pixels=None))]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        threads: Option<i64>,
        precision: &str,
        max_pixels: Option<i64>,
    ) -> PyResult<Self> {
        let mut options = EngineOptions::default();
        if let Some(t) = threads {
            if !(1..=1024).contains(&t) {
                return Err(invalid(py, format!("threads must be 1 to 1024, not {t}")));
            }
            options.threads = Some(t as usize);
        }
        options.precision = match precision {
            "exact" => Precision::Exact,
            "fast" => Precision::Fast,
            p => return Err(invalid(py, format!("precision must be \"exact\" or \"fast\", not {p:?}"))),
        };
        if let Some(m) = max_pixels {
            if m < 1 {
                return Err(invalid(py, format!("max_pixels must be positive, not {m}")));
            }
            options.max_pixels = usize::try_from(m).unwrap_or(usize::MAX);
        }
        let engine = py
            .detach(|| Model::load_default(weights.as_deref()).and_then(|m| RustEngine::with_options(m, options)))
            .map_err(|e| engine_error(py, e))?;
        Ok(PyEngine {
            precision: engine.precision().name(),
            tier: engine.tier(),
            notice: engine.notice().map(str::to_string),
            threads: engine.threads(),
            max_pixels: engine.max_pixels(),
            slot: Mutex::new(Slot { engine, left: Vec::new(), right: Vec::new() }),
        })
    }

    /// Disparity of a rectified pair: two H×W×3 uint8 RGB arrays (any strides)
    /// in, an H×W float32 array of left-image pixels out. `out`, if given, is a
    /// C-contiguous H×W float32 array written in place (and returned).
    /// `lr_check`, a threshold in pixels, runs the left–right check: pixels
    /// whose two views disagree by more than it are `inf`.
    /// `max_disparity`: the scene's largest disparity, pixels (beyond 256 the
    /// pair is downscaled to fit and the map scaled back).
    #[pyo3(signature = (left, right, out=None, lr_check=None, max_disparity=None))]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        left: &Bound<'py, PyAny>,
        right: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
        lr_check: Option<f32>,
        max_disparity: Option<f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        Ok(self.run(py, left, right, [out, None], lr_check, max_disparity, false)?.0)
    }

    /// As `infer`, with the one-pass confidence map: returns `(disparity,
    /// confidence)`, the second an H×W float32 array in (0, 1], higher =
    /// surer (docs/model.md §11; the left–right check's invalid pixels keep
    /// the first pass's rating). `out` / `confidence_out`, if given, are
    /// C-contiguous H×W float32 arrays written in place.
    #[pyo3(signature = (left, right, out=None, confidence_out=None, lr_check=None, max_disparity=None))]
    #[allow(clippy::too_many_arguments)]
    fn infer_with_confidence<'py>(
        &self,
        py: Python<'py>,
        left: &Bound<'py, PyAny>,
        right: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
        confidence_out: Option<&Bound<'py, PyAny>>,
        lr_check: Option<f32>,
        max_disparity: Option<f32>,
    ) -> PyResult<(Map<'py>, Map<'py>)> {
        let (disparity, confidence) =
            self.run(py, left, right, [out, confidence_out], lr_check, max_disparity, true)?;
        Ok((disparity, confidence.expect("asked for")))
    }

    /// The precision that runs: "exact", or "fast" (asked for "fast" on a CPU
    /// without its instructions, this is "exact" and `notice` says why).
    #[getter]
    fn precision(&self) -> &'static str {
        self.precision
    }

    /// The kernel tier that runs: "fp32", "neon-dotprod", "avx2", "avx-vnni", "avx512-vnni",
    /// "avx512-bf16" or "amx" (the environment variable FDSCS_ISA caps it).
    #[getter]
    fn tier(&self) -> &'static str {
        self.tier
    }

    /// Why the engine runs differently from what was asked, or None.
    #[getter]
    fn notice(&self) -> Option<String> {
        self.notice.clone()
    }

    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    #[getter]
    fn max_pixels(&self) -> usize {
        self.max_pixels
    }

    fn __repr__(&self) -> String {
        format!("fdscs.Engine(precision={:?}, threads={})", self.precision, self.threads)
    }
}

/// Depth in metres from disparity: `focal_px · baseline_m / d` where `d > 0`,
/// else 0 (the same values as `fdscs run --depth OUT.pfm`).
#[pyfunction]
fn depth<'py>(
    py: Python<'py>,
    disparity: &Bound<'py, PyAny>,
    focal_px: f64,
    baseline_m: f64,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let arr = disparity
        .cast::<PyArray2<f32>>()
        .map_err(|_| invalid(py, format!("disparity: expected an H×W float32 array, got {}", describe(disparity))))?;
    let (h, w) = (arr.shape()[0], arr.shape()[1]);
    let camera = fdscs::depth::Camera::new(focal_px, baseline_m, w, h).map_err(|e| engine_error(py, e))?;
    let ro = arr.readonly();
    let values: Vec<f32> = match ro.is_c_contiguous().then(|| ro.as_slice().ok()).flatten() {
        Some(s) => fdscs::depth::depth_map(s, &camera),
        None => fdscs::depth::depth_map(&ro.as_array().iter().copied().collect::<Vec<_>>(), &camera),
    };
    values.into_pyarray(py).reshape([h, w])
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEngine>()?;
    m.add_function(wrap_pyfunction!(depth, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

impl PyEngine {
    /// One frame into `outs` (disparity, confidence; each given or allocated),
    /// the confidence only when `rate`.
    #[allow(clippy::too_many_arguments)]
    fn run<'py>(
        &self,
        py: Python<'py>,
        left: &Bound<'py, PyAny>,
        right: &Bound<'py, PyAny>,
        outs: [Option<&Bound<'py, PyAny>>; 2],
        lr_check: Option<f32>,
        max_disparity: Option<f32>,
        rate: bool,
    ) -> PyResult<(Map<'py>, Option<Map<'py>>)> {
        let lr_check = lr_check.map(|threshold| LrCheck { threshold });
        let (l, r) = (rgb_array(py, left, "left")?, rgb_array(py, right, "right")?);
        let (ls, rs) = (l.shape(), r.shape());
        if ls != rs {
            return Err(invalid(
                py,
                format!("left is {}x{} but right is {}x{}; a rectified pair has one size", ls[1], ls[0], rs[1], rs[0]),
            ));
        }
        let (h, w) = (ls[0], ls[1]);
        let target = |o: Option<&Bound<'py, PyAny>>, name: &str| -> PyResult<Bound<'py, PyArray2<f32>>> {
            let Some(o) = o else { return Ok(PyArray2::<f32>::zeros(py, [h, w], false)) };
            let arr = o
                .cast::<PyArray2<f32>>()
                .map_err(|_| invalid(py, format!("{name}: expected an H×W float32 array, got {}", describe(o))))?;
            if arr.shape() != [h, w] || !arr.is_c_contiguous() {
                return Err(invalid(
                    py,
                    format!("{name}: expected a C-contiguous {h}x{w} float32 array, got shape {:?}", arr.shape()),
                ));
            }
            Ok(arr.clone())
        };
        let disparity = target(outs[0], "out")?;
        let confidence = if rate { Some(target(outs[1], "confidence_out")?) } else { None };
        if let Some(c) = &confidence
            && c.is(&disparity)
        {
            return Err(invalid(py, "out and confidence_out are one array; give two".to_string()));
        }
        let (lro, rro) = (l.readonly(), r.readonly());
        let mut slot = self.slot.lock().unwrap_or_else(|p| p.into_inner());
        let Slot { engine, left: lbuf, right: rbuf } = &mut *slot;
        let li = Image { width: w, height: h, rgb: packed(&lro, lbuf) };
        let ri = Image { width: w, height: h, rgb: packed(&rro, rbuf) };
        // rust-numpy refuses a second borrow of memory already borrowed: an
        // output array that shares memory with an input or the other output.
        let shared = |name: &str, e: numpy::BorrowError| match e {
            numpy::BorrowError::AlreadyBorrowed => {
                invalid(py, format!("{name} shares memory with left, right or the other output array"))
            }
            e => invalid(py, format!("{name}: {e}")),
        };
        let mut dw = disparity.try_readwrite().map_err(|e| shared("out", e))?;
        let mut cw = match &confidence {
            Some(c) => Some(c.try_readwrite().map_err(|e| shared("confidence_out", e))?),
            None => None,
        };
        let dst = dw.as_slice_mut().map_err(|e| invalid(py, format!("out: {e}")))?;
        let rated = match cw.as_mut() {
            Some(c) => Some(c.as_slice_mut().map_err(|e| invalid(py, format!("confidence_out: {e}")))?),
            None => None,
        };
        let outputs = Outputs { lr_check, max_disparity, confidence: rated, ..Outputs::disparity(dst) };
        guarded(py, py.detach(|| catch_unwind(AssertUnwindSafe(|| engine.run(&li, &ri, outputs)))))?;
        drop((dw, cw));
        Ok((disparity, confidence))
    }
}
