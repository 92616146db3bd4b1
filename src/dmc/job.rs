//! The resumable extraction in a job directory: one file per finished chunk, chunks as
//! independent tasks, and the streamed assembly of the chunk files into a mesh output.
//!
//! ```text
//! DIR/extract/state.bin           options, chunking, fingerprint of the solve
//! DIR/extract/chunk-KKKKKKK.part  the `ChunkPart` of chunk K (header, checksum, columns)
//! DIR/extract/components/state.bin             what the component files depend on
//! DIR/extract/components/chunk-KKKKKKK.comp    chunk K's `ChunkComponents` (trimming)
//! ```
//!
//! A chunk file is written under a temporary name and renamed, so it is either complete or
//! absent; a killed extraction redoes only the chunks without a file. Every file is checked
//! (magic, length, checksum, chunk index, columns) before it is used: a damaged one is
//! recomputed, never used. A state whose options or solve fingerprint differ from the
//! current ones makes the chunk files stale: they are removed and the extraction starts over.
//! Chunks are independent, so tasks `K mod N` may run in separate processes against one
//! shared job directory (cluster array jobs), and a last run assembles. Trimming adds a second
//! kind of task, one per chunk after all chunks are contoured (`components`), saved the same
//! way under `components/` and redone when the threshold or the chunk files change.
//!
//! The bodies are fixed little-endian columns (`crate::dmc::files`), not a serializer's
//! layout; a file of an older layout has another magic and is recomputed like a damaged one.
//!
//! This module owns these files. It does not contour (`stream`) and does not know output
//! formats (the assembly writes to any `stream::MeshOut`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::components::{
    chunk_components, ChunkComponents, CleanReport, ComponentSource, TrimPlan, Trimmed,
};
use super::dual_grid::DualGrid;
use super::files;
use super::precision::{Pick, Precision};
use super::stream::{
    assemble_as, assemble_range, contour_part, guard_positions, AssemblyOut, AssemblyReport,
    ChunkLayout, ChunkPart, MeshOut, PartSource, Streamed, SuspectSummary,
};
use super::{ExtractOptions, ImplicitField};
use crate::core::PointSchema;
use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::job::columns::ColumnReader;
use crate::job::state::StateKind;
use crate::job::{JobDir, StateGate};
use crate::octree::store::OctreeStore;

/// Version of the files above, bumped whenever chunk contents change for the same options
/// (2: crossings refined on the field; 3: vertex colours; 4: one refinement step instead
/// of two, leaf values with the coarse levels as one polynomial per node; 5: the states in
/// the job's one state format, `job::state`, instead of `state.json`; 6: only the occupied
/// chunks, each part listing the chunks whose faces use its vertices; 7: chunk files as
/// fixed little-endian columns instead of bincode; 8: the density is the sampling depth,
/// `sampling_depth`; 9: each part marks the faces floats may damage, `ChunkPart::suspects`).
const STATE_VERSION: u32 = 9;

/// The extraction's state record (`job::state`).
pub const EXTRACT_KIND: StateKind = StateKind {
    magic: *b"OCTEXTR\0",
    version: STATE_VERSION,
    what: "extraction state",
};

/// The component tasks' state record (`job::state`).
pub const COMPONENTS_KIND: StateKind = StateKind {
    magic: *b"OCTCOMP\0",
    version: COMPONENTS_VERSION,
    what: "component tasks' state",
};

/// The file tasks lock, in turn, to read or save a state beside other tasks.
const STATE_GATE: &str = "state.lock";

/// First bytes of a chunk file.
const PART_MAGIC: [u8; 8] = *b"OSDMCPT2";

/// First bytes of a component file.
const COMPONENTS_MAGIC: [u8; 8] = *b"OSDMCCC2";

/// Version of the component files (2: their state in the job's one state format; 3: the
/// files as fixed little-endian columns instead of bincode; 4: trimmed by the sampling
/// depth).
const COMPONENTS_VERSION: u32 = 4;

/// Bytes before a chunk file's body: magic, vertex count, body length, checksum.
const PART_HEADER: usize = 32;

