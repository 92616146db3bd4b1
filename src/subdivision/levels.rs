//! The driver: pick a [`Scheme`] and repeat its step `levels` times, rebuilding the halfedge
//! mesh between steps.

use std::fmt;
use std::str::FromStr;

use super::{catmull_clark_step, doo_sabin_step, loop_step};
use crate::core::PolyMesh;
use crate::error::{Error, Result};
use crate::mesh::{HalfedgeMesh, NonManifold};

/// The subdivision schemes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scheme {
    /// Loop: triangle meshes only, approximating, C² away from extraordinary vertices.
    Loop,
    /// Catmull–Clark: any polygon mesh, result all quads.
    CatmullClark,
    /// Doo–Sabin: any polygon mesh, the dual (corner-cutting) scheme.
    DooSabin,
}

impl Scheme {
    /// The name used on the command line (`loop`, `catmull-clark`, `doo-sabin`).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Loop => "loop",
            Scheme::CatmullClark => "catmull-clark",
            Scheme::DooSabin => "doo-sabin",
        }
    }

    /// One step of this scheme.
    ///
    /// # Errors
    /// For `Loop`, `Error::InvalidMesh` when a face is not a triangle.
    pub fn step(self, mesh: &HalfedgeMesh) -> Result<PolyMesh> {
        match self {
            Scheme::Loop => loop_step(mesh),
            Scheme::CatmullClark => Ok(catmull_clark_step(mesh)),
            Scheme::DooSabin => Ok(doo_sabin_step(mesh)),
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scheme {
    type Err = Error;

    fn from_str(s: &str) -> Result<Scheme> {
        [Scheme::Loop, Scheme::CatmullClark, Scheme::DooSabin]
            .into_iter()
            .find(|scheme| scheme.name() == s)
            .ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "unknown subdivision scheme {s:?}; expected loop, catmull-clark or doo-sabin"
                ))
            })
    }
}

/// `levels` steps of `scheme` on `mesh` (`levels == 0` returns the mesh as it is).
///
/// # Errors
/// As [`Scheme::step`]; also `Error::InvalidMesh` if a step's output were not manifold
/// (it always is for a manifold input, so this would be a bug).
pub fn subdivide(mesh: &HalfedgeMesh, scheme: Scheme, levels: usize) -> Result<PolyMesh> {
    if levels == 0 {
        return Ok(mesh.to_poly());
    }
    let mut result = scheme.step(mesh)?;
    for _ in 1..levels {
        let (next, _) = HalfedgeMesh::from_poly(&result, NonManifold::Refuse)?;
        result = scheme.step(&next)?;
    }
    Ok(result)
}

/// As [`subdivide`], from an indexed mesh (built into a halfedge mesh first).
///
/// # Errors
/// `Error::InvalidMesh` when `mesh` is not an oriented 2-manifold (the message names the
/// offending edges or vertices), and as [`subdivide`].
pub fn subdivide_poly(mesh: &PolyMesh, scheme: Scheme, levels: usize) -> Result<PolyMesh> {
    let (halfedges, _) = HalfedgeMesh::from_poly(mesh, NonManifold::Refuse)?;
    subdivide(&halfedges, scheme, levels)
}
