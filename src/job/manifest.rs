//! The job manifest: the options a job was made with, its inputs' identities and the state of
//! the ingest, stored as `DIR/manifest.bin` in the job's one state format (`job::state`:
//! magic, format version, payload length, bincode payload, FNV-1a checksum of the payload). It is replaced atomically (write, then rename) after
//! every completed unit of work, so a killed process leaves the last consistent state.
//!
//! It records; it does not run anything (the stages do, e.g. `crate::ingest`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::core::Aabb;
use crate::error::{Error, Result};
use crate::job::identity::InputIdentity;
use crate::job::state::{StateKind, StateProblem};

/// Magic bytes at the start of `manifest.bin`.
pub const MANIFEST_MAGIC: [u8; 8] = *b"OCTJOB\0\0";
/// Version of the manifest's payload; bumped on any change to the types below.
/// (2: `JobOptions::confidence`, `InputScan::zero_weights` and `InputScan::weighted`.)
pub const MANIFEST_VERSION: u32 = 2;

/// Everything a job knows about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Options that decide the job's outputs.
    pub options: JobOptions,
    /// The inputs, in order (a point's source index is its input's position here).
    pub inputs: Vec<InputIdentity>,
    /// The ingest stage.
    pub ingest: IngestState,
}

/// Options that decide a job's outputs (resources such as memory and threads do not).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobOptions {
    /// Finest octree depth.
    pub depth: u8,
    /// Where each point's sample weight comes from (`--confidence`).
    pub confidence: Confidence,
}

/// Where a point's sample weight comes from (`--confidence auto|none|PROPERTY`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Confidence {
    /// A float vertex property named `confidence` when an input has one (estimated normals
    /// always do), else weight 1.
    #[default]
    Auto,
    /// Every point weighs 1.
    None,
    /// This property of every input (an input without it is refused).
    Property(String),
}

impl Confidence {
    /// Parses `auto`, `none` or a property name.
    ///
    /// # Errors
    /// An empty name.
    pub fn parse(text: &str) -> std::result::Result<Confidence, String> {
        match text {
            "" => Err("expected auto, none or a vertex property name".into()),
            "auto" => Ok(Confidence::Auto),
            "none" => Ok(Confidence::None),
            name => Ok(Confidence::Property(name.to_string())),
        }
    }
}

impl std::fmt::Display for Confidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Confidence::Auto => write!(f, "auto"),
            Confidence::None => write!(f, "none"),
            Confidence::Property(name) => write!(f, "{name}"),
        }
    }
}

/// Progress of the ingest stage, unit by unit.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IngestState {
    /// Pass 1, one unit per input: counts and bounds, `None` until scanned.
    pub scans: Vec<Option<InputScan>>,
    /// Pass 2: sorted runs spilled so far.
    pub spill: SpillState,
    /// Pass 3: the merge into the point columns and per-level sample nodes.
    pub merge: MergeState,
    /// Pass 4, one unit per level: the level file with its neighbour closure is written.
    pub levels_done: Vec<bool>,
    /// The store's header is written and the store is in place.
    pub finished: bool,
    /// Wall seconds spent over all runs so far.
    pub wall_seconds: f64,
    /// CPU seconds spent over all runs so far.
    pub cpu_seconds: f64,
    /// Largest peak anonymous memory of any run so far, in bytes.
    pub peak_rss_anon: u64,
}

/// What pass 1 found in one input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputScan {
    /// Points read.
    pub points: u64,
    /// Points with a NaN or infinite coordinate (dropped).
    pub bad_positions: u64,
    /// Points with a finite position but a zero-length or non-finite normal (dropped).
    pub bad_normals: u64,
    /// Points otherwise valid whose weight is zero (below `octree::record::MIN_WEIGHT`;
    /// dropped).
    pub zero_weights: u64,
    /// Some kept point has a weight other than exactly 1 (the store is then weighted).
    pub weighted: bool,
    /// Bounding box of the kept points.
    pub bounds: Aabb,
}

