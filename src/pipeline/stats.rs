//! Measuring the stages of a run: wall time, CPU time and peak anonymous memory of each
//! stage, saved in `DIR/stats.json`.
//!
//! `stats.json` is one JSON object with an entry per writer (`"ingest"` from the ingest
//! itself, `"solve"` from [`crate::pipeline::Job::solve`], `"reconstruct"` from a whole run);
//! each writer replaces only its own entry, atomically (`JobDir::set_stats_entry`). This
//! file does not run stages.

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::memory::{self, PeakSampler};

/// A stage being measured.
pub struct StageMeter {
    name: &'static str,
    start: Instant,
    cpu_start: f64,
    sampler: PeakSampler,
}

/// What one stage took.
#[derive(Clone, Debug, Serialize)]
pub struct StageStats {
    /// `normals`, `ingest`, `solve` or `extract`.
    pub name: &'static str,
    /// Wall seconds of the stage.
    pub wall_seconds: f64,
    /// User + system time of the whole process during the stage (all threads).
    pub cpu_seconds: f64,
    /// Peak anonymous resident memory (RssAnon) sampled during the stage.
    pub peak_anonymous_bytes: u64,
    /// True when the stage found its work already done in the job (a rerun).
    pub already_done: bool,
    /// Stage-specific counts (points, nodes, levels, vertices, triangles ...).
    pub counts: serde_json::Value,
}

impl StageMeter {
    /// Starts measuring stage `name`.
    pub fn start(name: &'static str) -> StageMeter {
        StageMeter {
            name,
            start: Instant::now(),
            cpu_start: memory::cpu_seconds(),
            sampler: PeakSampler::start(Duration::from_millis(20)),
        }
    }

    /// Stops measuring.
    pub fn finish(self, already_done: bool, counts: serde_json::Value) -> StageStats {
        StageStats {
            name: self.name,
            wall_seconds: self.start.elapsed().as_secs_f64(),
            cpu_seconds: memory::cpu_seconds() - self.cpu_start,
            peak_anonymous_bytes: self.sampler.finish(),
            already_done,
            counts,
        }
    }
}
