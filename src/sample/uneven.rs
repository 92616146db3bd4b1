//! Uneven sampling density: a sampler wrapped so that one half of the shape (the side of
//! smaller x than its bounding box's centre) is sampled `ratio` times more sparsely than the
//! other, by rejection, for measuring reconstructions on clouds whose density changes.
//!
//! The rejections draw from the chunk's own generator, so the cloud is as reproducible as an
//! even one; the requested number of points is still what comes out.

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::sample::rng::Rng;
use crate::sample::surface::PointSampler;

/// `inner`, with the half `x < split` kept at `1 / ratio` of its density.
pub struct Uneven<'a> {
    inner: &'a dyn PointSampler,
    ratio: f64,
    split: f64,
}

impl<'a> Uneven<'a> {
    /// Wraps `inner`; the sparse half is the one of x below the centre of its bounds.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `ratio` is finite and at least 1.
    pub fn new(inner: &'a dyn PointSampler, ratio: f64) -> Result<Uneven<'a>> {
        if !(ratio.is_finite() && ratio >= 1.0) {
            return Err(Error::InvalidArgument(format!(
                "the density ratio must be a finite number ≥ 1, got {ratio}"
            )));
        }
        Ok(Uneven {
            inner,
            ratio,
            split: inner.bounds().center().x,
        })
    }
}

impl PointSampler for Uneven<'_> {
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        let mut drawn = PointChunk::default();
        let mut kept = 0;
        while kept < n {
            drawn.clear();
            self.inner.sample_into(n - kept, rng, &mut drawn);
            for (p, normal) in drawn.positions.iter().zip(&drawn.normals) {
                if kept < n && (p.x >= self.split || rng.uniform() * self.ratio < 1.0) {
                    out.positions.push(*p);
                    out.normals.push(*normal);
                    kept += 1;
                }
            }
        }
    }

    fn bounds(&self) -> Aabb {
        self.inner.bounds()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::Shape;

    #[test]
    fn the_sparse_half_holds_a_ratio_fewer_points() {
        let sphere = Shape::standard("sphere", 1.0).expect("sphere");
        let uneven = Uneven::new(&sphere, 10.0).expect("ratio");
        let mut rng = Rng::for_stream(1, 0);
        let mut out = PointChunk::default();
        uneven.sample_into(55_000, &mut rng, &mut out);
        assert_eq!(out.len(), 55_000);
        let sparse = out.positions.iter().filter(|p| p.x < 0.0).count() as f64;
        let dense = out.len() as f64 - sparse;
        let ratio = dense / sparse;
        assert!((9.0..11.0).contains(&ratio), "ratio {ratio}");
        assert!(Uneven::new(&sphere, 0.5).is_err());
        assert!(Uneven::new(&sphere, f64::NAN).is_err());
    }
}