/// What `state.bin` records: everything the chunk files depend on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExtractState {
    /// Version of the extract files.
    pub version: u32,
    /// The extraction's options (the chunk depth clamped to the store's depth).
    pub options: ExtractOptions,
    /// The store's finest depth.
    pub finest: u8,
    /// A fingerprint of the field (e.g. `fingerprint` of the solve's state file).
    pub field_fingerprint: u64,
}

impl ExtractState {
    /// The state of an extraction with `options` over a store of depth `finest`.
    pub fn new(options: &ExtractOptions, finest: u8, field_fingerprint: u64) -> ExtractState {
        let mut options = *options;
        options.chunk_depth = options.chunk_depth.min(finest);
        ExtractState {
            version: STATE_VERSION,
            options,
            finest,
            field_fingerprint,
        }
    }

    /// The chunking.
    pub fn layout(&self) -> ChunkLayout {
        ChunkLayout::new(self.options.chunk_depth, self.finest)
    }
}

/// What [`ExtractDir::run_chunks`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TaskReport {
    /// Chunks contoured and saved now.
    pub contoured: u64,
    /// Chunks whose saved file was valid and kept.
    pub reused: u64,
    /// Chunks whose saved file was damaged and was recomputed.
    pub damaged: u64,
}

/// The extraction's folder inside a job, for one [`ExtractState`], and the chunks it
/// extracts (the occupied ones of the store, `DualGrid::occupied_chunks`).
#[derive(Clone, Debug)]
pub struct ExtractDir {
    job: JobDir,
    root: PathBuf,
    state: ExtractState,
    chunks: Vec<u64>,
    /// Opened by a task beside others (`prepare_shared`): saved states other than this
    /// one's are refused, never cleared.
    shared: bool,
}

impl ExtractDir {
    /// Opens (creating it if needed) `job/extract/` for `state` over `store`: a saved state
    /// that differs makes the saved chunk files stale, and they are removed.
    ///
    /// # Errors
    /// `Error::Io` when the folder or the state cannot be written or a stale file removed;
    /// `Error::InvalidArgument` when the state is not of this store's depth.
    pub fn prepare(job: &Path, state: ExtractState, store: &OctreeStore) -> Result<ExtractDir> {
        let dir = ExtractDir::open(job, state, store, false)?;
        // Compared as encoded bytes: the state holds floats (the iso-value), and a state read
        // back one ulp off would throw away every chunk file on each run.
        let current = EXTRACT_KIND.encode(&dir.state_path(), &dir.state)?;
        if std::fs::read(dir.state_path()).ok() != Some(current) {
            dir.remove_chunk_files()?;
            dir.save_state()?;
        }
        Ok(dir)
    }

    /// As [`ExtractDir::prepare`], for a task that may run beside other tasks (holding the
    /// job's shared lock): it writes only its own chunks' files and never removes any. The
    /// state is saved by the first task (tasks wait for each other at `extract/state.lock`
    /// to read or save it); a saved state other than this one is an error, since other
    /// tasks may be using it (`prepare`, under the job's exclusive lock, starts over).
    ///
    /// # Errors
    /// As `prepare`; `Error::Job` when the saved state differs.
    pub fn prepare_shared(
        job: &Path,
        state: ExtractState,
        store: &OctreeStore,
    ) -> Result<ExtractDir> {
        let dir = ExtractDir::open(job, state, store, true)?;
        let current = EXTRACT_KIND.encode(&dir.state_path(), &dir.state)?;
        let _gate = StateGate::enter(&dir.root.join(STATE_GATE))?;
        match std::fs::read(dir.state_path()).ok() {
            Some(saved) if saved == current => {}
            // No task has saved a state, so none wrote a chunk of it: older files go.
            None => {
                dir.remove_chunk_files()?;
                dir.save_state()?;
            }
            Some(_) => return Err(dir.other_options("chunks")),
        }
        Ok(dir)
    }

    /// The folder for `state` (made if missing) with the store's occupied chunks; the
    /// part `prepare` and `prepare_shared` share.
    fn open(
        job: &Path,
        state: ExtractState,
        store: &OctreeStore,
        shared: bool,
    ) -> Result<ExtractDir> {
        if state.finest != store.depth() {
            return Err(Error::InvalidArgument(format!(
                "an extraction state of depth {} for a store of depth {}",
                state.finest,
                store.depth()
            )));
        }
        let job = JobDir::new(job);
        let root = job.extract_dir();
        std::fs::create_dir_all(&root).map_err(|e| Error::io(&root, e))?;
        let chunks = DualGrid::new(store).occupied_chunks(state.options.chunk_depth);
        Ok(ExtractDir {
            job,
            root,
            state,
            chunks,
            shared,
        })
    }

