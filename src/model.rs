//! The loaded model: every layer's weights, checked against the layer table.

use crate::calibration::InputMeans;
use crate::error::{Error, Result};
use crate::layers::LAYERS;
use crate::weights::{Tensor, read_npz, read_npz_file};
use fdscs_kernels::amx::int8::Enc0Int8;
use fdscs_kernels::int8::Bytes1x1;
use fdscs_kernels::table::Kernels;
use fdscs_kernels::{ConvWeights, LayerRole};
use std::path::{Path, PathBuf};

/// The trained network: every layer's weights in reference and packed layouts.
#[derive(Clone, Debug)]
pub struct Model {
    layers: Vec<ConvWeights>,
    /// enc0 quantised for an int8 signature tile (built by `prepare`).
    enc0_int8: Option<Enc0Int8>,
    /// enc1…enc3 quantised for the int8 pair tile (built by `prepare`).
    enc1_3_int8: Option<Box<[Bytes1x1; 3]>>,
}

impl Model {
    /// Loads `bn600k.npz` from `path`; errors about its contents name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        crate::cpu::check()?;
        let path = path.as_ref();
        Model::from_tensors(read_npz_file(path)?).map_err(|e| e.in_file(path))
    }

    /// Loads from the first of `--weights`-style explicit path, `FDSCS_WEIGHTS`, the default location.
    pub fn load_default(explicit: Option<&Path>) -> Result<Model> {
        Model::load(locate_weights(explicit)?)
    }

    /// Decodes an in-memory `.npz`.
    pub fn from_npz_bytes(bytes: &[u8]) -> Result<Model> {
        Model::from_tensors(read_npz(bytes)?)
    }

    /// Checks tensors against [`LAYERS`] (names, shapes, nothing missing, extra or repeated).
    pub fn from_tensors(tensors: Vec<Tensor>) -> Result<Model> {
        let mut slots: Vec<[Option<Tensor>; 2]> = (0..LAYERS.len()).map(|_| [None, None]).collect();
        for t in tensors {
            let found = LAYERS.iter().enumerate().find_map(|(i, l)| {
                let (stem, kind) = t.name.rsplit_once('_')?;
                (stem == l.name).then_some((i, kind))
            });
            let (i, slot) = match found {
                Some((i, "w")) => (i, 0),
                Some((i, "b")) => (i, 1),
                _ => return Err(Error::UnexpectedTensor { name: t.name }),
            };
            if slots[i][slot].is_some() {
                return Err(Error::DuplicateTensor { name: t.name });
            }
            slots[i][slot] = Some(t);
        }
        let mut layers = Vec::with_capacity(LAYERS.len());
        for (spec, [w, b]) in LAYERS.iter().zip(slots) {
            let w = w.ok_or_else(|| Error::MissingTensor { name: format!("{}_w", spec.name) })?;
            let b = b.ok_or_else(|| Error::MissingTensor { name: format!("{}_b", spec.name) })?;
            let w_shape = vec![spec.kernel, spec.kernel, spec.cin, spec.cout];
            if w.shape != w_shape {
                return Err(Error::WrongShape { name: w.name, expected: w_shape, found: w.shape });
            }
            if b.shape != [spec.cout] {
                return Err(Error::WrongShape { name: b.name, expected: vec![spec.cout], found: b.shape });
            }
            layers.push(ConvWeights::new(spec.kernel, spec.kernel, spec.cin, spec.cout, &w.data, &b.data));
        }
        Ok(Model { layers, enc0_int8: None, enc1_3_int8: None })
    }

    /// Weights of a layer by its table name.
    pub fn layer(&self, name: &str) -> Option<&ConvWeights> {
        LAYERS.iter().position(|l| l.name == name).map(|i| &self.layers[i])
    }

    /// Weights of a layer the engine names itself (always in the table).
    pub(crate) fn weights(&self, name: &str) -> &ConvWeights {
        self.layer(name).expect("the engine only names layers of the table")
    }

    /// Runs the kernel table's `calibrate` on each calibrated layer with its
    /// input means (`calibration.rs`), before the layers are packed: the bf16
    /// weights round so that their errors cancel on those means.
    pub(crate) fn calibrate(&mut self, means: &InputMeans, calibrate: fn(&mut ConvWeights, &[f64])) {
        for (spec, layer) in LAYERS.iter().zip(self.layers.iter_mut()) {
            if let Some(m) = means.of(spec.name) {
                calibrate(layer, m);
            }
        }
    }

    /// Prepares every layer for one kernel-table entry: enc0 quantised when
    /// the entry's signature tile is int8, then each layer packed into the
    /// layouts the entry's kernels read and the others freed (the SIMD
    /// entries keep one copy of the weights; the references keep HWIO).
    pub(crate) fn prepare(&mut self, kernels: &Kernels) {
        if let Some(quantise) = kernels.quantise_enc0 {
            self.enc0_int8 = Some(quantise(self.weights("enc0")));
        }
        if let Some(quantise) = kernels.quantise_enc1_3 {
            self.enc1_3_int8 = Some(Box::new(["enc1", "enc2", "enc3"].map(|n| quantise(self.weights(n)))));
        }
        for (spec, layer) in LAYERS.iter().zip(self.layers.iter_mut()) {
            let role = match spec.name {
                "enc0" => LayerRole::CostInput,
                "enc1" | "enc2" | "enc3" => LayerRole::SignatureTail,
                "out" => LayerRole::Output,
                _ => LayerRole::Hidden,
            };
            (kernels.prepare_weights)(layer, role);
        }
    }

    pub(crate) fn enc0_int8(&self) -> Option<&Enc0Int8> {
        self.enc0_int8.as_ref()
    }

    pub(crate) fn enc1_3_int8(&self) -> Option<&[Bytes1x1; 3]> {
        self.enc1_3_int8.as_deref()
    }

    /// Number of trained parameters (946,289 for FDSCS).
    pub fn parameter_count(&self) -> usize {
        self.layers.iter().map(|l| l.kh * l.kw * l.cin * l.cout + l.cout).sum()
    }
}

/// The default weights location: `$XDG_DATA_HOME/fdscs/bn600k.npz`, else
/// `$HOME/.local/share/fdscs/bn600k.npz`, else `./bn600k.npz`.
pub fn default_weights_path() -> PathBuf {
    let base = std::env::var_os("XDG_DATA_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| PathBuf::from(h).join(".local/share")));
    match base {
        Some(b) => b.join("fdscs").join("bn600k.npz"),
        None => PathBuf::from("bn600k.npz"),
    }
}

/// Finds the weights: an explicit path (must exist), then `FDSCS_WEIGHTS`, then the default location.
pub fn locate_weights(explicit: Option<&Path>) -> Result<PathBuf> {
    let mut searched = Vec::new();
    let candidates = explicit
        .map(Path::to_path_buf)
        .into_iter()
        .chain(std::env::var_os("FDSCS_WEIGHTS").filter(|v| !v.is_empty()).map(PathBuf::from))
        .chain(std::iter::once(default_weights_path()));
    for candidate in candidates {
        if candidate.exists() {
            return Ok(candidate);
        }
        searched.push(candidate);
        if explicit.is_some() {
            // An explicit path that does not exist is an error, not a hint to look elsewhere.
            break;
        }
    }
    Err(Error::WeightsNotFound { searched })
}
