//! How far a job has come, stage by stage and unit by unit: the normals (one unit per input),
//! the ingest (scans, runs, the merge's points, levels), the solve (levels, the refinement
//! passes), the extraction (chunks), the component tasks (chunks) and the assembly, read from
//! each stage's state record (`job::state`) and the files its units leave. For a job no
//! process holds, the first stage in progress names where a killed run stopped.
//!
//! It only reads; it never changes a job.

use std::path::Path;

use serde::Serialize;

use crate::dmc::dual_grid::DualGrid;
use crate::dmc::job::{fingerprint, ComponentsState, ExtractState, COMPONENTS_KIND, EXTRACT_KIND};
use crate::job::layout::chunk_files;
use crate::job::manifest::{IngestState, Manifest};
use crate::job::state::StateProblem;
use crate::job::JobDir;
use crate::normals::pipeline::NormalsState;
use crate::octree::flush::FlushState;
use crate::octree::OctreeStore;
use crate::pipeline::record::AssemblyRecord;
use crate::poisson::storage::{SolveState, SOLVE_KIND};

pub use crate::progress::Stage;

/// Where a stage stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageState {
    /// Nothing of it is done.
    NotStarted,
    /// Not needed for this job (no input without normals, no trimming asked for).
    NotNeeded,
    /// Some of its units are done.
    InProgress,
    /// Every unit is done.
    Done,
    /// Its files belong to other inputs, options or an older build: it is done again.
    Stale,
}

/// One stage's progress.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageProgress {
    /// The stage.
    pub stage: Stage,
    /// Where it stands.
    pub state: StageState,
    /// What its units are (`input`, `level`, `chunk`, `point`, ...).
    pub unit: &'static str,
    /// Units done.
    pub done: u64,
    /// Units in all, when known.
    pub total: Option<u64>,
    /// The next unit to do (where a killed run stopped), e.g. `level 7`.
    pub next: Option<String>,
    /// The step before the next unit the stage is in (running) or a killed run stopped in,
    /// when the stage records one: the solve's set-up, e.g. `the set-up, phase 4 of 6:
    /// splatting the normals`.
    pub phase: Option<String>,
    /// The state in words, one line.
    pub detail: String,
}

impl StageProgress {
    fn new(stage: Stage, state: StageState, unit: &'static str, detail: String) -> Self {
        StageProgress {
            stage,
            state,
            unit,
            done: 0,
            total: None,
            next: None,
            phase: None,
            detail,
        }
    }

    /// In `phase` before its next unit: said in the detail too.
    fn in_phase(mut self, phase: String) -> Self {
        self.detail = format!("{}; in {phase}", self.detail);
        self.phase = Some(phase);
        self
    }

    fn counted(mut self, done: u64, total: Option<u64>, next: Option<String>) -> Self {
        self.done = done;
        self.total = total;
        self.next = next;
        self
    }
}

/// Every stage's progress and who drives the job.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JobStatus {
    /// The process holding the job's lock (it is running now), if any.
    pub running: Option<u32>,
    /// The stages, in pipeline order.
    pub stages: Vec<StageProgress>,
}

impl JobStatus {
    /// The stage in progress and its next unit: where the job is (when running) or where a
    /// killed run stopped. A running job whose stage has recorded no unit yet is in the first
    /// stage that is neither done nor needless.
    pub fn current(&self) -> Option<&StageProgress> {
        let in_progress = self
            .stages
            .iter()
            .find(|s| s.state == StageState::InProgress);
        match (in_progress, self.running) {
            (Some(stage), _) => Some(stage),
            (None, Some(_)) => self
                .stages
                .iter()
                .find(|s| !matches!(s.state, StageState::Done | StageState::NotNeeded)),
            (None, None) => None,
        }
    }

    /// The progress of `stage`.
    pub fn stage(&self, stage: Stage) -> Option<&StageProgress> {
        self.stages.iter().find(|s| s.stage == stage)
    }

    /// One line: running or stopped, in which stage, at which unit; `None` when the job is
    /// not running and no stage is in progress.
    pub fn summary(&self) -> Option<String> {
        let Some(current) = self.current() else {
            if let Some(pid) = self.running {
                return Some(format!("running (process {pid})"));
            }
            return self.stopped_between_stages();
        };
        let mut at = current
            .next
            .as_ref()
            .map_or_else(String::new, |n| format!(" at {n}"));
        if let Some(phase) = &current.phase {
            at = format!("{at}, in {phase}");
        }
        Some(match self.running {
            Some(pid) => format!("running (process {pid}) in {}{at}", current.stage),
            None => format!(
                "stopped in {}{at} (no process holds the job; run it again to continue)",
                current.stage
            ),
        })
    }
}

