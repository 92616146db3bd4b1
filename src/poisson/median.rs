//! Where a sample's normal is splatted so that the field's profile across the surface has its
//! median on the sample.
//!
//! A sample at `p` splats its normal as `K(p, x) = Σ_q B_q(p) B_q(x)`. Across a plane of such
//! samples with normal along an axis, χ rises with the integral of `K`'s 1-D profile, and the
//! level set through the samples sits where that integral is one half: the profile's
//! *median*. The mean of `K` is `p` (B-splines reproduce linear functions) but its median is
//! not: it is off by up to 0.037 cells of the splatting depth (degree 2) depending on where
//! `p` falls in its cell, periodic and odd about the node centres. A surface parallel to a
//! grid plane keeps one offset along its whole extent, so that shift does not average out:
//! it became a terrace of the zero set (the 1M torus's flat crest and its near-axis patches).
//!
//! The cure is to splat from a shifted position `u` whose kernel has its median at `p`:
//! `median(K(u, ·)) = p`, tabulated once per degree against the offset `t ∈ [0, 1)` of `p`
//! from its node centre (the shift is periodic). In 3-D the profile along a normal `n` is the
//! convolution of the per-axis profiles scaled by `n_a`; to first order its median moves by
//! `Σ n_a³ m_a` for per-axis median offsets `m_a`, and shifting axis `a` by `n_a² s_a` moves
//! the mean along `n` by `Σ n_a³ s_a`, so each axis is shifted by `n_a²` times its 1-D
//! correction: all of it when the normal is that axis, none when it is perpendicular.
//!
//! Only the field splat moves; the density estimate and the screening samples keep the
//! samples' positions. The tables are for the interior kernel; near the domain's faces
//! (coarse depths only, given the margin) the shift is a small approximation.

use std::sync::OnceLock;

use crate::poisson::bspline::{cardinal, Degree};

/// Table entries per cell (the shift is linearly interpolated between them).
const TABLE_STEPS: usize = 512;

/// The position to splat the normal `n` of the sample at `p` from, at depth `depth`.
pub(crate) fn splat_position(degree: Degree, depth: u8, p: [f64; 3], n: [f64; 3]) -> [f64; 3] {
    let norm2 = n.iter().map(|c| c * c).sum::<f64>();
    if norm2.is_nan() || norm2 <= 0.0 {
        return p;
    }
    let cells = f64::from(depth).exp2();
    let mut q = p;
    for a in 0..3 {
        let u = p[a] * cells - 0.5;
        let offset = u - u.floor();
        q[a] = p[a] + n[a] * n[a] / norm2 * median_shift(degree, offset) / cells;
    }
    q
}

/// The 1-D shift `u − t`, in cells, for which the splat kernel from `u` has its median at
/// `t` (`t` the offset of the sample from its node centre, in `[0, 1)`).
pub(crate) fn median_shift(degree: Degree, t: f64) -> f64 {
    let table = shift_table(degree);
    let x = t.clamp(0.0, 1.0) * TABLE_STEPS as f64;
    let k = (x.floor() as usize).min(TABLE_STEPS - 1);
    let f = x - k as f64;
    table[k] * (1.0 - f) + table[k + 1] * f
}

fn shift_table(degree: Degree) -> &'static [f64] {
    static LINEAR: OnceLock<Vec<f64>> = OnceLock::new();
    static QUADRATIC: OnceLock<Vec<f64>> = OnceLock::new();
    let cell = match degree {
        Degree::Linear => &LINEAR,
        Degree::Quadratic => &QUADRATIC,
    };
    cell.get_or_init(|| {
        (0..=TABLE_STEPS)
            .map(|k| {
                let t = k as f64 / TABLE_STEPS as f64;
                // The median grows with the splat position: bisect for the one giving `t`.
                let u = bisect(t - 0.5, t + 0.5, |u| kernel_median(degree, u) - t);
                u - t
            })
            .collect()
    })
}

/// The median of `x ↦ Σ_i B(u − i) B(x − i)` (node centres at the integers), whose integral
/// is one (the weights are a partition of unity).
pub(crate) fn kernel_median(degree: Degree, u: f64) -> f64 {
    let below = |x: f64| -> f64 {
        (-4..=4)
            .map(f64::from)
            .map(|i| cardinal(degree, u - i).0 * spline_integral(degree, x - i))
            .sum::<f64>()
            - 0.5
    };
    bisect(u - 1.0, u + 1.0, below)
}

