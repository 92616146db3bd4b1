//! The pipeline: the stages of a reconstruction chained in a job directory, and what a job's
//! progress is. The command line, the Python package and cluster tasks all drive the
//! pipeline through this module; the stages themselves (`normals`, `ingest`, `poisson`,
//! `dmc`) know nothing of each other.
//!
//! `status` reads every stage's progress, `summary` describes a job for `octosurf info`,
//! `record` holds the pipeline's own records in a job (the assembly's).

pub mod record;
pub mod status;
pub mod summary;

pub use status::{status, JobStatus, Stage, StageProgress, StageState};
pub use summary::{describe, JobSummary};