impl JobStatus {
    /// For a job no process holds with no stage in progress: the next stage to run and the
    /// last one done, unless the job is finished (or holds nothing at all).
    fn stopped_between_stages(&self) -> Option<String> {
        // The normals stage is "not started" only while the folder holds neither its
        // record nor a manifest: nothing of a job at all.
        if self.stages.first().map(|s| s.state) == Some(StageState::NotStarted) {
            return None;
        }
        let next = self
            .stages
            .iter()
            .position(|s| !matches!(s.state, StageState::Done | StageState::NotNeeded))?;
        let last = self.stages[..next]
            .iter()
            .rposition(|s| s.state == StageState::Done);
        let stage = &self.stages[next];
        // The unit the next stage starts at, when it is known before it begins.
        let from = stage
            .next
            .as_ref()
            .map_or_else(String::new, |n| format!(", from {n}"));
        Some(match last {
            Some(last) => format!(
                "stopped after {}; {} is next{from}",
                self.stages[last].stage, stage.stage
            ),
            None => format!("stopped before {} began{from}", stage.stage),
        })
    }
}

/// The progress of every stage of the job in `dir`.
pub fn status(dir: &Path) -> JobStatus {
    let job = JobDir::new(dir);
    let manifest = Manifest::load(&job.manifest()).ok();
    let ingest = ingest_progress(&job, manifest.as_ref());
    let store = (ingest.state == StageState::Done)
        .then(|| OctreeStore::open(&job.store()).ok())
        .flatten();
    let normals = normals_progress(dir, manifest.is_some());
    let solve = solve_progress(&job, store.as_ref());
    let extract_state = (solve.state == StageState::Done)
        .then(|| EXTRACT_KIND.read_ok::<ExtractState>(&job.extract_state()))
        .flatten();
    // The units of the extraction and the component tasks: the occupied chunks.
    let chunks: Vec<u64> = match (&store, &extract_state) {
        (Some(store), Some(state)) if state.finest == store.depth() => {
            DualGrid::new(store).occupied_chunks(state.options.chunk_depth)
        }
        _ => Vec::new(),
    };
    let extract = extract_progress(&job, solve.state, extract_state.as_ref(), &chunks);
    let components = components_progress(&job, extract_state.as_ref(), &chunks);
    let assembly = assembly_progress(&job, extract.state);
    JobStatus {
        running: job.holder(),
        stages: vec![normals, ingest, solve, extract, components, assembly],
    }
}

fn normals_progress(job: &Path, ingest_started: bool) -> StageProgress {
    let Some(state) = NormalsState::load(job) else {
        return if ingest_started {
            StageProgress::new(
                Stage::Normals,
                StageState::NotNeeded,
                "input",
                "not needed (the inputs' own normals are used)".into(),
            )
        } else {
            StageProgress::new(
                Stage::Normals,
                StageState::NotStarted,
                "input",
                "not started".into(),
            )
        };
    };
    let units: Vec<(usize, &crate::normals::pipeline::NormalsUnit)> = state
        .inputs
        .iter()
        .enumerate()
        .filter(|(_, u)| u.companion.is_some())
        .collect();
    let total = units.len() as u64;
    let done = units.iter().filter(|(_, u)| u.done).count() as u64;
    let next = units
        .iter()
        .find(|(_, u)| !u.done)
        .map(|(i, u)| format!("input {i} ({})", u.input));
    let (state, detail) = if done == total {
        (
            StageState::Done,
            format!(
                "done ({total} of {} inputs given estimated normals)",
                state.inputs.len()
            ),
        )
    } else {
        (
            StageState::InProgress,
            format!("{done} of {total} companions estimated"),
        )
    };
    StageProgress::new(Stage::Normals, state, "input", detail).counted(done, Some(total), next)
}

