//! The bridge between the solver thread and the async side of a run.
//!
//! The solver runs on a blocking thread and calls [`ChannelObserver`]: each sample goes
//! into a channel, numbered in call order from the first output index of the attempt
//! (0, or the checkpoint's sample count when it resumes); after each accepted time step
//! the observer records progress in [`RunShared`] and returns `Break` once the async
//! side has asked the run to stop, so cancellation is cooperative and happens between
//! time steps. Checkpoints, taken every `checkpoint_every` of wall time and when the
//! run is stopped, go into the same channel behind the samples before them, and so do
//! snapshots: at each of the run's snapshot times the VTU file and the field rendered
//! to a PNG (colour bar, time label) as `raftsweep-sim render` draws it.

use raftsweep_api::types::{Progress, SampleRecord};
use raftsweep_solver::checkpoint::Checkpoint;
use raftsweep_solver::observables::Sample;
use raftsweep_solver::run::RunObserver;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedSender;

/// State shared by the solver thread and the async side of one run.
#[derive(Debug, Default)]
pub struct RunShared {
    stop: AtomicBool,
    /// Simulated time reached, as `f64::to_bits`.
    t_s_bits: AtomicU64,
    steps: AtomicU64,
}

impl RunShared {
    /// Asks the solver to stop after its current time step.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    pub fn is_stop_requested(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }

    /// Simulated time reached so far (s).
    pub fn t_s(&self) -> f64 {
        f64::from_bits(self.t_s_bits.load(Ordering::Relaxed))
    }

    /// Accepted time steps so far.
    pub fn steps(&self) -> u64 {
        self.steps.load(Ordering::Relaxed)
    }

    fn record(&self, t_s: f64, steps: u64) {
        self.t_s_bits.store(t_s.to_bits(), Ordering::Relaxed);
        self.steps.store(steps, Ordering::Relaxed);
    }

    /// Progress as a heartbeat carries it; `started` is when the lease was taken.
    pub fn progress(&self, t_final_s: f64, started: Instant) -> Progress {
        Progress {
            t_s: self.t_s(),
            t_final_s,
            steps: self.steps(),
            wall_s: started.elapsed().as_secs_f64(),
        }
    }
}

/// What the solver thread hands to the async side, in order.
#[derive(Debug)]
pub enum RunEvent {
    Sample(SampleRecord),
    Checkpoint(EncodedCheckpoint),
    Snapshot(EncodedSnapshot),
}

/// A snapshot's two files.
#[derive(Debug)]
pub struct EncodedSnapshot {
    /// The position in the run's `snapshot_times_s`.
    pub index: u32,
    pub t_s: f64,
    pub vtu: Vec<u8>,
    /// The rendered field; `None` when rendering failed (the VTU still goes up).
    pub png: Option<Vec<u8>>,
}

/// Side of the rendered snapshot in pixels: enough for a run page and a slide.
pub const SNAPSHOT_PIXELS: u32 = 640;

impl EncodedSnapshot {
    /// The snapshot at `t_s` (index `index`) of the fields on Γ_h, written as the
    /// solver's VTU and rendered from it.
    pub fn encode(
        index: u32,
        t_s: f64,
        cut: &raftsweep_solver::cut::CutMesh,
        c: &[f64],
        mu: &[f64],
        velocity_um_s: &[nalgebra::Vector3<f64>],
    ) -> anyhow::Result<Self> {
        let vectors: &[(&str, &[nalgebra::Vector3<f64>])] = if velocity_um_s.is_empty() {
            &[]
        } else {
            &[("u", velocity_um_s)]
        };
        let mut vtu = Vec::new();
        raftsweep_solver::io::vtk::write_surface(&mut vtu, cut, &[("c", c), ("mu", mu)], vectors)?;
        let png = render(&vtu, t_s);
        if let Err(e) = &png {
            tracing::warn!(t_s, error = %e, "the snapshot could not be rendered; only its VTU is uploaded");
        }
        Ok(Self {
            index,
            t_s,
            vtu,
            png: png.ok(),
        })
    }
}