    /// The error of a task that finds files made with other options.
    fn other_options(&self, what: &str) -> Error {
        Error::stage(
            self.job.root(),
            crate::error::ExtractError::MadeOtherwise {
                what: what.to_string(),
                folder: self.root.clone(),
            },
        )
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The state the chunk files belong to.
    pub fn state(&self) -> &ExtractState {
        &self.state
    }

    /// The chunks extracted (the occupied ones), increasing: the units of work; task `K` of
    /// `N` takes those at positions `K mod N` of this list.
    pub fn chunks(&self) -> &[u64] {
        &self.chunks
    }

    /// `state.bin`.
    pub fn state_path(&self) -> PathBuf {
        self.job.extract_state()
    }

    /// The file of chunk `k`.
    pub fn chunk_path(&self, k: u64) -> PathBuf {
        self.job.chunk_part(k)
    }

    fn save_state(&self) -> Result<()> {
        EXTRACT_KIND.write(&self.state_path(), &self.state, true)
    }

    fn remove_chunk_files(&self) -> Result<()> {
        let entries = std::fs::read_dir(&self.root).map_err(|e| Error::io(&self.root, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| Error::io(&self.root, e))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with("chunk-") && name.ends_with(".part") {
                std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
            }
        }
        Ok(())
    }

    /// Writes the file of `part` atomically.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be written.
    pub fn save_part(&self, part: &ChunkPart) -> Result<()> {
        let path = self.chunk_path(part.chunk);
        write_checked(
            &path,
            PART_MAGIC,
            part.vertex_count(),
            &files::encode_part(part),
        )
    }

    /// Reads and checks the file of chunk `k`.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be read (e.g. it is missing), `Error::Format` naming the
    /// file when it is damaged: wrong magic or length, checksum mismatch, undecodable body,
    /// another chunk's part or columns that do not fit the options.
    pub fn load_part(&self, k: u64) -> Result<ChunkPart> {
        let path = self.chunk_path(k);
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        let (vertices, body) = split_part_file(&path, &bytes)?;
        let part = files::decode_part(body)
            .ok_or_else(|| Error::format(&path, "undecodable chunk: its columns do not fit"))?;
        let fits = part.chunk == k
            && part.vertex_count() == vertices
            && part.is_consistent(&self.state.options);
        if !fits {
            return Err(Error::format(
                &path,
                format!("the file does not hold a well-formed part of chunk {k}"),
            ));
        }
        Ok(part)
    }

    /// The vertex count in the header of chunk `k`'s file (the body is checked on load).
    ///
    /// # Errors
    /// As [`ExtractDir::load_part`], for the header.
    pub fn part_vertex_count(&self, k: u64) -> Result<u64> {
        use std::io::Read;
        let path = self.chunk_path(k);
        let mut header = [0u8; PART_HEADER];
        std::fs::File::open(&path)
            .and_then(|mut f| f.read_exact(&mut header))
            .map_err(|e| Error::io(&path, e))?;
        if header[..8] != PART_MAGIC {
            return Err(Error::format(&path, "not an octosurf chunk file"));
        }
        Ok(u64_at(&header, 8))
    }

    /// What chunk `k`'s file says of its float-guard suspects, from the start of its body
    /// (the body is checked on load; a damaged start reads as `None`, and the part is then
    /// loaded and checked).
    ///
    /// # Errors
    /// As [`ExtractDir::part_vertex_count`].
    pub(crate) fn part_suspects(&self, k: u64) -> Result<Option<SuspectSummary>> {
        use std::io::Read;
        let path = self.chunk_path(k);
        let mut start = [0u8; PART_HEADER + files::SUMMARY_BYTES];
        std::fs::File::open(&path)
            .and_then(|mut f| f.read_exact(&mut start))
            .map_err(|e| Error::io(&path, e))?;
        if start[..8] != PART_MAGIC {
            return Err(Error::format(&path, "not an octosurf chunk file"));
        }
        let mut body = ColumnReader::new(&start[PART_HEADER..]);
        Ok(files::read_summary(&mut body)
            .filter(|(chunk, _)| *chunk == k)
            .map(|(_, summary)| summary))
    }

    /// Contours and saves every chunk that has no valid file yet and whose position `i` in
    /// [`ExtractDir::chunks`] `select` accepts, in parallel.
    ///
    /// # Errors
    /// `Error::Io` when a file cannot be written.
    pub fn run_chunks<F: ImplicitField + ?Sized>(
        &self,
        grid: &DualGrid<'_>,
        field: &F,
        select: impl Fn(u64) -> bool + Sync,
    ) -> Result<TaskReport> {
        let selected = (0..self.chunks.len() as u64).filter(|&i| select(i)).count();
        let task = crate::progress::task("contour", Some(selected as u64));
        let outcomes: Vec<TaskReport> = self
            .chunks
            .par_iter()
            .enumerate()
            .filter(|&(i, _)| select(i as u64))
            .map(|(_, &k)| {
                let outcome = self.run_chunk(grid, field, k);
                task.inc(1);
                outcome
            })
            .collect::<Result<_>>()?;
        Ok(outcomes
            .iter()
            .fold(TaskReport::default(), |a, b| TaskReport {
                contoured: a.contoured + b.contoured,
                reused: a.reused + b.reused,
                damaged: a.damaged + b.damaged,
            }))
    }

    /// For each chunk (by position in [`ExtractDir::chunks`]), true when it has a file that
    /// loads and checks (what [`ExtractDir::run_chunks`] would keep): when all are, a rerun
    /// needs no field to contour with, and otherwise only the others need contouring.
    pub fn sound_parts(&self) -> Vec<bool> {
        self.chunks
            .par_iter()
            .map(|&k| self.chunk_path(k).exists() && self.load_part(k).is_ok())
            .collect()
    }

    fn run_chunk<F: ImplicitField + ?Sized>(
        &self,
        grid: &DualGrid<'_>,
        field: &F,
        k: u64,
    ) -> Result<TaskReport> {
        let exists = self.chunk_path(k).exists();
        if exists && self.load_part(k).is_ok() {
            return Ok(TaskReport {
                reused: 1,
                ..TaskReport::default()
            });
        }
        let part = contour_part(grid, field, &self.state.options, k, true);
        self.save_part(&part)?;
        Ok(TaskReport {
            contoured: 1,
            damaged: u64::from(exists),
            ..TaskReport::default()
        })
    }

    /// Streams the saved chunks into `out` (positions mapped by `map`, written in
    /// `precision`); every chunk must have a valid file.
    ///
    /// # Errors
    /// `Error::Io`/`Error::Format` for a missing or damaged chunk file, and the errors of
    /// [`assemble_as`].
    pub fn assemble_into(
        &self,
        precision: Precision,
        map: &dyn Fn(DVec3) -> DVec3,
        out: &mut dyn MeshOut,
    ) -> Result<AssemblyReport> {
        let (layout, options) = (self.state.layout(), &self.state.options);
        let job = self.job.root();
        assemble_as(self, layout, options, precision, job, map, out)
    }

    /// The positions in [`ExtractDir::chunks`] that assembly task `task` of `tasks`
    /// assembles: a contiguous range, so that the pieces in task order are the mesh's order.
    pub fn assembly_range(&self, task: u64, tasks: u64) -> std::ops::Range<usize> {
        let n = self.chunks.len() as u128;
        let at = |k: u64| (n * u128::from(k) / u128::from(tasks.max(1))) as usize;
        at(task)..at(task + 1)
    }

    /// The chunks at positions `range` of [`ExtractDir::chunks`] assembled (untrimmed) into
    /// `out`, as the one-process assembly hands them on, with the faces floats damage (an
    /// assembly task's piece, `dmc::pieces`); every chunk must have a file. The report's
    /// vertices are the whole mesh's, its split vertices the range's.
    ///
    /// # Errors
    /// As [`ExtractDir::assemble_into`].
    pub(crate) fn assemble_range_into(
        &self,
        precision: Precision,
        map: &dyn Fn(DVec3) -> DVec3,
        range: std::ops::Range<usize>,
        out: &mut dyn AssemblyOut,
    ) -> Result<AssemblyReport> {
        let (layout, options) = (self.state.layout(), &self.state.options);
        let pick = Pick::damaged_for(precision);
        assemble_range(self, layout, options, precision, map, range, pick, out)
    }
}

/// What `components/state.bin` records: everything the component files depend on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComponentsState {
    /// Version of the component files.
    pub version: u32,
    /// The chunk files' state.
    pub extract: ExtractState,
    /// The density threshold (`None`: every face kept).
    pub threshold: Option<f64>,
}