fn ingest_progress(job: &JobDir, manifest: Option<&Manifest>) -> StageProgress {
    let new = |state, detail: String| StageProgress::new(Stage::Ingest, state, "level", detail);
    let tasks = crate::ingest::task_progress(job);
    let Some(m) = manifest else {
        if job.exists() {
            let why = Manifest::load(&job.manifest())
                .err()
                .map_or_else(String::new, |e| e.to_string());
            return new(StageState::Stale, format!("unreadable manifest: {why}"));
        }
        if let Some(tasks) = &tasks {
            // Tasks ran but no finish yet (tasks never write the manifest).
            let (done, total) = tasks.runs.map_or(tasks.scans, |(d, t)| (d, Some(t)));
            let unit = if tasks.runs.is_some() { "run" } else { "input" };
            return StageProgress::new(
                Stage::Ingest,
                StageState::InProgress,
                unit,
                ingest_tasks_detail(tasks),
            )
            .counted(done, total, Some(ingest_tasks_next(tasks)));
        }
        return new(StageState::NotStarted, "not started".into());
    };
    let s = &m.ingest;
    if s.finished {
        let store = job.store();
        if let FlushState::Stale { reason } = crate::octree::flush::state(&store) {
            return new(
                StageState::Stale,
                format!("lost in a restart ({reason}): run ingest again to rebuild the store"),
            );
        }
        if let Some(version) = crate::octree::store::outdated_version(&store) {
            return new(
                StageState::Stale,
                format!(
                    "done by an older build (store format {version}; this build reads {}): \
                     run ingest again to rebuild the store",
                    crate::octree::store::STORE_VERSION
                ),
            );
        }
        let levels = s.levels_done.len() as u64;
        return new(StageState::Done, "done".into()).counted(levels, Some(levels), None);
    }
    let mut progress = ingest_in_progress(s);
    if let Some(tasks) = tasks.filter(|_| !s.spill.done) {
        progress.state = StageState::InProgress;
        progress.detail = format!("{}; {}", progress.detail, ingest_tasks_detail(&tasks));
        if progress.next.is_none() {
            progress.next = Some(ingest_tasks_next(&tasks));
        }
    }
    progress
}

/// The ingest tasks' files in words: how many saved of how many, and the missing ones with
/// the task that makes each (the first few).
fn ingest_tasks_detail(tasks: &crate::ingest::tasks::TaskProgress) -> String {
    let named = |missing: &[String]| {
        const SHOWN: usize = 4;
        let mut words = missing[..missing.len().min(SHOWN)].join(", ");
        if missing.len() > SHOWN {
            words += &format!(" and {} more", missing.len() - SHOWN);
        }
        words
    };
    let (scanned, inputs) = tasks.scans;
    let mut detail = match inputs {
        Some(n) => format!("scan tasks: {scanned} of {n} inputs scanned"),
        None => format!("scan tasks: {scanned} inputs scanned"),
    };
    if !tasks.missing_scans.is_empty() {
        detail += &format!(", missing {}", named(&tasks.missing_scans));
    }
    if let Some((saved, pieces)) = tasks.runs {
        detail += &format!("; spill tasks: {saved} of {pieces} runs saved");
        if !tasks.missing_runs.is_empty() {
            detail += &format!(", missing {}", named(&tasks.missing_runs));
        }
    }
    if let Some((saved, n)) = tasks.merge_parts {
        detail += &format!("; merge tasks: {saved} of {n} parts saved");
    }
    if let Some((finished, n)) = tasks.closure_tasks {
        detail += &format!("; closure tasks: {finished} of {n} finished");
    }
    detail
}

/// The ingest tasks' next unit, where `info` says they stopped: the first missing scan file
/// (with the task that makes it), else the spill tasks, else the first missing run, else the
/// finish.
fn ingest_tasks_next(tasks: &crate::ingest::tasks::TaskProgress) -> String {
    if let Some(scan) = tasks.missing_scans.first() {
        return scan.clone();
    }
    if tasks.runs.is_none() {
        return "the spill tasks".into();
    }
    match tasks.missing_runs.first() {
        Some(run) => run.clone(),
        None => "the finish (an ingest, not as a task)".into(),
    }
}

