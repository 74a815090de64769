//! What a run reports to whoever runs it: the CLI writes files and a progress bar, a
//! service worker streams samples, checkpoints and cancels between steps.

use crate::checkpoint::Checkpoint;
use crate::cut::CutMesh;
use crate::observables::Sample;
use std::ops::ControlFlow;

/// Receives what a run produces.
pub trait RunObserver: Send {
    /// One row of the time series, at each output time.
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()>;
    /// A snapshot of c and μ (nodal P1) and the velocity (at the cut points of Γ_h,
    /// in µm/s; empty for `ch`) at a requested time.
    fn snapshot(
        &mut self,
        _t_s: f64,
        _cut: &CutMesh,
        _c: &[f64],
        _mu: &[f64],
        _velocity_um_s: &[nalgebra::Vector3<f64>],
    ) -> anyhow::Result<()> {
        Ok(())
    }
    /// Called after every accepted step; `Break` stops the run (cooperative cancel).
    fn progress(&mut self, _t_s: f64, _dt_s: f64, _steps: u64) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Asked between time steps: whether to take a [`Checkpoint`] now.
    fn checkpoint_due(&mut self, _t_s: f64) -> bool {
        false
    }
    /// Whether a run stopped by `progress` hands over a checkpoint before it returns
    /// `Cancelled` (a worker giving a run back keeps its progress).
    fn checkpoint_on_stop(&self) -> bool {
        false
    }
    /// Receives a checkpoint; every sample before it has been passed to `sample`.
    fn checkpoint(&mut self, _checkpoint: Checkpoint) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Collects samples in memory (tests, benchmarks).
#[derive(Default)]
pub struct Collect {
    pub samples: Vec<Sample>,
}

impl RunObserver for Collect {
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()> {
        self.samples.push(sample.clone());
        Ok(())
    }
}