/// The component tasks' folder of an extraction, for one threshold.
#[derive(Clone, Debug)]
pub struct ComponentsDir<'d> {
    extract: &'d ExtractDir,
    root: PathBuf,
    state: ComponentsState,
    /// Decoded chunk parts shared by the tasks and the assembly (`with_part_cache`).
    cache: Option<Arc<PartCache<'d>>>,
}

/// Decoded chunk parts kept in memory up to a byte budget, the least recently used dropped
/// first, in front of the chunk files: a component task reads its chunk's part and its 26
/// neighbours', so without it each part is read, checked and decoded up to 27 times, and
/// again by the assembly. Tasks run in chunk order on each thread, so the neighbours they
/// share are the recent ones. Holding a part here never changes what is read.
pub struct PartCache<'d> {
    source: &'d ExtractDir,
    budget: u64,
    state: std::sync::Mutex<CacheState>,
}

#[derive(Default)]
struct CacheState {
    /// Chunk → (part, its size in bytes, last use).
    parts: std::collections::HashMap<u64, (Arc<ChunkPart>, u64, u64)>,
    bytes: u64,
    clock: u64,
    stats: CacheStats,
}

/// What the extraction's cache of decoded chunk parts did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Parts read from their files and decoded.
    pub decoded: u64,
    /// Parts found in memory.
    pub hits: u64,
    /// Most bytes held at once.
    pub peak_bytes: u64,
}

