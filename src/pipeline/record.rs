//! The records the pipeline itself keeps in a job, beside the stages' own: the assembly's
//! (`DIR/extract/assembly.bin`: which output the chunk files were last streamed into, from
//! which extraction state, and whether it finished), in the job's one state format.
//!
//! It records; the extraction driver (`pipeline::job`) decides when.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::dmc::job::fingerprint;

use crate::error::Result;
use crate::job::state::StateKind;
use crate::job::JobDir;

/// The assembly's record (`job::state`).
pub const ASSEMBLY_KIND: StateKind = StateKind {
    magic: *b"OCTASMBL",
    version: 1,
    what: "assembly record",
};

/// What `extract/assembly.bin` records.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AssemblyRecord {
    /// The output mesh.
    pub output: String,
    /// The fingerprint of the extraction state the chunk files belonged to.
    pub extract_fingerprint: u64,
    /// The output is complete and in place.
    pub finished: bool,
    /// Vertices written (0 until finished).
    pub vertices: u64,
    /// Triangles written (0 until finished).
    pub triangles: u64,
}

impl AssemblyRecord {
    /// The record in `job`, if there is a readable one.
    pub fn load(job: &JobDir) -> Option<AssemblyRecord> {
        ASSEMBLY_KIND.read_ok(&job.assembly_state())
    }

    /// Records that the chunk files of `job`'s current extraction state are being streamed
    /// into `output` (not finished yet).
    ///
    /// # Errors
    /// `Error::Io` when the record cannot be written.
    pub fn start(job: &JobDir, output: &Path) -> Result<AssemblyRecord> {
        let state = std::fs::read(job.extract_state()).unwrap_or_default();
        let record = AssemblyRecord {
            output: output.display().to_string(),
            extract_fingerprint: fingerprint(&state),
            finished: false,
            vertices: 0,
            triangles: 0,
        };
        record.save(job)?;
        Ok(record)
    }

    /// Records that the output is complete and in place with these counts.
    ///
    /// # Errors
    /// `Error::Io` when the record cannot be written.
    pub fn finish(mut self, job: &JobDir, vertices: u64, triangles: u64) -> Result<()> {
        self.finished = true;
        self.vertices = vertices;
        self.triangles = triangles;
        self.save(job)
    }

    /// Writes the record into `job`.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be written.
    pub fn save(&self, job: &JobDir) -> Result<()> {
        ASSEMBLY_KIND.write(&job.assembly_state(), self, false)
    }
}
