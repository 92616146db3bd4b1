//! The integration tests: one binary, one module per area (ripgrep's layout). Tests that use
//! the real data sets in `../shared/data` skip with a message when it is absent.

mod common;

mod cli;
mod dmc;
mod grid;
mod ingest;
mod io_formats;
mod io_ply;
mod jobs;
mod mesh;
mod normals;
mod ooc;
mod pipeline;
mod plan;
mod poisson;
mod reconstruct;
mod sample_render;
mod slab;
mod toolkit;
mod tsdf;
mod weights;