/// The root of the increasing `f` in `[lo, hi]`, to double precision.
fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// `∫_{-∞}^{x}` of the centred cardinal B-spline ([`cardinal`]).
fn spline_integral(degree: Degree, x: f64) -> f64 {
    match degree {
        Degree::Linear if x < -1.0 => 0.0,
        Degree::Linear if x < 0.0 => 0.5 * (x + 1.0) * (x + 1.0),
        Degree::Linear if x < 1.0 => 1.0 - 0.5 * (1.0 - x) * (1.0 - x),
        Degree::Linear => 1.0,
        Degree::Quadratic if x < -1.5 => 0.0,
        Degree::Quadratic if x < -0.5 => (x + 1.5).powi(3) / 6.0,
        Degree::Quadratic if x < 0.5 => 1.0 / 6.0 + 0.75 * (x + 0.5) - (x.powi(3) + 0.125) / 3.0,
        Degree::Quadratic if x < 1.5 => 1.0 - (1.5 - x).powi(3) / 6.0,
        Degree::Quadratic => 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEGREES: [Degree; 2] = [Degree::Linear, Degree::Quadratic];

    /// The profile's median by brute-force numerical integration (midpoint rule), an
    /// independent check of the closed-form integrals.
    fn numeric_median(degree: Degree, u: f64) -> f64 {
        let steps = 200_000;
        let (lo, hi) = (u - 3.0, u + 3.0);
        let dx = (hi - lo) / steps as f64;
        let density = |x: f64| -> f64 {
            (-4..=4)
                .map(f64::from)
                .map(|i| cardinal(degree, u - i).0 * cardinal(degree, x - i).0)
                .sum()
        };
        let mut acc = 0.0;
        for s in 0..steps {
            let x = lo + (s as f64 + 0.5) * dx;
            let next = acc + density(x) * dx;
            if next >= 0.5 {
                return x - dx / 2.0 + (0.5 - acc) / (next - acc) * dx;
            }
            acc = next;
        }
        hi
    }

    #[test]
    fn the_unshifted_kernel_has_its_median_off_the_sample_between_centres_and_faces() {
        for degree in DEGREES {
            // On a node centre and on a cell face the kernel is symmetric.
            assert!((numeric_median(degree, 0.0)).abs() < 1e-4);
            assert!((numeric_median(degree, 0.5) - 0.5).abs() < 1e-4);
            // In between it is not, by a few hundredths of a cell.
            let off = (numeric_median(degree, 0.25) - 0.25).abs();
            assert!(off > 5e-3, "{degree:?}: {off}");
        }
    }

    #[test]
    fn the_shifted_kernel_has_its_median_on_the_sample() {
        for degree in DEGREES {
            for k in 0..40 {
                let t = (k as f64 + 0.37) / 40.0;
                let u = t + median_shift(degree, t);
                let median = numeric_median(degree, u);
                assert!(
                    (median - t).abs() < 2e-5,
                    "{degree:?} t {t}: median {median}"
                );
                assert!((kernel_median(degree, u) - t).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn the_shift_is_periodic_and_odd_about_the_node_centre() {
        for degree in DEGREES {
            assert!(median_shift(degree, 0.0).abs() < 1e-9);
            assert!((median_shift(degree, 1.0) - median_shift(degree, 0.0)).abs() < 1e-9);
            for t in [0.1, 0.23, 0.4] {
                let (a, b) = (median_shift(degree, t), median_shift(degree, 1.0 - t));
                assert!((a + b).abs() < 1e-6, "{degree:?} {t}: {a} {b}");
            }
        }
    }

    /// The shift never carries a sample across a cell face (where it is zero), so the
    /// splat's 3×3×3 ring still holds every function that is nonzero at the shifted point.
    #[test]
    fn the_shifted_position_stays_in_the_samples_cell() {
        for degree in DEGREES {
            assert!(median_shift(degree, 0.5).abs() < 1e-9);
            for k in 0..1000 {
                let t = k as f64 / 1000.0;
                let u = t + median_shift(degree, t);
                let crossed = if t < 0.5 {
                    u > 0.5 + 1e-12
                } else {
                    u < 0.5 - 1e-12
                };
                assert!(!crossed, "{degree:?} t {t}: u {u}");
                assert!((-0.5..1.5).contains(&u));
            }
        }
    }

    #[test]
    fn only_the_normal_axes_move() {
        let p = [0.3141, 0.2718, 0.1618];
        let q = splat_position(Degree::Quadratic, 6, p, [0.0, 0.0, 2.0]);
        assert_eq!((q[0], q[1]), (p[0], p[1]));
        assert!(q[2] != p[2] && (q[2] - p[2]).abs() < 0.05 / 64.0);
        assert_eq!(splat_position(Degree::Quadratic, 6, p, [0.0; 3]), p);
    }
}
