//! The pipeline's options, each defined once with its default: what the command line, the
//! Python package and [`crate::reconstruct`] all start from. The stages' own parameter
//! types (`PoissonParams`, `IngestParams`, `ExtractOptions`, `TrimOptions`) are made from
//! these.

use glam::DVec3;

use crate::dmc::trim::TrimOptions;
use crate::dmc::Precision;
use crate::ingest::Confidence;
use crate::normals::NormalsMode;
use crate::poisson::PoissonParams;

/// The finest octree depth of a reconstruction when none is given.
pub const DEFAULT_DEPTH: u8 = crate::ingest::DEFAULT_DEPTH;

/// The finest depth of the built-in virtual scan (`reconstruct` without inputs).
pub const BUILTIN_DEPTH: u8 = 7;

/// Neighbours per plane fit when estimating normals (the normals stage's own default).
pub const DEFAULT_NORMALS_K: usize = crate::normals::estimate::DEFAULT_K;

/// With trimming: components with less than this fraction of the kept area are dropped.
pub const DEFAULT_MIN_ISLAND: f64 = 0.001;

/// Components with less than this fraction of the largest one's area are dropped: the
/// bubbles of the bunny scan at depth 10 are single-leaf sign flips of 8 triangles, at most
/// 5.5e-7 of the main surface's area (none at depths 8, 9); 1e-4 drops them with a margin of
/// 10 or more at depths 8-10 (see the README).
pub const DEFAULT_MIN_COMPONENT: f64 = 1e-4;

/// What to do about the inputs' normals before the ingest.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalsOptions {
    /// Keep, estimate or reorient (default: estimate only where an input has none).
    pub mode: NormalsMode,
    /// Neighbours per plane fit.
    pub k: usize,
    /// Sensor positions estimated or reoriented normals face: none (then per-point sensor
    /// properties, a PCD viewpoint, else a minimum spanning tree), one for all inputs, or
    /// one per input in order.
    pub viewpoints: Vec<DVec3>,
}

impl Default for NormalsOptions {
    fn default() -> Self {
        NormalsOptions {
            mode: NormalsMode::Auto,
            k: DEFAULT_NORMALS_K,
            viewpoints: Vec::new(),
        }
    }
}

/// What the extraction writes besides positions and faces, and how it trims.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExtractParams {
    /// Depth of the parallel chunks, at most the octree's (`None`:
    /// [`crate::dmc::default_chunk_depth`], chunks of about 1536 nodes); the output does not
    /// depend on it.
    pub chunk_depth: Option<u8>,
    /// Per-vertex normals from ∇χ.
    pub normals: bool,
    /// Each vertex's sampling density as a `density` property.
    pub density: bool,
    /// Vertex colours from the samples around each vertex (the inputs must have colours).
    pub colors: bool,
    /// Drop the triangles with a corner of density below this (`None`: keep them all).
    pub trim: Option<f64>,
    /// With `trim`: drop components with less than this fraction of the kept area.
    pub min_island: f64,
    /// Drop whole components with less than this fraction of the largest one's area
    /// (0 keeps them all).
    pub min_component: f64,
    /// The coordinate type of a mesh written to a file: `f32` by default (as PoissonRecon
    /// writes, half the bytes), `f64` with [`Precision::Double`]. A mesh extracted into
    /// memory keeps `f64` either way. See `dmc::precision` for how rounding keeps every
    /// triangle's corners apart.
    pub precision: Precision,
}

impl Default for ExtractParams {
    fn default() -> Self {
        ExtractParams {
            chunk_depth: None,
            normals: false,
            density: false,
            colors: false,
            trim: None,
            min_island: DEFAULT_MIN_ISLAND,
            min_component: DEFAULT_MIN_COMPONENT,
            precision: Precision::Single,
        }
    }
}

impl ExtractParams {
    /// The trimming these options ask for (`None`: neither density trimming nor component
    /// removal; `min_island` only applies with `trim`).
    pub fn trim_options(&self) -> Option<TrimOptions> {
        (self.trim.is_some() || self.min_component > 0.0).then_some(TrimOptions {
            threshold: self.trim,
            min_island: if self.trim.is_some() {
                self.min_island
            } else {
                0.0
            },
            min_component: self.min_component,
        })
    }
}

/// Everything a reconstruction needs: the ingest's depth and weights, the normals, the
/// solver, the extraction, and the memory budget (when the store is flushed is the job's:
/// [`crate::Job::with_sync`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    /// Finest octree depth.
    pub depth: u8,
    /// Memory budget in bytes (`None`: `memory::default_budget`, 512 MiB or less).
    pub memory: Option<u64>,
    /// Where each point's sample weight comes from.
    pub confidence: Confidence,
    /// Normals for inputs without them.
    pub normals: NormalsOptions,
    /// The screened Poisson solve.
    pub solver: PoissonParams,
    /// The extraction.
    pub extract: ExtractParams,
    /// Start the job over when it holds the work of other inputs or options (estimated
    /// normals, the store and everything made from it), instead of refusing.
    pub force: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            depth: DEFAULT_DEPTH,
            memory: None,
            confidence: Confidence::Auto,
            normals: NormalsOptions::default(),
            solver: PoissonParams::default(),
            extract: ExtractParams::default(),
            force: false,
        }
    }
}

impl Params {
    /// The memory budget in bytes.
    pub fn memory_budget(&self) -> u64 {
        self.memory.unwrap_or_else(crate::memory::default_budget)
    }
}
