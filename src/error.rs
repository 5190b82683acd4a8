//! One typed error for every boundary of the engine: weights, images, outputs, downloads.

use std::fmt;
use std::path::PathBuf;

/// Where users get the authors' weights, and the file's checksum.
pub const WEIGHTS_URL: &str = "https://github.com/ayanc/fdscs/raw/master/wts/bn600k.npz";
pub const WEIGHTS_SHA256: &str = "ff4575629be644b3b322b8da4d5fe50c9b40cce2d70bf4a5b016bc3826d34fed";

pub type Result<T> = std::result::Result<T, Error>;

#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// No weights file at any of the places searched.
    WeightsNotFound { searched: Vec<PathBuf> },
    /// Reading or writing a file failed.
    Io { path: PathBuf, source: std::io::Error },
    /// The weights file is not a readable zip archive (offset of the fault).
    CorruptArchive { offset: u64, reason: String },
    /// A zip entry is compressed; numpy's `savez` stores entries and so do the authors.
    CompressedEntry { name: String, method: u16 },
    /// A tensor the network needs is absent.
    MissingTensor { name: String },
    /// The archive holds a tensor the network does not have.
    UnexpectedTensor { name: String },
    /// The archive holds the same tensor twice.
    DuplicateTensor { name: String },
    /// A `.npy` header is malformed.
    BadTensorHeader { name: String, reason: String },
    /// A tensor is not little-endian float32.
    WrongDtype { name: String, descr: String },
    /// A tensor is stored in Fortran (column-major) order.
    FortranOrder { name: String },
    /// A tensor's shape differs from the layer table.
    WrongShape { name: String, expected: Vec<usize>, found: Vec<usize> },
    /// A tensor's data size disagrees with its header (truncated or padded entry).
    WrongDataSize { name: String, expected: u64, found: u64 },
    /// A weight is NaN or infinite.
    NonFinite { name: String, index: usize, value: f32 },
    /// An input image is below the network's minimum size.
    ImageTooSmall { width: usize, height: usize, min: usize },
    /// An input image has more pixels than the configured limit.
    ImageTooLarge { width: usize, height: usize, limit: usize },
    /// Left and right differ in size.
    SizeMismatch { left: (usize, usize), right: (usize, usize) },
    /// A pixel buffer's length does not match its stated size.
    BadPixelBuffer { expected: usize, found: usize },
    /// An image file could not be decoded.
    ImageDecode { path: PathBuf, reason: String },
    /// An output could not be encoded or written.
    ImageEncode { path: PathBuf, reason: String },
    /// A download failed.
    Download { url: String, reason: String },
    /// A downloaded file's checksum is wrong (the file was deleted).
    ChecksumMismatch { expected: String, found: String },
    /// A file holds more bytes than any valid file of its kind (or never ends: a device).
    FileTooLarge { path: PathBuf, limit: u64 },
    /// An error about the contents of a file, with the file's name.
    InFile { path: PathBuf, source: Box<Error> },
    /// A bad argument (thread count, option value, …).
    InvalidArgument(String),
    /// This build was compiled for CPU features the running CPU lacks.
    UnsupportedCpu { missing: Vec<String> },
    /// The GPU backend was requested but this build has no `wgpu` feature.
    GpuNotCompiled,
    /// No usable GPU adapter, or a GPU operation failed.
    GpuUnavailable(String),
    /// An output the GPU backend does not compute yet (it runs on the CPU backend).
    NotOnGpu { output: &'static str },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Error::*;
        match self {
            WeightsNotFound { searched } => {
                let places: Vec<String> = searched.iter().map(|p| p.display().to_string()).collect();
                write!(
                    f,
                    "weights file bn600k.npz not found (looked in: {}); run `fdscs fetch-weights` \
                     or download {WEIGHTS_URL} (sha256 {WEIGHTS_SHA256}) and pass --weights FILE or set FDSCS_WEIGHTS",
                    places.join(", ")
                )
            }
            Io { path, source } => write!(f, "{}: {source}", path.display()),
            CorruptArchive { offset, reason } => {
                write!(f, "weights archive is corrupt at byte {offset}: {reason}")
            }
            CompressedEntry { name, method } => {
                write!(f, "tensor {name}: zip entry is compressed (method {method}); only stored entries are read")
            }
            MissingTensor { name } => write!(f, "tensor {name} is missing from the weights file"),
            UnexpectedTensor { name } => {
                write!(f, "tensor {name} is not part of the FDSCS network")
            }
            DuplicateTensor { name } => {
                write!(f, "tensor {name} appears twice in the weights file")
            }
            BadTensorHeader { name, reason } => {
                write!(f, "tensor {name}: bad .npy header: {reason}")
            }
            WrongDtype { name, descr } => {
                write!(f, "tensor {name}: dtype {descr}, expected little-endian float32 '<f4'")
            }
            FortranOrder { name } => write!(f, "tensor {name}: Fortran order, expected C order"),
            WrongShape { name, expected, found } => {
                write!(f, "tensor {name}: shape {found:?}, expected {expected:?}")
            }
            WrongDataSize { name, expected, found } => {
                write!(f, "tensor {name}: {found} data bytes, header implies {expected}")
            }
            NonFinite { name, index, value } => write!(f, "tensor {name}: non-finite value {value} at index {index}"),
            ImageTooSmall { width, height, min } => {
                write!(f, "image is {width}x{height}; both sides must be at least {min} px")
            }
            ImageTooLarge { width, height, limit } => {
                write!(f, "image is {width}x{height} = {} pixels, over the limit of {limit}", width * height)
            }
            SizeMismatch { left, right } => write!(
                f,
                "left image is {}x{} but right image is {}x{}; a rectified pair has one size",
                left.0, left.1, right.0, right.1
            ),
            BadPixelBuffer { expected, found } => {
                write!(f, "pixel buffer holds {found} bytes, expected {expected} (width x height x 3)")
            }
            ImageDecode { path, reason } => {
                write!(f, "{}: cannot read image: {reason}", path.display())
            }
            ImageEncode { path, reason } => write!(f, "{}: cannot write: {reason}", path.display()),
            Download { url, reason } => write!(f, "download of {url} failed: {reason}"),
            ChecksumMismatch { expected, found } => {
                write!(f, "downloaded weights have sha256 {found}, expected {expected}; the file was deleted")
            }
            FileTooLarge { path, limit } => {
                write!(f, "{}: more than {limit} bytes, larger than any file of its kind; not read", path.display())
            }
            InFile { path, source } => write!(f, "{}: {source}", path.display()),
            InvalidArgument(msg) => write!(f, "{msg}"),
            UnsupportedCpu { missing } => write!(
                f,
                "this fdscs build was compiled for CPU features this CPU lacks ({}); rebuild it on this machine, \
                 or for a fleet with RUSTFLAGS=\"-C target-cpu=x86-64-v3\" (see docs/PERFORMANCE.md)",
                missing.join(", ")
            ),
            GpuNotCompiled => write!(f, "the GPU backend needs a build with `--features wgpu`"),
            GpuUnavailable(why) => write!(f, "GPU backend: {why}"),
            NotOnGpu { output } => write!(f, "{output} is not on the GPU backend yet; run it on the CPU backend"),
        }
    }
}