/// The VTU rendered as `raftsweep-sim render` renders it, at [`SNAPSHOT_PIXELS`].
fn render(vtu: &[u8], t_s: f64) -> anyhow::Result<Vec<u8>> {
    use raftsweep_viz::render::{RenderOptions, render};
    let text = std::str::from_utf8(vtu)?;
    let snap = raftsweep_viz::vtu::parse(text).map_err(anyhow::Error::msg)?;
    let opts = RenderOptions {
        size: SNAPSHOT_PIXELS,
        time_s: Some(t_s),
        ..RenderOptions::default()
    };
    let rendered = render(&snap, &opts).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(rendered.image.encode_png()?)
}

/// A checkpoint's bytes and where it stands.
#[derive(Debug)]
pub struct EncodedCheckpoint {
    pub bytes: Vec<u8>,
    pub t_s: f64,
    /// Samples before it.
    pub outputs: u32,
}

/// A [`RunObserver`] that forwards samples and checkpoints to a channel and watches a
/// stop flag.
pub struct ChannelObserver {
    events: UnboundedSender<RunEvent>,
    shared: Arc<RunShared>,
    next_index: u32,
    checkpoint_every: Option<Duration>,
    last_checkpoint: Instant,
    /// The run's snapshot times (a snapshot's index is its position here).
    snapshot_times: Vec<f64>,
}

impl ChannelObserver {
    pub fn new(events: UnboundedSender<RunEvent>, shared: Arc<RunShared>) -> Self {
        Self {
            events,
            shared,
            next_index: 0,
            checkpoint_every: None,
            last_checkpoint: Instant::now(),
            snapshot_times: Vec::new(),
        }
    }

    /// Sends a snapshot at each of `times` (the run's `snapshot_times_s`).
    pub fn with_snapshots(mut self, times: Vec<f64>) -> Self {
        self.snapshot_times = times;
        self
    }

    /// Numbers the next samples from `index` on (an attempt resuming from a
    /// checkpoint starts at its sample count; one that falls back to t = 0 at 0).
    pub fn number_from(&mut self, index: u32) {
        self.next_index = index;
    }

    /// Takes a checkpoint every `every` of wall time, and one when the run is stopped.
    pub fn with_checkpoints(mut self, every: Option<Duration>) -> Self {
        self.checkpoint_every = every;
        self
    }

    fn send(&self, event: RunEvent) -> anyhow::Result<()> {
        self.events
            .send(event)
            .map_err(|_| anyhow::anyhow!("the sample channel is closed (run abandoned)"))
    }
}

impl RunObserver for ChannelObserver {
    fn sample(&mut self, sample: &Sample) -> anyhow::Result<()> {
        self.send(RunEvent::Sample(SampleRecord {
            output_index: self.next_index,
            sample: sample.clone(),
        }))?;
        self.next_index += 1;
        Ok(())
    }

    fn snapshot(
        &mut self,
        t_s: f64,
        cut: &raftsweep_solver::cut::CutMesh,
        c: &[f64],
        mu: &[f64],
        velocity_um_s: &[nalgebra::Vector3<f64>],
    ) -> anyhow::Result<()> {
        let Some(index) = self.snapshot_times.iter().position(|&t| t == t_s) else {
            return Ok(());
        };
        let snap = EncodedSnapshot::encode(index as u32, t_s, cut, c, mu, velocity_um_s)?;
        self.send(RunEvent::Snapshot(snap))
    }

    fn checkpoint_due(&mut self, _t_s: f64) -> bool {
        self.checkpoint_every
            .is_some_and(|every| self.last_checkpoint.elapsed() >= every)
    }

    fn checkpoint_on_stop(&self) -> bool {
        self.checkpoint_every.is_some()
    }

    fn checkpoint(&mut self, checkpoint: Checkpoint) -> anyhow::Result<()> {
        self.last_checkpoint = Instant::now();
        let outputs = u32::try_from(checkpoint.outputs_written())?;
        if outputs != self.next_index {
            anyhow::bail!(
                "checkpoint after {outputs} samples, but {} were numbered",
                self.next_index
            );
        }
        let bytes = checkpoint.to_bytes()?;
        self.send(RunEvent::Checkpoint(EncodedCheckpoint {
            bytes,
            t_s: checkpoint.t_s(),
            outputs,
        }))
    }

