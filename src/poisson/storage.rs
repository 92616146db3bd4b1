//! The solve's files in a job directory, and the resumable level-by-level driver over them.
//!
//! ```text
//! DIR/solve/state.json      params, store fingerprint, levels finished, their reports
//! DIR/solve/level-DD.coef   little-endian f64 coefficients of level DD, store order
//! ```
//!
//! After each level its coefficients are written (temporary name, then rename) and only then
//! is `state.json` replaced, so a killed solve restarts at the level it was in; a state whose
//! parameters or store fingerprint differ from the current ones is ignored (the solve starts
//! over). Matrix rows of levels too large for the memory budget live in memory-mapped scratch
//! files (`rows-DD.cols`, `rows-DD.vals`, removed after the level). This module does not
//! decide what is solved (that is `PoissonSolver`); it does not yet walk levels in Z-order
//! slabs, and per-node vectors (constraints, coefficients, topology) stay in memory.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::octree::OctreeStore;
use crate::poisson::{LevelReport, PoissonParams, PoissonSolver, Solution, TreeInput};

/// Version of the files above.
const STATE_VERSION: u32 = 1;

/// What `state.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolveState {
    pub version: u32,
    pub params: PoissonParams,
    /// Points and nodes per level of the store solved.
    pub point_count: u64,
    pub level_counts: Vec<u64>,
    /// Levels `0..levels_done` are solved and saved.
    pub levels_done: u8,
    pub reports: Vec<LevelReport>,
    /// The iso-value's bits (`f64::to_bits`, exact through JSON) once every level is solved.
    #[serde(default)]
    pub iso_bits: Option<u64>,
}

/// The solve's folder inside a job.
#[derive(Clone, Debug)]
pub struct SolveDir {
    root: PathBuf,
}