impl std::fmt::Debug for PartCache<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PartCache")
            .field("budget", &self.budget)
            .finish_non_exhaustive()
    }
}

impl<'d> PartCache<'d> {
    /// A cache of at most `budget` bytes of decoded parts of `source`.
    pub fn new(source: &'d ExtractDir, budget: u64) -> PartCache<'d> {
        PartCache {
            source,
            budget,
            state: std::sync::Mutex::default(),
        }
    }

    /// What the cache did so far.
    pub fn stats(&self) -> CacheStats {
        self.lock().stats
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, CacheState> {
        // A panic elsewhere cannot leave the map inconsistent (every update is one step).
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl PartSource for PartCache<'_> {
    fn chunks(&self) -> &[u64] {
        self.source.chunks()
    }
    fn vertex_count(&self, k: u64) -> Result<u64> {
        self.source.vertex_count(k)
    }
    fn suspects(&self, k: u64) -> Result<Option<SuspectSummary>> {
        self.source.suspects(k)
    }
    fn load(&self, k: u64) -> Result<Arc<ChunkPart>> {
        {
            let mut state = self.lock();
            state.clock += 1;
            let now = state.clock;
            if let Some(entry) = state.parts.get_mut(&k) {
                entry.2 = now;
                let part = Arc::clone(&entry.0);
                state.stats.hits += 1;
                return Ok(part);
            }
        }
        // Decoded without the lock (two threads may both decode a part: same result).
        let part = self.source.load(k)?;
        let bytes = part.heap_bytes();
        let mut state = self.lock();
        state.stats.decoded += 1;
        if bytes > self.budget || state.parts.contains_key(&k) {
            return Ok(part);
        }
        while state.bytes + bytes > self.budget {
            let Some((&oldest, _)) = state.parts.iter().min_by_key(|(_, e)| e.2) else {
                break;
            };
            if let Some((_, size, _)) = state.parts.remove(&oldest) {
                state.bytes -= size;
            }
        }
        let now = state.clock;
        state.parts.insert(k, (Arc::clone(&part), bytes, now));
        state.bytes += bytes;
        state.stats.peak_bytes = state.stats.peak_bytes.max(state.bytes);
        Ok(part)
    }
}

impl ExtractDir {
    /// Opens (creating it if needed) `extract/components/` for trimming at `threshold`: a
    /// saved state that differs (another threshold, other chunk files) makes the saved
    /// component files stale, and they are removed.
    ///
    /// # Errors
    /// `Error::Io` when the folder or the state cannot be written or a stale file removed.
    pub fn components(&self, threshold: Option<f64>) -> Result<ComponentsDir<'_>> {
        let root = self.job.components_dir();
        std::fs::create_dir_all(&root).map_err(|e| Error::io(&root, e))?;
        let dir = ComponentsDir {
            extract: self,
            root,
            state: ComponentsState {
                version: COMPONENTS_VERSION,
                extract: self.state.clone(),
                threshold,
            },
            cache: None,
        };
        let path = dir.state_path();
        // Compared as encoded bytes, as the extract state (floats).
        let text = COMPONENTS_KIND.encode(&path, &dir.state)?;
        // Tasks beside others wait for each other here, and refuse another state.
        let _gate = match self.shared {
            true => Some(StateGate::enter(&dir.root.join(STATE_GATE))?),
            false => None,
        };
        let saved = std::fs::read(&path).ok();
        if self.shared && saved.as_ref().is_some_and(|s| *s != text) {
            return Err(self.other_options("component files"));
        }
        if saved.as_ref() != Some(&text) {
            let entries = std::fs::read_dir(&dir.root).map_err(|e| Error::io(&dir.root, e))?;
            for entry in entries {
                let entry = entry.map_err(|e| Error::io(&dir.root, e))?;
                if entry.file_name().to_string_lossy().ends_with(".comp") {
                    std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
                }
            }
            COMPONENTS_KIND.write(&path, &dir.state, true)?;
        }
        Ok(dir)
    }
}

impl<'d> ComponentsDir<'d> {
    /// Reads the chunk parts through a [`PartCache`] of `bytes` (none when 0), shared by the
    /// component tasks and the assembly.
    pub fn with_part_cache(mut self, bytes: u64) -> ComponentsDir<'d> {
        self.cache = (bytes > 0).then(|| Arc::new(PartCache::new(self.extract, bytes)));
        self
    }

    /// What the part cache did (`None` without one).
    pub fn cache_stats(&self) -> Option<CacheStats> {
        self.cache.as_ref().map(|c| c.stats())
    }

    /// Where the chunk parts are read: the cache when there is one, else the files.
    fn parts(&self) -> &(dyn PartSource + Sync + 'd) {
        match &self.cache {
            Some(cache) => &**cache,
            None => self.extract,
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `state.bin`.
    pub fn state_path(&self) -> PathBuf {
        self.extract.job.components_state()
    }

    /// The file of chunk `k`.
    pub fn path(&self, k: u64) -> PathBuf {
        self.extract.job.chunk_components(k)
    }

    /// Writes `c` atomically.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be written.
    pub fn save(&self, c: &ChunkComponents) -> Result<()> {
        let path = self.path(c.chunk);
        write_checked(
            &path,
            COMPONENTS_MAGIC,
            c.chunk,
            &files::encode_components(c),
        )
    }

    /// Reads and checks the file of chunk `k`.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be read, `Error::Format` naming the file when it is
    /// damaged (magic, length, checksum, body, chunk index, node indices).
    pub fn load(&self, k: u64) -> Result<ChunkComponents> {
        let path = self.path(k);
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        let (chunk, body) = split_checked_file(&path, &bytes, COMPONENTS_MAGIC)?;
        let c = files::decode_components(body).ok_or_else(|| {
            Error::format(&path, "undecodable components: their columns do not fit")
        })?;
        if chunk != k || c.chunk != k || !c.is_well_formed() {
            return Err(Error::format(
                &path,
                format!("the file does not hold well-formed components of chunk {k}"),
            ));
        }
        Ok(c)
    }

    /// Runs the component task of every chunk that has no valid file yet and whose position
    /// in `ExtractDir::chunks` `select` accepts, in parallel; every chunk file must be saved. Areas are of positions mapped by `map`
    /// (the job's map to input coordinates, the same for every run).
    ///
    /// # Errors
    /// The errors of loading the chunk files and of [`chunk_components`]; `Error::Io` when a
    /// file cannot be written.
    pub fn run_tasks(
        &self,
        map: &(dyn Fn(DVec3) -> DVec3 + Sync),
        select: impl Fn(u64) -> bool + Sync,
    ) -> Result<TaskReport> {
        let layout = self.extract.state.layout();
        let chunks = &self.extract.chunks;
        let selected = (0..chunks.len() as u64).filter(|&i| select(i)).count();
        let task = crate::progress::task("components", Some(selected as u64));
        let outcomes: Vec<TaskReport> = chunks
            .par_iter()
            .enumerate()
            .filter(|&(i, _)| select(i as u64))
            .map(|(_, &k)| {
                // Counted as it starts: the outcome below has several returns.
                task.inc(1);
                let exists = self.path(k).exists();
                if exists && self.load(k).is_ok() {
                    return Ok(TaskReport {
                        reused: 1,
                        ..TaskReport::default()
                    });
                }
                let c = chunk_components(self.parts(), layout, k, self.state.threshold, map)?;
                self.save(&c)?;
                Ok(TaskReport {
                    contoured: 1,
                    damaged: u64::from(exists),
                    ..TaskReport::default()
                })
            })
            .collect::<Result<_>>()?;
        Ok(outcomes
            .iter()
            .fold(TaskReport::default(), |a, b| TaskReport {
                contoured: a.contoured + b.contoured,
                reused: a.reused + b.reused,
                damaged: a.damaged + b.damaged,
            }))
    }

    /// Joins the saved components and streams the kept mesh into `out` (positions mapped by
    /// `map`; the density column only when `density`); every chunk must have both files.
    ///
    /// # Errors
    /// As [`TrimPlan::join`]; the stage error `ExtractError::FloatsCollide` when floats cannot
    /// keep a triangle's corners apart; the errors of `out`.
    pub fn assemble_into(
        &self,
        min_island: f64,
        min_component: f64,
        density: bool,
        precision: Precision,
        map: &(dyn Fn(DVec3) -> DVec3 + Sync),
        out: &mut dyn MeshOut,
    ) -> Result<(CleanReport, AssemblyReport)> {
        let plan = TrimPlan::join(self, &self.extract.chunks, min_island, min_component)?;
        let schema = self.output_schema(density, precision);
        let trimmed = self.trimmed(&plan, &schema);
        let all = 0..self.extract.chunks.len();
        let positions = guard_positions(precision, self.extract.job.root(), &mut |pick, out| {
            trimmed.assemble_range(map, all.clone(), pick, out)
        })?;
        let mut streamed = Streamed::new(positions, out);
        trimmed.assemble_range(map, all, Pick::Nothing, &mut streamed)?;
        let written = streamed.finish();
        Ok((
            plan.report,
            AssemblyReport {
                vertices: plan.vertices - written.float_merged,
                triangles: written.triangles,
                split_vertices: plan.report.split_vertices,
                float_moved: written.float_moved,
                float_merged: written.float_merged,
            },
        ))
    }
}

impl ComponentsDir<'_> {
    /// The join of every chunk's components, then the kept part of the chunks at positions
    /// `range` of `ExtractDir::chunks` into `out`, with the faces floats damage (an assembly
    /// task's piece); every chunk must have both files. Returns the kept mesh's vertex count
    /// and what was removed.
    ///
    /// # Errors
    /// As [`ComponentsDir::assemble_into`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn assemble_range_into(
        &self,
        min_island: f64,
        min_component: f64,
        density: bool,
        precision: Precision,
        map: &(dyn Fn(DVec3) -> DVec3 + Sync),
        range: std::ops::Range<usize>,
        out: &mut dyn AssemblyOut,
    ) -> Result<(u64, CleanReport)> {
        let plan = TrimPlan::join(self, &self.extract.chunks, min_island, min_component)?;
        let schema = self.output_schema(density, precision);
        let pick = Pick::damaged_for(precision);
        self.trimmed(&plan, &schema)
            .assemble_range(map, range, pick, out)?;
        Ok((plan.vertices, plan.report))
    }

    /// The output's schema of a trimmed mesh: the chunks' columns, the density column only
    /// when `density`, positions in `precision`.
    fn output_schema(&self, density: bool, precision: Precision) -> PointSchema {
        let mut options = self.extract.state.options;
        options.density = density && options.density;
        super::stream::output_schema(&options, precision)
    }

    /// The streamed output of `plan`'s kept mesh in `schema`.
    fn trimmed<'a>(&'a self, plan: &'a TrimPlan, schema: &'a PointSchema) -> Trimmed<'a> {
        Trimmed {
            parts: self.parts(),
            source: self,
            plan,
            layout: self.extract.state.layout(),
            schema,
        }
    }
}

