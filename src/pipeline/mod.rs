//! The pipeline: the stages of a reconstruction chained in a job directory, and what a job's
//! progress is. The command line, the Python package and cluster tasks all drive the
//! pipeline through this module; the stages themselves (`normals`, `ingest`, `poisson`,
//! `dmc`) know nothing of each other.
//!
//! [`Job`] drives one job stage by stage; [`run`] is a whole reconstruction in a job and
//! [`reconstruct`] the one call for a cloud in memory; `params` defines every option once
//! with its default; `status` reads every stage's progress, `summary` describes a job for
//! `octosurf info`, `stats` measures the stages, `record` holds the pipeline's own records
//! in a job (the assembly's), `spread` tells a cloud that spans no surface.

pub(crate) mod job;
pub mod params;
pub(crate) mod record;
pub(crate) mod runner;
pub(crate) mod spread;
pub(crate) mod stats;
pub(crate) mod status;
pub(crate) mod summary;

pub use job::{
    AssemblyTaskReport, BuiltinReport, ExtractReport, Job, NormalsReport, ScansReport, SolveReport,
};
pub use params::{ExtractParams, NormalsOptions, Params};
pub use runner::{
    reconstruct, reconstruct_report, run, Mesh, PointSet, Prepared, RunInput, RunOutput, RunReport,
};
pub use stats::StageStats;
pub use status::{status, JobStatus, Stage, StageProgress, StageState};
pub use summary::{describe, InputSummary, JobSummary};