    fn progress(&mut self, t_s: f64, _dt_s: f64, steps: u64) -> ControlFlow<()> {
        self.shared.record(t_s, steps);
        if self.shared.is_stop_requested() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use raftsweep_solver::config::RunConfig;
    use raftsweep_solver::run::{RunError, run};
    use tokio::sync::mpsc;

    fn tiny() -> RunConfig {
        RunConfig {
            level: 3,
            t_final_s: 0.05,
            output_every_s: 0.01,
            seed: 7,
            threads: Some(1),
            ..RunConfig::default()
        }
    }

    #[test]
    fn samples_are_numbered_in_call_order_and_progress_is_recorded() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let shared = Arc::new(RunShared::default());
        let mut obs = ChannelObserver::new(tx, shared.clone());
        let summary = run(&tiny(), &mut obs).unwrap();
        drop(obs);
        let mut records = Vec::new();
        while let Ok(RunEvent::Sample(r)) = rx.try_recv() {
            records.push(r);
        }
        assert_eq!(records.len(), summary.outputs);
        assert_eq!(records.len(), 6);
        for (i, r) in records.iter().enumerate() {
            assert_eq!(r.output_index as usize, i);
        }
        assert_eq!(records.last().unwrap().sample.t_s, 0.05);
        assert_eq!(shared.t_s(), 0.05);
        assert_eq!(shared.steps(), summary.steps);
    }

    #[test]
    fn a_snapshot_time_sends_the_vtu_and_its_rendering_behind_the_samples_before_it() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let mut config = tiny();
        config.snapshot_times_s = vec![0.02, 0.05];
        let mut obs = ChannelObserver::new(tx, Arc::new(RunShared::default()))
            .with_snapshots(config.snapshot_times_s.clone());
        run(&config, &mut obs).unwrap();
        drop(obs);
        let mut order = Vec::new();
        while let Ok(event) = rx.try_recv() {
            match event {
                RunEvent::Sample(r) => order.push(format!("sample {}", r.sample.t_s)),
                RunEvent::Snapshot(s) => {
                    let text = std::str::from_utf8(&s.vtu).unwrap();
                    assert!(text.contains("<VTKFile type=\"UnstructuredGrid\""));
                    assert!(text.contains("Name=\"c\"") && text.contains("Name=\"mu\""));
                    let png = s.png.expect("rendered");
                    let info = png::Decoder::new(std::io::Cursor::new(png))
                        .read_info()
                        .unwrap()
                        .info()
                        .clone();
                    assert_eq!(
                        (info.width, info.height),
                        (SNAPSHOT_PIXELS, SNAPSHOT_PIXELS)
                    );
                    order.push(format!("snapshot {} at {}", s.index, s.t_s));
                }
                RunEvent::Checkpoint(_) => {}
            }
        }
        let at = |x: &str| order.iter().position(|o| o == x).unwrap();
        assert!(at("sample 0.02") < at("snapshot 0 at 0.02"), "{order:?}");
        assert!(at("snapshot 0 at 0.02") < at("sample 0.03"), "{order:?}");
        assert!(
            order.contains(&"snapshot 1 at 0.05".to_string()),
            "{order:?}"
        );
    }

    #[test]
    fn a_stop_request_cancels_the_run_between_time_steps() {
        let (tx, _rx) = mpsc::unbounded_channel();
        let shared = Arc::new(RunShared::default());
        shared.request_stop();
        let mut obs = ChannelObserver::new(tx, shared.clone());
        let err = run(&tiny(), &mut obs).unwrap_err();
        assert!(matches!(err, RunError::Cancelled { .. }), "{err:?}");
        // The flag is read after the first accepted step.
        assert_eq!(shared.steps(), 1);
    }

    #[test]
    fn a_closed_channel_is_an_output_error() {
        let (tx, rx) = mpsc::unbounded_channel();
        drop(rx);
        let mut obs = ChannelObserver::new(tx, Arc::new(RunShared::default()));
        let err = run(&tiny(), &mut obs).unwrap_err();
        assert!(matches!(err, RunError::Output(_)), "{err:?}");
    }

    #[test]
    fn progress_carries_the_final_time_and_wall_clock() {
        let shared = RunShared::default();
        shared.record(1.5, 42);
        let p = shared.progress(10.0, Instant::now());
        assert_eq!((p.t_s, p.t_final_s, p.steps), (1.5, 10.0, 42));
        assert!(p.wall_s >= 0.0);
    }
}
