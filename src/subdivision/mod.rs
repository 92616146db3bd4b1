//! Subdivision surfaces on the halfedge mesh: Loop (triangle meshes), Catmull–Clark (any
//! polygon mesh; the result is all quads) and Doo–Sabin (any polygon mesh; the dual,
//! corner-cutting scheme), each with boundary rules so that open meshes subdivide too.
//!
//! This module only re-exports; the work is in:
//! - `loop_scheme`: [`loop_step`];
//! - `catmull_clark`: [`catmull_clark_step`];
//! - `doo_sabin`: [`doo_sabin_step`];
//! - `levels`: [`Scheme`] and [`subdivide`], which repeats a step `levels` times;
//! - `boundary` and `output`: what the steps share (boundary rules, the indexed result).
//!
//! Every step reads a [`crate::mesh::HalfedgeMesh`] and returns an indexed
//! [`crate::core::PolyMesh`] (positions as `f64`, no other vertex attributes). It does not
//! own connectivity (`crate::mesh`) or file formats (`crate::io`).

mod boundary;
mod catmull_clark;
mod doo_sabin;
mod levels;
mod loop_scheme;
mod output;

pub use catmull_clark::catmull_clark_step;
pub use doo_sabin::doo_sabin_step;
pub use levels::{subdivide, subdivide_poly, Scheme};
pub use loop_scheme::loop_step;