impl InputScan {
    /// Points kept.
    pub fn kept(&self) -> u64 {
        self.points - self.bad_positions - self.bad_normals - self.zero_weights
    }
}

/// Pass 2's progress: the runs written and where in the inputs the next one starts.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpillState {
    /// Kept points in each run written, in order.
    pub runs: Vec<u64>,
    /// Input the next run starts in.
    pub input: u32,
    /// Points of that input (kept or not) already consumed.
    pub consumed: u64,
    /// All inputs are spilled.
    pub done: bool,
}

/// Pass 3's progress.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MergeState {
    /// The last checkpoint of an unfinished merge.
    pub checkpoint: Option<MergeCheckpoint>,
    /// The merge is complete.
    pub done: bool,
}

/// Everything needed to continue a merge: after `points` output points, run `r` had been
/// read up to `cursors[r]`, level `d`'s sample file held `samples[d]` records, and the nodes
/// still open (not yet written) per level were `open[d]` (raw `NodeRecord` bytes).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MergeCheckpoint {
    /// Points written to the columns.
    pub points: u64,
    /// Records read from each run.
    pub cursors: Vec<u64>,
    /// Records written to each level's sample file.
    pub samples: Vec<u64>,
    /// Each level's node still being summed, as raw `NodeRecord` bytes.
    pub open: Vec<Option<Vec<u8>>>,
}

/// The manifest's record in the job's one state format (`job::state`).
pub const MANIFEST_KIND: StateKind = StateKind {
    magic: MANIFEST_MAGIC,
    version: MANIFEST_VERSION,
    what: "job manifest",
};

impl Manifest {
    /// Reads and checks `path`.
    ///
    /// # Errors
    /// `Error::Io` when unreadable; `Error::Job` for a bad magic, another version, a bad
    /// checksum or a payload that does not decode.
    pub fn load(path: &Path) -> Result<Manifest> {
        MANIFEST_KIND.read(path).map_err(|problem| match problem {
            StateProblem::Missing => Error::io(
                path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no job manifest"),
            ),
            StateProblem::OtherVersion(version) => Error::Job {
                path: path.to_path_buf(),
                message: format!(
                    "manifest version {version}, this build reads version {MANIFEST_VERSION}: \
                     the job was made by another build; ingest it again from the start"
                ),
            },
            StateProblem::Damaged(why) => Error::Job {
                path: path.to_path_buf(),
                message: format!("manifest.bin {why}"),
            },
        })
    }

    /// Writes the manifest to `path` atomically.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be written or renamed.
    pub fn save(&self, path: &Path) -> Result<()> {
        // A killed process leaves either the old or the new manifest (the page cache
        // survives it). Only `save_synced` also survives a power loss.
        MANIFEST_KIND.write(path, self, false)
    }

    /// Like [`Manifest::save`], and flushes the new manifest and its folder to stable
    /// storage before returning (for the state that publishes a finished stage).
    ///
    /// # Errors
    /// As [`Manifest::save`], and `Error::Io` when the file or folder cannot be synced.
    pub fn save_synced(&self, path: &Path) -> Result<()> {
        MANIFEST_KIND.write(path, self, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_round_trips_and_detects_corruption() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("manifest.bin");
        let mut m = Manifest {
            options: JobOptions {
                depth: 9,
                confidence: Confidence::Property("quality".into()),
            },
            inputs: vec![InputIdentity::of_name("synthetic:sphere:10")],
            ingest: IngestState::default(),
        };
        m.ingest.spill.runs = vec![3, 4];
        m.save(&path).expect("save");
        assert_eq!(Manifest::load(&path).expect("load"), m);
        let mut bytes = std::fs::read(&path).expect("read");
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x40;
        std::fs::write(&path, &bytes).expect("write");
        let err = Manifest::load(&path).expect_err("corrupt");
        assert!(err.to_string().contains("checksum"), "{err}");
        bytes.truncate(10);
        std::fs::write(&path, &bytes).expect("write");
        assert!(Manifest::load(&path).is_err());
    }
}
