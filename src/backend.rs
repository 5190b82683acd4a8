//! Backends: what runs a frame once the engine is built. The CPU backend
//! runs the pipeline (`pipeline.rs`) with one kernel-table entry on a thread
//! pool; the GPU backend (`gpu.rs`, feature `wgpu`) its own shaders.

use crate::error::{Error, Result};
use crate::frame::{Image, Outputs, Probing, StageTime};
use crate::model::Model;
use crate::pipeline::Pipeline;
use crate::workspace::{MapFormats, Workspace};
use fdscs_kernels::table::Kernels;

/// A backend: fills `outputs` from a validated pair, with the model the engine
/// prepared for it, and records its stage times in `profile` (cleared).
pub(crate) trait Executor: Send {
    fn run(
        &mut self,
        model: &Model,
        left: &Image,
        right: &Image,
        outputs: Outputs,
        profile: &mut Vec<StageTime>,
    ) -> Result<()>;

    /// The GPU adapter, for a GPU backend.
    fn gpu_adapter(&self) -> Option<&str> {
        None
    }

    /// The kernel tier that runs ("fp32", "amx", "gpu", …).
    fn tier(&self) -> &'static str;
}

/// The CPU backend: one kernel-table entry, a thread pool, and the workspace
/// of the last image size.
pub(crate) struct CpuBackend {
    kernels: Kernels,
    pool: rayon::ThreadPool,
    threads: usize,
    workspace: Option<Workspace>,
}

impl CpuBackend {
    pub fn new(kernels: Kernels, threads: usize) -> Result<CpuBackend> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fdscs-{i}"))
            .build()
            .map_err(|e| Error::InvalidArgument(format!("cannot start {threads} threads: {e}")))?;
        Ok(CpuBackend { kernels, pool, threads, workspace: None })
    }
}

impl Executor for CpuBackend {
    fn tier(&self) -> &'static str {
        self.kernels.tier
    }

    fn run(
        &mut self,
        model: &Model,
        left: &Image,
        right: &Image,
        outputs: Outputs,
        profile: &mut Vec<StageTime>,
    ) -> Result<()> {
        let reuse = self.workspace.as_ref().is_some_and(|ws| (ws.height, ws.width) == (left.height, left.width));
        if !reuse {
            self.workspace = None; // free the old size's buffers before allocating the new
            self.workspace = Some(Workspace::new(left.height, left.width, self.threads, &self.kernels));
        }
        let mut ws = self.workspace.take().expect("workspace");
        let Outputs { disparity, probe, confidence, .. } = outputs;
        let (probe, streamed_probe) = match probe {
            Probing::Off => (None, false),
            Probing::WholeMaps(p) => (Some(p), false),
            Probing::Streamed(p) => (Some(p), true),
        };
        let formats = MapFormats::default();
        let mut run = Pipeline { model, kernels: &self.kernels, profile, probe, streamed_probe, formats };
        self.pool.install(|| run.frame(&mut ws, left, right, disparity, confidence));
        if !reuse {
            // The kernels' per-thread scratch grew during this first frame; give
            // every worker the largest, so no later frame allocates.
            let reserve = self.kernels.reserve_scratch;
            self.pool.broadcast(|_| reserve());
        }
        self.workspace = Some(ws);
        Ok(())
    }
}