/// What an error is about, for callers that map errors onto their own codes
/// (the C status codes, the Python exception classes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// No weights file at any place searched.
    WeightsNotFound,
    /// A weights file that is not the authors' weights.
    BadWeights,
    /// A pair the network cannot take, or an undecodable image.
    BadImage,
    /// A file could not be read or is larger than any of its kind.
    Io,
    /// A bad option or argument.
    InvalidArgument,
    /// Not available in this build or on this machine (GPU, CPU features).
    Unsupported,
    /// Anything else (downloads, writes).
    Other,
}

impl Error {
    /// What this error is about (see [`ErrorKind`]), beneath any [`Error::InFile`].
    pub fn kind(&self) -> ErrorKind {
        use Error::*;
        match self.root() {
            WeightsNotFound { .. } => ErrorKind::WeightsNotFound,
            CorruptArchive { .. }
            | CompressedEntry { .. }
            | MissingTensor { .. }
            | UnexpectedTensor { .. }
            | DuplicateTensor { .. }
            | BadTensorHeader { .. }
            | WrongDtype { .. }
            | FortranOrder { .. }
            | WrongShape { .. }
            | WrongDataSize { .. }
            | NonFinite { .. } => ErrorKind::BadWeights,
            ImageTooSmall { .. }
            | ImageTooLarge { .. }
            | SizeMismatch { .. }
            | BadPixelBuffer { .. }
            | ImageDecode { .. } => ErrorKind::BadImage,
            Io { .. } | FileTooLarge { .. } => ErrorKind::Io,
            InvalidArgument(_) => ErrorKind::InvalidArgument,
            GpuNotCompiled | GpuUnavailable(_) | NotOnGpu { .. } | UnsupportedCpu { .. } => ErrorKind::Unsupported,
            _ => ErrorKind::Other,
        }
    }

    /// The error itself, beneath any [`Error::InFile`] naming its file: what to match on.
    pub fn root(&self) -> &Error {
        match self {
            Error::InFile { source, .. } => source.root(),
            e => e,
        }
    }

    /// `self` about the contents of `path`.
    pub fn in_file(self, path: &std::path::Path) -> Error {
        match self {
            // Errors that already name their file keep their own message.
            e @ (Error::Io { .. }
            | Error::FileTooLarge { .. }
            | Error::ImageDecode { .. }
            | Error::ImageEncode { .. }
            | Error::InFile { .. }) => e,
            e => Error::InFile { path: path.to_path_buf(), source: Box::new(e) },
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            Error::InFile { source, .. } => Some(source.as_ref()),
            _ => None,
        }
    }
}
