//! The solver's options, with PoissonRecon's names and defaults, and their validation.
//! This module does not parse command lines (that is `cli::solve`).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub use crate::poisson::bspline::{Boundary, Degree};

/// Everything that shapes the screened Poisson solve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoissonParams {
    /// Degree of the B-spline elements (2 by default).
    pub degree: Degree,
    /// Boundary condition on the unit cube's faces.
    pub boundary: Boundary,
    /// Screening weight α (`--point-weight`, 4 by default; 0 gives the unscreened 2006
    /// equation).
    pub point_weight: f64,
    /// Gauss–Seidel sweeps per level finer than `full_depth` (`--iters`, 8).
    pub iters: u32,
    /// Levels up to this depth are solved by conjugate gradients to `cg_tolerance`
    /// (`--full-depth`, 5).
    pub full_depth: u8,
    /// Target number of samples per node when choosing each sample's splatting depth
    /// (`--samples-per-node`, 1.5).
    pub samples_per_node: f64,
    /// Relative residual at which conjugate gradients stop.
    pub cg_tolerance: f64,
    /// Upper bound on conjugate-gradient iterations per level.
    pub cg_max_iters: u32,
    /// Passes over the Gauss–Seidel levels after the cascade, each level re-solved with
    /// every other level fixed (`--refine-passes`, default 0: the plain cascade the issue
    /// specifies; 2 is more accurate, at about 2.5× the solve time).
    #[serde(default)]
    pub refine_passes: u32,
}

impl Default for PoissonParams {
    fn default() -> Self {
        PoissonParams {
            degree: Degree::Quadratic,
            boundary: Boundary::Neumann,
            point_weight: 4.0,
            iters: 8,
            full_depth: 5,
            samples_per_node: 1.5,
            cg_tolerance: 1e-10,
            cg_max_iters: 2000,
            refine_passes: 0,
        }
    }
}

impl PoissonParams {
    /// Checks that every value can be used.
    ///
    /// # Errors
    /// `Error::InvalidArgument` naming the option: a negative or non-finite point weight, a
    /// non-positive samples-per-node, a non-positive CG tolerance.
    pub fn validate(&self) -> Result<()> {
        if !self.point_weight.is_finite() || self.point_weight < 0.0 {
            return Err(Error::InvalidArgument(format!(
                "point_weight must be a finite number ≥ 0, not {}",
                self.point_weight
            )));
        }
        if !self.samples_per_node.is_finite() || self.samples_per_node <= 0.0 {
            return Err(Error::InvalidArgument(format!(
                "samples_per_node must be a finite number > 0, not {}",
                self.samples_per_node
            )));
        }
        if !self.cg_tolerance.is_finite() || self.cg_tolerance <= 0.0 {
            return Err(Error::InvalidArgument(format!(
                "the CG tolerance must be > 0, not {}",
                self.cg_tolerance
            )));
        }
        Ok(())
    }
}
