//! The solve's files in a job directory (the driver that solves over them is `driver`).
//!
//! ```text
//! DIR/solve/state.bin       params, store fingerprint, levels finished, their reports
//! DIR/solve/setup.bin       the set-up phase being worked on, while the solver sets up
//! DIR/solve/level-DD.coef   little-endian f64 coefficients of level DD, store order
//! DIR/solve/refined-DD.coef the same after the refinement passes (levels above full depth)
//! DIR/solve/slabs/          the slab tasks' files, assembled into the above (`slab`)
//! ```
//!
//! The refinement passes (`PoissonSolver::refine`) are one unit after the last level: their
//! levels are written as `refined-DD.coef` and only then does the state say `refined`; a
//! solve killed during them redoes them from the cascade's levels (the same bytes).
//!
//! After each level its coefficients are written (temporary name, then rename) and only then
//! is `state.bin` replaced, so a killed solve restarts at the level it was in; a state whose
//! parameters or store fingerprint differ from the current ones is ignored (the solve starts
//! over). The solver's set-up (the hierarchy, the splat, the constraints) is no unit: every
//! run that solves sets up again before its next level. While it sets up, `setup.bin` names
//! the phase it has entered (`SetupPhase`, written atomically at each, tied to the bytes of
//! the `state.bin` it works from, removed once the solver is set up), so that `octosurf info`
//! says where a killed solve stopped; nothing reads it to resume. Under a memory budget the
//! solver's big per-node arrays are scratch files in `DIR/solve/scratch/` (see `scratch`),
//! removed when the solve or the extraction that made them ends. This module does not decide
//! what is solved (that is `PoissonSolver`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::job::identity::{fnv1a, FNV_OFFSET};
use crate::job::state::StateKind;
use crate::job::JobDir;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::{LevelReport, PoissonParams, SetupPhase};

/// Version of the files above (3: the state in the job's one state format, `job::state`,
/// instead of `state.json`; 4: level reports with the bytes each level read and wrote).
pub(crate) const STATE_VERSION: u32 = 4;

/// The solve's state record (`job::state`).
pub const SOLVE_KIND: StateKind = StateKind {
    magic: *b"OCTSOLVE",
    version: STATE_VERSION,
    what: "solve state",
};

/// What `state.bin` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolveState {
    /// The state's version (also in its record's header).
    pub version: u32,
    /// The parameters of the solve.
    pub params: PoissonParams,
    /// Points and nodes per level of the store solved.
    pub point_count: u64,
    /// Nodes per level of the store solved.
    pub level_counts: Vec<u64>,
    /// Levels `0..levels_done` are solved and saved.
    pub levels_done: u8,
    /// The reports of the levels solved, in order.
    pub reports: Vec<LevelReport>,
    /// The iso-value's bits (`f64::to_bits`, exact through JSON) once every level is solved.
    #[serde(default)]
    pub iso_bits: Option<u64>,
    /// True once the refinement passes' levels are saved (`refined-DD.coef`).
    #[serde(default)]
    pub refined: bool,
}

/// The set-up marker's record (`job::state`).
pub(crate) const SETUP_KIND: StateKind = StateKind {
    magic: *b"OCTSETUP",
    version: 1,
    what: "solve set-up marker",
};

/// What `setup.bin` records while the solver sets up.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct SetupMarker {
    /// FNV-1a of the bytes of the `state.bin` the solve set up from: the marker says
    /// nothing beside another state (one a later solve or another build wrote).
    state: u64,
    /// The phase entered last.
    phase: SetupPhase,
}

/// FNV-1a of the bytes of the job's solve state, when it has one.
fn state_checksum(job: &JobDir) -> Option<u64> {
    std::fs::read(job.solve_state())
        .ok()
        .map(|bytes| fnv1a(FNV_OFFSET, &bytes))
}

/// The set-up phase the solve of `job` is in (running) or was killed in, when `setup.bin`
/// belongs to its current `state.bin`.
pub(crate) fn setup_phase(job: &JobDir) -> Option<SetupPhase> {
    let marker: SetupMarker = SETUP_KIND.read_ok(&job.solve_setup())?;
    (state_checksum(job) == Some(marker.state)).then_some(marker.phase)
}

/// The solve's folder inside a job.
#[derive(Clone, Debug)]
pub struct SolveDir {
    job: JobDir,
    root: PathBuf,
}