impl SolveDir {
    /// `job/solve/` (not created).
    pub fn in_job(job: &Path) -> SolveDir {
        SolveDir {
            root: job.join("solve"),
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `state.json`.
    pub fn state_path(&self) -> PathBuf {
        self.root.join("state.json")
    }

    /// The coefficient file of `depth`.
    pub fn level_path(&self, depth: u8) -> PathBuf {
        self.root.join(format!("level-{depth:02}.coef"))
    }

    /// The saved state, if there is a readable one.
    pub fn load_state(&self) -> Option<SolveState> {
        let bytes = std::fs::read(self.state_path()).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    /// Writes `state.json` atomically.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_state(&self, state: &SolveState) -> Result<()> {
        let path = self.state_path();
        let text = serde_json::to_vec_pretty(state)
            .map_err(|e| Error::format(&path, format!("cannot encode the solve state: {e}")))?;
        let mut file = AtomicFile::create(&path)?;
        file.write_all(&text)?;
        file.commit()
    }

    /// Writes the coefficients of `depth` atomically.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_level(&self, depth: u8, coefficients: &[f64]) -> Result<()> {
        let mut file = AtomicFile::create(&self.level_path(depth))?;
        let bytes: Vec<u8> = coefficients.iter().flat_map(|c| c.to_le_bytes()).collect();
        file.write_all(&bytes)?;
        file.commit()
    }

    /// Reads the coefficients of `depth`, expecting `count` of them.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read, `Error::Format` when its length is wrong.
    pub fn load_level(&self, depth: u8, count: usize) -> Result<Vec<f64>> {
        let path = self.level_path(depth);
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        if bytes.len() != count * 8 {
            return Err(Error::format(
                &path,
                format!(
                    "holds {} bytes, level {depth} needs {count} coefficients",
                    bytes.len()
                ),
            ));
        }
        Ok(bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunks of 8 bytes")))
            .collect())
    }
}

/// Solves the store of job `job`, resuming from the levels a previous run saved, saving each
/// level as it is finished; `on_level` sees each level's report (fresh or restored, flagged).
/// With a `memory` budget, a level whose rows would exceed half of it keeps them in a
/// memory-mapped scratch file in `DIR/solve/` instead of anonymous memory.
///
/// # Errors
/// `Error::Io`/`Error::Format` from the store or the solve files, and the errors of
/// [`crate::poisson::solve`].
pub fn solve_job(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
    mut on_level: impl FnMut(&LevelReport, bool),
) -> Result<Solution> {
    let store = OctreeStore::open(&job.join("octree"))?;
    let dir = SolveDir::in_job(job);
    std::fs::create_dir_all(dir.root()).map_err(|e| Error::io(dir.root(), e))?;
    let input = TreeInput::from_store(&store);
    let mut solver = PoissonSolver::new(&input, params)?;
    if let Some(budget) = memory {
        // Rows beyond half the budget go to scratch files beside the results.
        solver.set_row_scratch(dir.root(), budget / 2);
    }
    let mut state = SolveState {
        version: STATE_VERSION,
        params: params.clone(),
        point_count: store.point_count(),
        level_counts: (0..=store.depth())
            .map(|d| store.level(d).len() as u64)
            .collect(),
        levels_done: 0,
        reports: Vec::new(),
        iso_bits: None,
    };
    if let Some(saved) = dir.load_state() {
        if resumable(&saved, &state) {
            for (d, report) in saved
                .reports
                .iter()
                .take(usize::from(saved.levels_done))
                .enumerate()
            {
                let coefficients = dir.load_level(d as u8, solver.tree().len(d as u8))?;
                solver.restore_next_level(coefficients, report.clone())?;
                on_level(report, true);
                state.reports.push(report.clone());
                state.levels_done += 1;
            }
        }
    }
    while let Some(d) = solver.next_level() {
        let report = solver.solve_next_level()?;
        let coefficients = solver
            .level_solution(d)
            .expect("a level just solved has coefficients");
        dir.save_level(d, coefficients)?;
        state.levels_done = d + 1;
        state.reports.push(report.clone());
        dir.save_state(&state)?;
        on_level(&report, false);
    }
    let solution = solver.finish(&input);
    let iso_bits = Some(solution.iso_value().to_bits());
    if dir.load_state().map(|s| s.iso_bits) != Some(iso_bits) {
        state.iso_bits = iso_bits;
        dir.save_state(&state)?;
    }
    Ok(solution)
}

/// Loads the finished solve of job `job` for evaluation (extraction): the hierarchy, the saved
/// coefficients and the saved iso-value, without the solver's splatting, constraints or
/// rows. Gives the same `Solution` as [`solve_job`] on a finished job.
///
/// # Errors
/// `Error::Job` when the solve is missing, unfinished or made on another store;
/// `Error::Io`/`Error::Format` from the files.
pub fn load_solution(job: &Path) -> Result<Solution> {
    let store = OctreeStore::open(&job.join("octree"))?;
    let dir = SolveDir::in_job(job);
    let unfinished = |why: &str| Error::Job {
        path: job.to_path_buf(),
        message: format!("{why}; run `octosurf solve --job {}`", job.display()),
    };
    let state = dir
        .load_state()
        .ok_or_else(|| unfinished("the job has no readable solve state"))?;
    let counts: Vec<u64> = (0..=store.depth())
        .map(|d| store.level(d).len() as u64)
        .collect();
    if state.version != STATE_VERSION
        || state.point_count != store.point_count()
        || state.level_counts != counts
    {
        return Err(unfinished("the saved solve was made on another octree"));
    }
    if usize::from(state.levels_done) != counts.len() {
        return Err(unfinished("the solve is not finished"));
    }
    let input = TreeInput::from_store(&store);
    let tree = super::Hierarchy::build(&input.levels)?;
    let basis = super::bspline::Basis1d {
        degree: state.params.degree,
        boundary: state.params.boundary,
    };
    let elements = super::elements::Elements::new(basis, tree.depth());
    let coefficients = (0..=tree.depth())
        .map(|d| dir.load_level(d, tree.len(d)))
        .collect::<Result<Vec<_>>>()?;
    let mut solution = Solution {
        tree,
        elements,
        coefficients,
        iso: 0.0,
        reports: state.reports,
    };
    // A solve saved before the iso-value was recorded: compute it (same function, same bits).
    solution.iso = match state.iso_bits {
        Some(bits) => f64::from_bits(bits),
        None => super::iso_value(&solution, &input),
    };
    Ok(solution)
}

/// True when `saved` was made with the same parameters on the same store.
fn resumable(saved: &SolveState, now: &SolveState) -> bool {
    saved.version == now.version
        && saved.params == now.params
        && saved.point_count == now.point_count
        && saved.level_counts == now.level_counts
        && saved.reports.len() >= usize::from(saved.levels_done)
}

/// A growable array of plain records in a memory map of fixed capacity: anonymous memory,
/// or a (sparse) scratch file that is removed when the array is dropped. File-backed pages
/// are written back and evicted by the kernel, so a level's rows need not fit in RAM.
pub(crate) struct MappedVec<T: bytemuck::Pod> {
    map: memmap2::MmapMut,
    len: usize,
    capacity: usize,
    file: Option<PathBuf>,
    _records: std::marker::PhantomData<T>,
}

impl<T: bytemuck::Pod> MappedVec<T> {
    /// Room for `capacity` records, in `file` when given, else in anonymous memory.
    pub(crate) fn new(capacity: usize, file: Option<PathBuf>) -> Result<MappedVec<T>> {
        let bytes = (capacity.max(1)) * std::mem::size_of::<T>();
        let map = match &file {
            None => memmap2::MmapMut::map_anon(bytes)
                .map_err(|e| Error::io("anonymous memory map", e))?,
            Some(path) => {
                let f = std::fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .create(true)
                    .truncate(true)
                    .open(path)
                    .map_err(|e| Error::io(path, e))?;
                f.set_len(bytes as u64).map_err(|e| Error::io(path, e))?;
                // SAFETY: the file was just created by us with a name of our own inside the
                // job's solve folder (held under the job lock), and is mapped only here.
                unsafe { memmap2::MmapMut::map_mut(&f) }.map_err(|e| Error::io(path, e))?
            }
        };
        Ok(MappedVec {
            map,
            len: 0,
            capacity,
            file,
            _records: std::marker::PhantomData,
        })
    }

    /// Appends a record.
    ///
    /// # Panics
    /// When the capacity (an upper bound computed by the caller) is exceeded.
    pub(crate) fn push(&mut self, value: T) {
        assert!(self.len < self.capacity, "mapped array capacity exceeded");
        let size = std::mem::size_of::<T>();
        let slot = &mut self.map[self.len * size..(self.len + 1) * size];
        slot.copy_from_slice(bytemuck::bytes_of(&value));
        self.len += 1;
    }

    /// Number of records.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The records.
    pub(crate) fn as_slice(&self) -> &[T] {
        bytemuck::cast_slice(&self.map[..self.len * std::mem::size_of::<T>()])
    }
}

impl<T: bytemuck::Pod> Drop for MappedVec<T> {
    fn drop(&mut self) {
        if let Some(path) = &self.file {
            let _ = std::fs::remove_file(path);
        }
    }
}
