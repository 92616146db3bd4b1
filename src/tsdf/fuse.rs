//! Fusing a whole sequence: frame after frame, the touched blocks are checked out of the
//! block store, updated in parallel and checked back in; with a job directory, a checkpoint
//! every few frames makes the run resumable (frames already fused are not fused again).
//!
//! # Job files (`JOB/tsdf/`)
//! - `blocks.log`: the spill log (see `blocks`);
//! - `state.bin`: [`FuseState`] in the job's one state format (`job::state`: magic, version,
//!   checksum): what was fused with which options, and the log length at the last
//!   checkpoint. Written by write-then-rename after the log is synced. A state of another
//!   version (an older build's, or version 1's bare bincode record) or a damaged one is
//!   not trusted: the fusion starts again from the first frame, saying why.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::job::state::{StateKind, StateProblem};
use crate::job::{JobDir, JobLock};
use crate::tsdf::blocks::{self, BlockStore};
use crate::tsdf::frames::{self, ColorImage, DepthImage, Sequence};
use crate::tsdf::volume::{integrate_block, touched_blocks, FrameView, FusionParams};

/// Options for a fusion run.
#[derive(Clone, Debug)]
pub struct FuseOptions {
    /// The fusion's parameters.
    pub params: FusionParams,
    /// Overrides the layout's depth units per metre.
    pub depth_scale: Option<f64>,
    /// Memory for resident blocks, in bytes.
    pub memory: u64,
    /// Job directory for resumable runs.
    pub job: Option<PathBuf>,
    /// Fuse at most this many frames (from the first).
    pub max_frames: Option<usize>,
    /// Checkpoint every this many frames (job runs only).
    pub checkpoint_every: usize,
    /// Stop after fusing this many frames in this run (the job continues on the next run);
    /// not part of what a job is checked against.
    pub frame_budget: Option<usize>,
    /// Fuse per-voxel colour when the frames have colour images.
    pub color: bool,
}

impl FuseOptions {
    /// Defaults for a voxel size: the shared memory budget for blocks
    /// ([`crate::memory::default_budget`], as every stage's), no job, all frames, colour
    /// when there is some, a checkpoint every 25 frames.
    pub fn with_voxel(voxel: f64) -> FuseOptions {
        FuseOptions {
            params: FusionParams::with_voxel(voxel),
            depth_scale: None,
            memory: crate::memory::default_budget(),
            job: None,
            max_frames: None,
            checkpoint_every: 25,
            frame_budget: None,
            color: true,
        }
    }
}

impl Default for FuseOptions {
    /// [`FuseOptions::with_voxel`] of [`super::DEFAULT_VOXEL`].
    fn default() -> Self {
        FuseOptions::with_voxel(super::volume::DEFAULT_VOXEL)
    }
}

/// What a run did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FuseReport {
    /// Frames fused by this run.
    pub frames_fused: usize,
    /// True when every frame of the sequence is in the volume.
    pub complete: bool,
    /// Frames an earlier run had fused (skipped by this one).
    pub frames_skipped_resumed: usize,
    /// Voxel blocks in the volume.
    pub blocks: usize,
    /// Block writes to the spill log.
    pub blocks_spilled: u64,
    /// Block updates over all frames (blocks touched per frame, summed).
    pub block_updates: u64,
    /// True when colour was fused (and the blocks carry it).
    pub with_color: bool,
    /// Wall seconds of this run.
    pub seconds: f64,
}

/// The resumable state of a job's fusion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FuseState {
    /// What was fused: folder, frame count, options (a readable fingerprint).
    pub fingerprint: String,
    /// Frames fused so far.
    pub frames_done: usize,
    /// Bytes of the spill log that belong to those frames.
    pub log_len: u64,
}

/// The fusion's state record (version 2: in the job's state format; version 1 was a bare
/// bincode record starting `OCTTSDF1`).
const FUSE_KIND: StateKind = StateKind {
    magic: *b"OCTTSDF2",
    version: 2,
    what: "fusion state",
};

/// The first bytes of a version-1 state (an older build's).
const VERSION_1_MAGIC: &[u8; 8] = b"OCTTSDF1";