/// An unfinished ingest's phase, its units and the next one.
fn ingest_in_progress(s: &IngestState) -> StageProgress {
    let scanned = s.scans.iter().filter(|x| x.is_some()).count();
    let inputs = s.scans.len();
    let progress = |unit, detail: String| {
        StageProgress::new(Stage::Ingest, StageState::InProgress, unit, detail)
    };
    if scanned < inputs {
        if scanned == 0 && s.spill.runs.is_empty() {
            return StageProgress::new(
                Stage::Ingest,
                StageState::NotStarted,
                "input",
                "not started".into(),
            )
            .counted(0, Some(inputs as u64), None);
        }
        let next = s.scans.iter().position(Option::is_none).unwrap_or(scanned);
        return progress("input", format!("scanning ({scanned} of {inputs} inputs)")).counted(
            scanned as u64,
            Some(inputs as u64),
            Some(format!("the scan of input {next}")),
        );
    }
    if !s.spill.done {
        let runs = s.spill.runs.len() as u64;
        return progress("run", format!("spilling ({runs} runs written)")).counted(
            runs,
            None,
            Some(format!(
                "run {runs} (input {}, from its point {})",
                s.spill.input, s.spill.consumed
            )),
        );
    }
    if !s.merge.done {
        let at = s.merge.checkpoint.as_ref().map_or(0, |c| c.points);
        let total: u64 = s.spill.runs.iter().sum();
        return progress("point", format!("merging ({at} of {total} points)")).counted(
            at,
            Some(total),
            Some(format!("the merge from point {at}")),
        );
    }
    let levels = s.levels_done.len();
    let done = s.levels_done.iter().filter(|&&d| d).count();
    let next = s.levels_done.iter().position(|&d| !d);
    progress("level", format!("writing levels ({done} of {levels})")).counted(
        done as u64,
        Some(levels as u64),
        Some(next.map_or_else(|| "the store's header".into(), |d| format!("level {d}"))),
    )
}

fn solve_progress(job: &JobDir, store: Option<&OctreeStore>) -> StageProgress {
    let new = |state, detail: String| StageProgress::new(Stage::Solve, state, "level", detail);
    let state: SolveState = match SOLVE_KIND.read(&job.solve_state()) {
        Ok(state) => state,
        Err(StateProblem::Missing) if job.legacy_solve_state().is_file() => {
            return new(
                StageState::Stale,
                "made by an older build (solve/state.json): solving again redoes it".into(),
            )
        }
        Err(StateProblem::Missing) => return slab_progress(job, store),
        Err(problem) => {
            return new(
                StageState::Stale,
                format!(
                    "{}: solving again redoes it",
                    SOLVE_KIND.describe(&job.solve_state(), &problem)
                ),
            )
        }
    };
    if let Some(store) = store {
        let counts: Vec<u64> = (0..=store.depth())
            .map(|d| store.level(d).len() as u64)
            .collect();
        if state.point_count != store.point_count() || state.level_counts != counts {
            return new(
                StageState::Stale,
                "made on another octree: solving again redoes it".into(),
            );
        }
    } else {
        return new(
            StageState::Stale,
            "the octree it was made on is not there: ingest, then solve again".into(),
        );
    }
    let levels = state.level_counts.len() as u64;
    let refines = state.params.refine_passes > 0 && u64::from(state.params.full_depth) + 1 < levels;
    let total = levels + u64::from(refines);
    let done = u64::from(state.levels_done) + u64::from(refines && state.refined);
    let next = if u64::from(state.levels_done) < levels {
        Some(format!("level {}", state.levels_done))
    } else if refines && !state.refined {
        Some("the refinement passes".into())
    } else if state.iso_bits.is_none() {
        Some("the iso-value".into())
    } else {
        None
    };
    match (&next, state.iso_bits) {
        (None, Some(bits)) => new(
            StageState::Done,
            format!(
                "done ({levels} levels, iso-value {:.6})",
                f64::from_bits(bits)
            ),
        )
        .counted(done, Some(total), None),
        _ => {
            let progress = new(
                StageState::InProgress,
                format!("{} of {levels} levels solved", state.levels_done),
            )
            .counted(done, Some(total), next);
            // A solve not finished sets up again before its next unit (`poisson::storage`).
            match crate::poisson::storage::setup_phase(job) {
                Some(phase) => progress.in_phase(phase.to_string()),
                None => progress,
            }
        }
    }
}

