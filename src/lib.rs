//! fdscs: a CPU inference engine for FDSCS, "Fast Deep Stereo with 2D
//! Convolutional Processing of Cost Signatures" (Yee & Chakrabarti, WACV 2020).
//!
//! ```no_run
//! use fdscs::{Engine, Image, Model};
//! let model = Model::load_default(None)?;              // --weights, $FDSCS_WEIGHTS, default path
//! let mut engine = Engine::new(model)?;
//! let (w, h) = (1242, 375);
//! let (left, right) = (vec![0u8; w * h * 3], vec![0u8; w * h * 3]);
//! let disparity = engine.infer(&Image { width: w, height: h, rgb: &left },
//!                              &Image { width: w, height: h, rgb: &right })?;
//! assert_eq!(disparity.len(), w * h);
//! # Ok::<(), fdscs::Error>(())
//! ```

mod backend;
mod buffers;
pub mod calibration;
pub mod cpu;
pub mod depth;
pub mod engine;
pub mod error;
pub mod eval;
pub mod fetch;
pub mod files;
pub mod frame;
#[cfg(feature = "wgpu")]
pub mod gpu;
pub mod info;
pub mod io;
pub mod layers;
pub mod model;
mod pipeline;
pub mod scale;
pub mod scene;
mod streaming;
pub mod weights;
mod workspace;

/// The README's Rust example, compiled by `cargo test` (doctests) so that it
/// stays true; its C and Python examples are run by `capi/tests` and
/// `python/tests`.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

pub use engine::{Backend, Engine, EngineOptions};
pub use error::{Error, ErrorKind, Result, WEIGHTS_SHA256, WEIGHTS_URL};
pub use fdscs_kernels::table::isa::{ISA_ENV, Isa};
pub use fdscs_kernels::table::{KernelSet, Precision};
pub use frame::{Image, LrCheck, MIN_SIDE, Outputs, Probe, Probing, StageTime, validate_pair};
pub use info::DisparityInfo;
pub use layers::{LAYERS, LayerSpec};
pub use model::{Model, default_weights_path, locate_weights};