/// Fuses the frames of `sequence` and returns the volume's blocks.
///
/// # Errors
/// Unreadable frames (naming the file), a job made with other inputs or options, I/O errors
/// of the spill log.
pub fn fuse_sequence(
    sequence: &Sequence,
    options: &FuseOptions,
) -> Result<(BlockStore, FuseReport)> {
    let start = Instant::now();
    let with_color = options.color
        && !sequence.frames.is_empty()
        && sequence.frames.iter().all(|f| f.color.is_some());
    let budget_blocks = (options.memory / blocks::resident_bytes(with_color) as u64) as usize;
    let frame_total = options
        .max_frames
        .map_or(sequence.frames.len(), |m| m.min(sequence.frames.len()));
    let fingerprint = fingerprint(sequence, options, frame_total, with_color);
    // A job is driven by one process at a time: a second `fuse --job` would append to the
    // same spill log.
    let _lock = options.job.as_deref().map(lock_job).transpose()?;
    let (mut store, first_frame) = match &options.job {
        Some(job) => open_job(job, &fingerprint, with_color, budget_blocks)?,
        None => (BlockStore::temporary(None, with_color, budget_blocks)?, 0),
    };
    if first_frame > frame_total {
        let path = options.job.as_deref().map(state_path).unwrap_or_default();
        return Err(Error::format(
            path,
            format!("fusion state says {first_frame} frames done of {frame_total}"),
        ));
    }
    let depth_scale = options.depth_scale.unwrap_or(sequence.depth_scale);
    let bar = crate::progress::bar(frame_total as u64, "fuse");
    bar.set_position(first_frame as u64);
    let mut block_updates = 0u64;
    let last_frame = options
        .frame_budget
        .map_or(frame_total, |b| (first_frame + b).min(frame_total));
    // Frame i + 1 is decoded on its own thread while frame i is fused; decoding is exact, so
    // this overlap changes nothing in the result.
    std::thread::scope(|scope| -> Result<()> {
        let (sender, receiver) = std::sync::mpsc::sync_channel(1);
        let frames = &sequence.frames[first_frame..last_frame];
        scope.spawn(move || {
            for frame in frames {
                let decoded = decode_frame(frame, depth_scale, with_color);
                let failed = decoded.is_err();
                if sender.send(decoded).is_err() || failed {
                    break;
                }
            }
        });
        for (offset, decoded) in receiver.into_iter().enumerate() {
            let index = first_frame + offset;
            let (depth, color) = decoded?;
            let pose = sequence.frames[index].camera_to_world;
            let view = FrameView::new(&depth, color.as_ref(), sequence.intrinsics, pose);
            block_updates +=
                integrate_frame(&mut store, &view, &options.params, index as u64)? as u64;
            let done = index + 1;
            if let Some(job) = &options.job {
                if done % options.checkpoint_every.max(1) == 0 || done == frame_total {
                    checkpoint(job, &mut store, &fingerprint, done)?;
                }
            }
            bar.inc(1);
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    let report = FuseReport {
        frames_fused: last_frame - first_frame,
        complete: last_frame == frame_total,
        frames_skipped_resumed: first_frame,
        blocks: store.len(),
        blocks_spilled: store.spill_count(),
        block_updates,
        with_color,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((store, report))
}

/// Reads a frame's depth image and, when wanted, its colour image (which must have the depth
/// image's size: colour is looked up at the depth pixel).
fn decode_frame(
    frame: &frames::Frame,
    depth_scale: f64,
    with_color: bool,
) -> Result<(DepthImage, Option<ColorImage>)> {
    let depth = frames::read_depth_png(&frame.depth, depth_scale)?;
    let color = match (&frame.color, with_color) {
        (Some(path), true) => {
            let color = frames::read_color(path)?;
            if (color.width, color.height) != (depth.width, depth.height) {
                return Err(Error::format(
                    path,
                    format!(
                        "colour image is {}×{}, its depth image {}×{}",
                        color.width, color.height, depth.width, depth.height
                    ),
                ));
            }
            Some(color)
        }
        _ => None,
    };
    Ok((depth, color))
}

/// Fuses one frame into `store`: finds the touched blocks, updates them in parallel, checks
/// them back in stamped with `stamp` (the frame's number, for eviction order). Returns the
/// number of blocks touched.
///
/// # Errors
/// `Error::Io` when the spill log fails.
pub fn integrate_frame(
    store: &mut BlockStore,
    view: &FrameView<'_>,
    params: &FusionParams,
    stamp: u64,
) -> Result<usize> {
    let keys = touched_blocks(view, params);
    let mut checked_out = store.checkout(&keys, stamp)?;
    checked_out.par_iter_mut().for_each(|(key, block)| {
        integrate_block(*key, block, view, params);
    });
    store.checkin(checked_out, stamp)?;
    Ok(keys.len())
}

fn fingerprint(
    sequence: &Sequence,
    options: &FuseOptions,
    frames: usize,
    with_color: bool,
) -> String {
    let first = sequence
        .frames
        .first()
        .map(|f| f.depth.display().to_string());
    format!(
        "layout={:?} frames={frames} first={first:?} voxel={} truncation={} max_depth={} max_weight={} depth_scale={:?} color={with_color}",
        sequence.layout,
        options.params.voxel,
        options.params.truncation,
        options.params.max_depth,
        options.params.max_weight,
        options.depth_scale,
    )
}

fn state_path(job: &Path) -> PathBuf {
    JobDir::new(job).tsdf_state()
}

/// Creates the job folder when missing and takes its lock (exclusive, as every stage that
/// writes a job's shared state).
fn lock_job(job: &Path) -> Result<JobLock> {
    std::fs::create_dir_all(job).map_err(|e| Error::io(job, e))?;
    JobDir::new(job).lock()
}

fn open_job(
    job: &Path,
    fingerprint: &str,
    with_color: bool,
    budget: usize,
) -> Result<(BlockStore, usize)> {
    let paths = JobDir::new(job);
    let dir = paths.tsdf_dir();
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let log = paths.tsdf_blocks();
    let path = state_path(job);
    let state: FuseState = match FUSE_KIND.read(&path) {
        Ok(state) => state,
        Err(problem) => {
            if problem != StateProblem::Missing {
                log::warn!(
                    "{}: fusing again from the first frame",
                    describe_state_problem(&path, &problem)
                );
            }
            return Ok((BlockStore::open_log(&log, 0, with_color, budget)?, 0));
        }
    };
    if state.fingerprint != fingerprint {
        return Err(Error::Job {
            path: job.to_path_buf(),
            message: format!(
                "was fused with other inputs or options:\n  job:  {}\n  now:  {fingerprint}\n(use a new job folder, or delete {})",
                state.fingerprint,
                dir.display()
            ),
        });
    }
    let store = BlockStore::open_log(&log, state.log_len, with_color, budget)?;
    Ok((store, state.frames_done))
}

fn checkpoint(
    job: &Path,
    store: &mut BlockStore,
    fingerprint: &str,
    frames_done: usize,
) -> Result<()> {
    let log_len = store.flush()?;
    let state = FuseState {
        fingerprint: fingerprint.to_string(),
        frames_done,
        log_len,
    };
    FUSE_KIND.write(&state_path(job), &state, true)
}

/// The message for a state that cannot be used: an older build's (version 1) by name.
fn describe_state_problem(path: &Path, problem: &StateProblem) -> String {
    let version_1 = std::fs::read(path).is_ok_and(|b| b.starts_with(VERSION_1_MAGIC));
    if version_1 {
        return format!(
            "{}: a fusion state of version 1, written by an older build (this build reads \
             version {})",
            path.display(),
            FUSE_KIND.version
        );
    }
    FUSE_KIND.describe(path, problem)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint is read back as written; an older build's state (version 1, a bare
    /// bincode record) or a damaged one makes the fusion start again from the first frame.
    #[test]
    fn a_state_of_another_version_restarts_the_fusion() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = dir.path();
        let (mut store, first) = open_job(job, "inputs A", false, 16).expect("open");
        assert_eq!(first, 0);
        checkpoint(job, &mut store, "inputs A", 7).expect("checkpoint");
        drop(store);
        assert_eq!(open_job(job, "inputs A", false, 16).expect("open").1, 7);
        match open_job(job, "inputs B", false, 16) {
            Err(other) => assert!(other.to_string().contains("other inputs"), "{other}"),
            Ok(_) => panic!("a job of other inputs was opened"),
        }

        let mut old = VERSION_1_MAGIC.to_vec();
        old.extend_from_slice(&[1, 8, b'i', b'n', b'p', b'u', b't', b's', b' ', b'A', 7, 0]);
        std::fs::write(state_path(job), &old).expect("write");
        assert!(
            describe_state_problem(&state_path(job), &StateProblem::Missing)
                .contains("version 1, written by an older build")
        );
        assert_eq!(open_job(job, "inputs A", false, 16).expect("open").1, 0);
        std::fs::write(state_path(job), b"OCTTSDF2 damaged").expect("write");
        assert_eq!(open_job(job, "inputs A", false, 16).expect("open").1, 0);
    }
}