/// A solve with no state yet: its slab tasks' progress (`poisson::slab`) when the job holds
/// some of their files (or their folder: the coarse step was killed before it saved), else
/// a solve whose first unit is level 0: begun when its folder is there (a solve makes it,
/// then writes its state: one killed in between left no record), not started otherwise.
fn slab_progress(job: &JobDir, store: Option<&OctreeStore>) -> StageProgress {
    let progress = |state, detail: String| StageProgress::new(Stage::Solve, state, "slab", detail);
    let Some((saved, tasks)) = crate::poisson::slab::tasks_saved(job) else {
        if job.solve_coarse().is_file() {
            return progress(
                StageState::InProgress,
                "slab tasks: the coarse levels are solved, no slab saved yet".into(),
            )
            .counted(0, None, Some("the slab tasks".into()));
        }
        if job.solve_slabs_dir().is_dir() {
            return progress(
                StageState::InProgress,
                "slab tasks: begun, the coarse levels not saved yet".into(),
            )
            .counted(0, None, Some("the coarse levels (coarse.bin)".into()));
        }
        let levels = store.map(|s| u64::from(s.depth()) + 1);
        let first = Some("level 0".to_string());
        if job.solve_dir().is_dir() {
            return StageProgress::new(
                Stage::Solve,
                StageState::InProgress,
                "level",
                "begun, no level solved yet".into(),
            )
            .counted(0, levels, first);
        }
        return StageProgress::new(
            Stage::Solve,
            StageState::NotStarted,
            "level",
            "not started".into(),
        )
        .counted(0, levels, first);
    };
    let next = (0..tasks).find(|&k| !job.solve_slab(k, tasks).is_file());
    progress(
        StageState::InProgress,
        format!(
            "slab tasks: {saved} of {tasks} slabs saved in {}; a solve, not as a task, \
             assembles them once all are",
            job.solve_slabs_dir().display()
        ),
    )
    .counted(
        saved as u64,
        Some(u64::from(tasks)),
        Some(next.map_or_else(
            || "the assembly of the slabs (a solve, not as a task)".into(),
            |k| format!("slab task {k}"),
        )),
    )
}

/// The fingerprint extraction states record of the job's solve (its state file's bytes).
pub(crate) fn solve_fingerprint(job: &JobDir) -> Option<u64> {
    std::fs::read(job.solve_state())
        .ok()
        .map(|b| fingerprint(&b))
}

fn extract_progress(
    job: &JobDir,
    solve: StageState,
    state: Option<&ExtractState>,
    chunks: &[u64],
) -> StageProgress {
    let new = |state, detail: String| StageProgress::new(Stage::Extract, state, "chunk", detail);
    let Some(state) = state else {
        if solve == StageState::Done && job.extract_state().is_file() {
            return new(
                StageState::Stale,
                "its state is unreadable or of another build: extracting again redoes it".into(),
            );
        }
        if job.extract_state().is_file() || job.legacy_extract_state().is_file() {
            return new(
                StageState::Stale,
                "made from a solve that is not there or not finished: extracting again \
                 redoes it"
                    .into(),
            );
        }
        return new(StageState::NotStarted, "not started".into());
    };
    if solve_fingerprint(job) != Some(state.field_fingerprint) {
        return new(
            StageState::Stale,
            "made from another solve: extracting again redoes it".into(),
        );
    }
    let total = chunks.len() as u64;
    let files = chunk_files(&job.extract_dir(), "part");
    let (done, next) = count_units(&files, chunks);
    let detail = format!(
        "{done} of {total} chunks contoured (chunk depth {})",
        state.options.chunk_depth
    );
    let state = if done == total {
        StageState::Done
    } else {
        StageState::InProgress
    };
    new(state, detail).counted(done, Some(total), next.map(|k| format!("chunk {k}")))
}

/// How many of `chunks` (increasing) have a file among `files` (increasing), and the first
/// that has none.
fn count_units(files: &[u64], chunks: &[u64]) -> (u64, Option<u64>) {
    let done = chunks
        .iter()
        .filter(|k| files.binary_search(k).is_ok())
        .count();
    let first_missing = chunks
        .iter()
        .copied()
        .find(|k| files.binary_search(k).is_err());
    (done as u64, first_missing)
}

