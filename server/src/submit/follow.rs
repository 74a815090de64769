//! Following a sweep until it is completed or cancelled: an indicatif bar over runs
//! done / total with the state counts and the server's ETA on a terminal, a log line
//! per change otherwise.

use super::report;
use crate::console;
use indicatif::{ProgressBar, ProgressStyle};
use raftsweep_api::Client;
use raftsweep_api::types::{SweepState, SweepView};
use std::time::Duration;

/// How often the sweep is read.
pub const POLL_EVERY: Duration = Duration::from_secs(1);

/// Polls sweep `id` until it is completed or cancelled; its last view.
///
/// The bar's position is the count of finished runs, so that it and the state counts
/// beside it agree; rejected: the server's `progress`, which also credits running runs
/// by their simulated time. A failed poll is logged and retried: the server is this
/// process, and if it stopped, the caller stops this too.
pub async fn follow(client: &Client, id: i64, runs: u64) -> SweepView {
    let bar = ProgressBar::new(runs);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:20} {pos}/{len} runs · {wide_msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let plain = bar.is_hidden();
    if !plain {
        console::show_bar(&bar);
        bar.enable_steady_tick(Duration::from_millis(200));
    }
    let mut last_line = String::new();
    let mut tick = tokio::time::interval(POLL_EVERY);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let sweep = match client.sweep(id).await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(sweep_id = id, error = %e, "cannot read the sweep's progress; retrying");
                continue;
            }
        };
        let done = matches!(sweep.state, SweepState::Completed | SweepState::Cancelled);
        if plain {
            let line = report::progress_line(&sweep);
            if line != last_line {
                tracing::info!("{line}");
                last_line = line;
            }
        } else {
            bar.set_length(sweep.runs);
            bar.set_position(sweep.counts.finished());
            bar.set_message(report::progress_message(&sweep));
        }
        if done {
            console::clear_bar();
            return sweep;
        }
    }
}
