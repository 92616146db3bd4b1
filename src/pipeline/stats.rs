//! Measuring the stages of a run: wall time, CPU time, peak anonymous memory and peak
//! resident set, and bytes read from and written to storage, of each stage, saved in
//! `DIR/stats.json`.
//!
//! `stats.json` is one JSON object with an entry per writer (`"ingest"` from the ingest
//! itself, `"solve"` from [`crate::pipeline::Job::solve`], `"reconstruct"` from a whole run);
//! each writer replaces only its own entry, atomically (`JobDir::set_stats_entry`). This
//! file does not run stages.

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::memory::{self, IoCounters, PeakSampler};

/// A stage being measured.
pub struct StageMeter {
    name: &'static str,
    start: Instant,
    cpu_start: f64,
    io_start: IoCounters,
    releases_start: u64,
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
    /// Peak resident set (VmRSS: anonymous plus the touched pages of memory-mapped files,
    /// what `/usr/bin/time -f %M` reports) sampled during the stage.
    pub peak_resident_bytes: u64,
    /// Bytes the stage read from storage (`/proc/self/io` `read_bytes`: memory-map faults
    /// included, page-cache hits not).
    pub bytes_read: u64,
    /// Bytes the stage wrote to storage (`write_bytes`).
    pub bytes_written: u64,
    /// Times the resident-set bound released the mapped files' pages during the stage
    /// (`resident`): many mean the stage worked near its budget and faulted pages back in.
    pub resident_releases: u64,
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
            io_start: IoCounters::now(),
            releases_start: crate::resident::releases().releases,
            sampler: PeakSampler::start(Duration::from_millis(20)),
        }
    }

    /// Stops measuring.
    pub fn finish(self, already_done: bool, counts: serde_json::Value) -> StageStats {
        let io = IoCounters::now().since(self.io_start);
        let peaks = self.sampler.finish_peaks();
        StageStats {
            name: self.name,
            wall_seconds: self.start.elapsed().as_secs_f64(),
            cpu_seconds: memory::cpu_seconds() - self.cpu_start,
            peak_anonymous_bytes: peaks.anonymous,
            peak_resident_bytes: peaks.resident,
            bytes_read: io.read_bytes,
            bytes_written: io.write_bytes,
            resident_releases: crate::resident::releases().releases - self.releases_start,
            already_done,
            counts,
        }
    }
}