impl SolveDir {
    /// `job/solve/` (not created).
    pub fn in_job(job: &Path) -> SolveDir {
        let job = JobDir::new(job);
        SolveDir {
            root: job.solve_dir(),
            job,
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `state.bin`.
    pub fn state_path(&self) -> PathBuf {
        self.job.solve_state()
    }

    /// The coefficient file of `depth`.
    pub fn level_path(&self, depth: u8) -> PathBuf {
        self.job.solve_level(depth)
    }

    /// The coefficient file of `depth` after the refinement passes.
    pub fn refined_path(&self, depth: u8) -> PathBuf {
        self.job.solve_refined(depth)
    }

    /// The saved state, if there is a readable one of this build's version.
    pub fn load_state(&self) -> Option<SolveState> {
        SOLVE_KIND.read_ok(&self.state_path())
    }

    /// Writes `state.bin` atomically (flushed to stable storage).
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_state(&self, state: &SolveState) -> Result<()> {
        SOLVE_KIND.write(&self.state_path(), state, true)
    }

    /// FNV-1a of the bytes of `state.bin`, when there is one: what ties `setup.bin` to it.
    pub(crate) fn state_checksum(&self) -> Option<u64> {
        state_checksum(&self.job)
    }

    /// Records in `setup.bin` (atomically, not flushed: nothing resumes from it) that the
    /// solve setting up from the state of checksum `state` has entered `phase`.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub(crate) fn enter_setup(&self, state: u64, phase: SetupPhase) -> Result<()> {
        SETUP_KIND.write(
            &self.job.solve_setup(),
            &SetupMarker { state, phase },
            false,
        )
    }

    /// Removes `setup.bin`: the solver is set up.
    ///
    /// # Errors
    /// `Error::Io` when it is there and cannot be removed.
    pub(crate) fn end_setup(&self) -> Result<()> {
        let marker = self.job.solve_setup();
        match std::fs::remove_file(&marker) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(Error::io(&marker, e)),
        }
    }

    /// Writes the coefficients of `depth` atomically.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_level(&self, depth: u8, coefficients: &[f64]) -> Result<()> {
        self.save_coefficients(&self.level_path(depth), coefficients)
    }

    /// Writes the coefficients of `path` atomically.
    pub(crate) fn save_coefficients(&self, path: &Path, coefficients: &[f64]) -> Result<()> {
        let mut file = AtomicFile::create(path)?;
        for chunk in coefficients.chunks(1 << 16) {
            let bytes: Vec<u8> = chunk.iter().flat_map(|c| c.to_le_bytes()).collect();
            file.write_all(&bytes)?;
        }
        file.commit()
    }

    /// Reads the coefficients of `depth`, expecting `count` of them.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read, `Error::Format` when its length is wrong.
    pub fn load_level(&self, depth: u8, count: usize) -> Result<Vec<f64>> {
        Ok(self
            .load_level_in(depth, count, &Scratch::in_memory())?
            .to_vec())
    }

    /// As [`SolveDir::load_level`], into an array placed by `scratch`, read in pieces.
    ///
    /// # Errors
    /// As [`SolveDir::load_level`].
    pub(crate) fn load_level_in(
        &self,
        depth: u8,
        count: usize,
        scratch: &Scratch,
    ) -> Result<MappedVec<f64>> {
        self.load_coefficients(&self.level_path(depth), depth, count, scratch)
    }

    /// Reads the `count` coefficients of level `depth` from `path`.
    pub(crate) fn load_coefficients(
        &self,
        path: &Path,
        depth: u8,
        count: usize,
        scratch: &Scratch,
    ) -> Result<MappedVec<f64>> {
        use std::io::Read;
        let path = path.to_path_buf();
        let mut file = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
        let len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        if len != count as u64 * 8 {
            return Err(Error::format(
                &path,
                format!("holds {len} bytes, level {depth} needs {count} coefficients"),
            ));
        }
        let mut out: MappedVec<f64> = scratch.zeroed(count, "coefficients")?;
        let mut buf = vec![0u8; 8 << 16];
        for piece in out.chunks_mut(1 << 16) {
            let bytes = &mut buf[..piece.len() * 8];
            file.read_exact(bytes).map_err(|e| Error::io(&path, e))?;
            for (c, b) in piece.iter_mut().zip(bytes.chunks_exact(8)) {
                *c = f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
            }
        }
        Ok(out)
    }
}

/// Arrays of at least this share of the budget go to scratch files (so that the many
/// per-node arrays together stay well inside it).
pub(crate) const SCRATCH_SHARE: u64 = 64;

/// Advises the store's maps for reads in no order when the budget is small against the
/// read-ahead of the job's device (`memory::maps_read_at_random`); else leaves the kernel's
/// read-ahead to serve the passes that read the store in order.
pub(crate) fn advise_store(store: &crate::octree::OctreeStore, memory: Option<u64>) {
    let Some(budget) = memory else {
        return;
    };
    if crate::memory::maps_under_read_at_random(store.dir(), budget) {
        store.advise_random_access();
    }
}

/// The placement of a solve's per-node arrays under a `memory` budget: files in
/// `DIR/solve/scratch/` for every array of at least 1/64 of the budget.
pub(crate) fn scratch_for(dir: &SolveDir, memory: Option<u64>) -> Result<Scratch> {
    match memory {
        None => Ok(Scratch::in_memory()),
        Some(budget) => Scratch::files(&dir.job.solve_scratch(), budget / SCRATCH_SHARE),
    }
}