impl ComponentSource for ComponentsDir<'_> {
    fn load_components(&self, k: u64) -> Result<Arc<ChunkComponents>> {
        self.load(k).map(Arc::new)
    }
}

impl PartSource for ExtractDir {
    fn chunks(&self) -> &[u64] {
        &self.chunks
    }
    fn vertex_count(&self, k: u64) -> Result<u64> {
        self.part_vertex_count(k)
    }
    fn suspects(&self, k: u64) -> Result<Option<SuspectSummary>> {
        self.part_suspects(k)
    }
    fn load(&self, k: u64) -> Result<Arc<ChunkPart>> {
        self.load_part(k).map(Arc::new)
    }
}

/// The vertex count and the checked body of a chunk file's bytes.
fn split_part_file<'b>(path: &Path, bytes: &'b [u8]) -> Result<(u64, &'b [u8])> {
    split_checked_file(path, bytes, PART_MAGIC)
}

/// The count word and the checked body of a file of `magic` written by [`write_checked`].
fn split_checked_file<'b>(path: &Path, bytes: &'b [u8], magic: [u8; 8]) -> Result<(u64, &'b [u8])> {
    if bytes.len() < PART_HEADER || bytes[..8] != magic {
        return Err(Error::format(path, "not an octosurf chunk file"));
    }
    let vertices = u64_at(bytes, 8);
    let length = u64_at(bytes, 16);
    let body = &bytes[PART_HEADER..];
    if body.len() as u64 != length {
        return Err(Error::format(
            path,
            format!(
                "the body holds {} bytes, the header says {length}",
                body.len()
            ),
        ));
    }
    if checksum(vertices, body) != u64_at(bytes, 24) {
        return Err(Error::format(
            path,
            "checksum mismatch: the file is damaged",
        ));
    }
    Ok((vertices, body))
}

