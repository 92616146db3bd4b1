//! Sample weights (`--confidence`): which vertex property of each input gives a point's
//! weight, and what a weight means for the point (kept, dropped as weightless, or an error
//! naming the file and the element).
//!
//! A weight comes from `Confidence::Auto` (a float property named `confidence`, which
//! estimated normals always carry), `Confidence::Property` (that property, required of every
//! input) or nowhere (`Confidence::None`, and inputs without the property under `Auto`):
//! then the point weighs 1. The store is weighted (normals `n̂ · w`, see
//! `crate::octree::store`) only when some kept point weighs other than exactly 1, so a cloud
//! whose weights are all 1 gives the same store as one without weights.
//!
//! It does not read points; `scan` and `spill` call it for every chunk.

use crate::core::{PointChunk, PointSchema};
use crate::error::{Error, Result};
use crate::job::manifest::Confidence;

/// The property `Confidence::Auto` looks for.
pub const AUTO_PROPERTY: &str = "confidence";

/// The index in `schema.extras` of the property that weighs the points of input `name`, or
/// `None` when they all weigh 1.
///
/// # Errors
/// `Error::Unsupported` naming the input when `confidence` names a property it does not have.
pub fn weight_column(
    schema: &PointSchema,
    confidence: &Confidence,
    name: &str,
) -> Result<Option<usize>> {
    match confidence {
        Confidence::None => Ok(None),
        Confidence::Auto => Ok(schema
            .extras
            .iter()
            .position(|(n, t)| n == AUTO_PROPERTY && t.is_float())),
        Confidence::Property(wanted) => match schema.extras.iter().position(|(n, _)| n == wanted) {
            Some(index) => Ok(Some(index)),
            None => {
                let have: Vec<&str> = schema.extras.iter().map(|(n, _)| n.as_str()).collect();
                Err(Error::unsupported(
                        name,
                        format!(
                            "has no vertex property {wanted:?} to weigh its points by as their confidence; its extra properties are [{}]",
                            have.join(", ")
                        ),
                    ))
            }
        },
    }
}

/// The weight column of `chunk` (read from input `name`) when `column` is set.
///
/// # Errors
/// `Error::Format` naming the input when the reader did not fill the column.
pub fn column_of<'a>(
    chunk: &'a PointChunk,
    column: Option<usize>,
    name: &str,
) -> Result<Option<&'a [f64]>> {
    let Some(c) = column else {
        return Ok(None);
    };
    match chunk.extras.get(c) {
        Some(values) if values.len() == chunk.len() => Ok(Some(values)),
        _ => Err(Error::format(
            name,
            "the weight property was not read for every point of a chunk",
        )),
    }
}
