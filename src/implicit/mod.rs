//! Implicit surfaces from oriented points, evaluated on a uniform grid and contoured by
//! marching cubes: Hoppe et al.'s signed distance to the nearest tangent plane, and a
//! partition of unity of tangent planes with compactly supported weights.
//!
//! `mod.rs` only re-exports. Grid placement and the sampling-density estimate shared by
//! both methods are in `samples`. Values are signed distances (negative inside, along the
//! normals' opposite); grid points the samples say nothing about are `NaN` ("unknown") and
//! produce no surface.

mod hoppe;
mod pu;
mod samples;

pub use hoppe::{hoppe_field, hoppe_surface, HoppeParams};
pub use pu::{pu_field, pu_surface, wendland, PuParams};
pub use samples::{fit_grid, OrientedSamples, DEFAULT_RESOLUTION};