fn components_progress(
    job: &JobDir,
    extract: Option<&ExtractState>,
    chunks: &[u64],
) -> StageProgress {
    let new = |state, detail: String| StageProgress::new(Stage::Components, state, "chunk", detail);
    let Some(state) = COMPONENTS_KIND.read_ok::<ComponentsState>(&job.components_state()) else {
        return new(
            StageState::NotNeeded,
            "not asked for (only with trimming or small-component removal)".into(),
        );
    };
    if Some(&state.extract) != extract {
        return new(
            StageState::Stale,
            "made from other chunk files: the next trimmed extraction redoes it".into(),
        );
    }
    let total = chunks.len() as u64;
    let files = chunk_files(&job.components_dir(), "comp");
    let (done, next) = count_units(&files, chunks);
    let threshold = state.threshold.map_or_else(
        || "no density threshold".into(),
        |t| format!("density threshold {t}"),
    );
    let detail = format!("{done} of {total} chunks' components found ({threshold})");
    let state = if done == total {
        StageState::Done
    } else {
        StageState::InProgress
    };
    new(state, detail).counted(done, Some(total), next.map(|k| format!("chunk {k}")))
}

fn assembly_progress(job: &JobDir, extract: StageState) -> StageProgress {
    let new = |state, detail: String| StageProgress::new(Stage::Assembly, state, "output", detail);
    if let Some((saved, tasks)) = crate::dmc::pieces::pieces_saved(job) {
        return new(
            StageState::InProgress,
            format!(
                "{saved} of {tasks} assembly tasks' pieces saved (an extraction, not as a task, \
                 streams them into its output once all are)"
            ),
        )
        .counted(saved as u64, Some(tasks), None);
    }
    let Some(record) = AssemblyRecord::load(job) else {
        return new(StageState::NotStarted, "not started".into());
    };
    let current = std::fs::read(job.extract_state())
        .ok()
        .map(|b| fingerprint(&b));
    if extract != StageState::Done || current != Some(record.extract_fingerprint) {
        return new(
            StageState::Stale,
            format!(
                "{} was assembled from other chunk files: extracting again redoes it",
                record.output
            ),
        );
    }
    if record.finished {
        new(
            StageState::Done,
            format!(
                "done: {} vertices, {} triangles into {}",
                record.vertices, record.triangles, record.output
            ),
        )
        .counted(1, Some(1), None)
    } else {
        new(
            StageState::InProgress,
            format!(
                "writing {} did not finish (the output is not in place)",
                record.output
            ),
        )
        .counted(0, Some(1), Some(record.output.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ingest::Confidence;
    use crate::io::WriteOptions;
    use crate::normals::pipeline::{NormalsUnit, NORMALS_KIND};
    use crate::pipeline::params::ExtractParams;
    use crate::poisson::PoissonParams;

    #[test]
    fn units_are_counted_and_the_first_gap_named() {
        let chunks: Vec<u64> = (0..8).collect();
        assert_eq!(count_units(&[0, 1, 2, 4, 9], &chunks), (4, Some(3)));
        assert_eq!(count_units(&[0, 1, 2], &[0, 1, 2]), (3, None));
        assert_eq!(count_units(&[], &[0, 1]), (0, Some(0)));
        // A sparse list: only the occupied chunks count, stray files do not.
        assert_eq!(count_units(&[3, 5, 64, 70], &[3, 64, 512]), (2, Some(512)));
    }

    #[test]
    fn an_empty_folder_has_every_stage_not_started() {
        let dir = tempfile::tempdir().expect("tempdir");
        let status = status(dir.path());
        assert_eq!(status.running, None);
        assert_eq!(status.stages.len(), Stage::ALL.len());
        for (s, stage) in status.stages.iter().zip(Stage::ALL) {
            assert_eq!(s.stage, stage);
            assert_ne!(s.state, StageState::InProgress, "{s:?}");
        }
        assert_eq!(status.summary(), None);
    }

    const CONTINUE: &str = "(no process holds the job; run it again to continue)";

    /// A small solved job (8000 points on a sphere, depth 5).
    fn solved_job(dir: &Path) -> crate::Job {
        let job = crate::Job::create(&dir.join("job"))
            .expect("job")
            .with_memory(256 << 20);
        job.ingest(&["synthetic:sphere:8000".into()], 5, &Confidence::default())
            .expect("ingest");
        job.solve(&PoissonParams::default()).expect("solve");
        job
    }

    /// A solve killed after its third level leaves a state saying three levels are done and
    /// their coefficient files; a contouring killed midway leaves some chunk files. Both are
    /// made here exactly (no timing): the status names the unit each stopped before, and a
    /// rerun continues from there to the bytes of an uninterrupted run.
    #[test]
    fn a_killed_solve_or_extraction_is_named_at_its_unit_and_a_rerun_continues() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = solved_job(dir.path());
        let paths = JobDir::new(job.path());
        let extract = ExtractParams::default();
        let out = dir.path().join("whole.ply");
        job.extract_to(&extract, &out, &WriteOptions::default())
            .expect("extract");
        let whole = std::fs::read(&out).expect("mesh");

        let mut state: SolveState = SOLVE_KIND.read(&paths.solve_state()).expect("state");
        state.levels_done = 3;
        state.reports.truncate(3);
        state.iso_bits = None;
        SOLVE_KIND
            .write(&paths.solve_state(), &state, false)
            .expect("write");
        for d in 3..6 {
            std::fs::remove_file(paths.solve_level(d)).expect("remove a level");
        }
        let killed = status(job.path());
        let solve = killed.stage(Stage::Solve).expect("solve");
        assert_eq!(
            (solve.state, solve.next.as_deref()),
            (StageState::InProgress, Some("level 3"))
        );
        assert_eq!(
            killed.summary(),
            Some(format!("stopped in solve at level 3 {CONTINUE}"))
        );
        // The chunk files belong to the finished solve's state, not to this one.
        assert_eq!(
            killed.stage(Stage::Extract).map(|s| s.state),
            Some(StageState::Stale)
        );
        let job = crate::Job::open(job.path())
            .expect("job")
            .with_memory(256 << 20);
        let resumed = job.solve(&PoissonParams::default()).expect("resumed");
        assert_eq!(resumed.levels_resumed, 3);
        let again = dir.path().join("again.ply");
        job.extract_to(&extract, &again, &WriteOptions::default())
            .expect("extract");
        assert!(std::fs::read(&again).expect("mesh") == whole);

        // Only the occupied chunks have files; take three of them away.
        let chunks = chunk_files(&paths.extract_dir(), "part");
        assert!(chunks.len() >= 6, "only {} chunks", chunks.len());
        let removed = [chunks[1], chunks[3], chunks[chunks.len() - 1]];
        for k in removed {
            std::fs::remove_file(paths.chunk_part(k)).expect("remove a chunk file");
        }
        std::fs::remove_file(paths.assembly_state()).expect("remove the assembly record");
        let killed = status(job.path());
        let stage = killed.stage(Stage::Extract).expect("extract");
        assert_eq!(stage.state, StageState::InProgress);
        assert_eq!(
            (stage.done, stage.total),
            (chunks.len() as u64 - 3, Some(chunks.len() as u64))
        );
        assert_eq!(
            killed.summary(),
            Some(format!(
                "stopped in extract at chunk {} {CONTINUE}",
                removed[0]
            ))
        );
        job.extract_to(&extract, &again, &WriteOptions::default())
            .expect("extract");
        assert!(std::fs::read(&again).expect("mesh") == whole);
        let done = status(job.path());
        assert_eq!(
            done.stage(Stage::Assembly).map(|s| s.state),
            Some(StageState::Done)
        );
        assert_eq!(done.summary(), None);
    }

    /// A job killed while the normals stage estimated its inputs' normals has no manifest
    /// yet; its status still names the input it stopped at.
    #[test]
    fn a_job_stopped_in_the_normals_stage_is_named_at_its_input() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = JobDir::new(&dir.path().join("job"));
        let unit = |input: &str, companion: Option<&str>, done| NormalsUnit {
            input: input.into(),
            companion: companion.map(Into::into),
            done,
        };
        let state = NormalsState {
            inputs: vec![
                unit("a.ply", Some("normals/input-000.ply"), true),
                unit("b.ply", None, true),
                unit("c.ply", Some("normals/input-002.ply"), false),
            ],
        };
        std::fs::create_dir_all(job.normals_dir()).expect("folder");
        NORMALS_KIND
            .write(&job.normals_state(), &state, false)
            .expect("write");
        let status = status(job.root());
        let normals = status.stage(Stage::Normals).expect("normals");
        assert_eq!((normals.done, normals.total), (1, Some(2)));
        assert_eq!(
            status.summary(),
            Some(format!("stopped in normals at input 2 (c.ply) {CONTINUE}"))
        );
    }
}