/// Writes `magic`, `count`, the body's length, a checksum and the body, atomically. Not
/// synced to the disk: every reader checks the file ([`split_checked_file`] and the decoded
/// body's fit) and the tasks make a damaged file again, so a power loss costs a redone task,
/// never a wrong mesh; an fsync per chunk file cost about 1 s of a 1M-point depth-10 run
/// (1,295 files).
fn write_checked(path: &Path, magic: [u8; 8], count: u64, body: &[u8]) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(&magic)?;
    file.write_all(&count.to_le_bytes())?;
    file.write_all(&(body.len() as u64).to_le_bytes())?;
    file.write_all(&checksum(count, body).to_le_bytes())?;
    file.write_all(body)?;
    file.commit_unsynced()
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    let mut word = [0u8; 8];
    word.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(word)
}

/// A 64-bit checksum of a chunk file's vertex count and body (FNV-style, a word at a time).
fn checksum(vertices: u64, body: &[u8]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64 ^ vertices;
    for word in body.chunks(8) {
        let mut w = [0u8; 8];
        w[..word.len()].copy_from_slice(word);
        hash = (hash ^ u64::from_le_bytes(w))
            .wrapping_mul(0x0000_0100_0000_01b3)
            .rotate_left(23);
    }
    hash ^ body.len() as u64
}

/// A fingerprint of some bytes (e.g. the solve's state file), for [`ExtractState`].
pub fn fingerprint(bytes: &[u8]) -> u64 {
    checksum(0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_sees_a_flipped_byte_and_a_truncation() {
        let body: Vec<u8> = (0..100u8).collect();
        let sum = checksum(7, &body);
        let mut flipped = body.clone();
        flipped[50] ^= 1;
        assert_ne!(sum, checksum(7, &flipped));
        assert_ne!(sum, checksum(7, &body[..99]));
        assert_ne!(sum, checksum(8, &body));
    }
}
