//! The standard views and an orthographic camera fitted to a bounding box.
//!
//! Conventions (y up, as most scanned meshes are stored):
//!
//! ```text
//!   view   looks along   screen right   screen up
//!   front      -z            +x            +y
//!   side       -x            -z            +y
//!   top        -y            +x            -z
//!   iso   -(1,1,1)/sqrt3  (1,0,-1)/sqrt2  (-1,2,-1)/sqrt6
//! ```
//!
//! The camera maps the box's eight corners into the picture with a margin of
//! `CAMERA_MARGIN` of the picture's size on every side, keeping the aspect ratio. This owns
//! the geometry of viewing only; pixels are the rasteriser's business.

use glam::DVec3;

use crate::core::Aabb;

/// Blank border, as a fraction of the width or height, on every side of the fitted box.
pub const CAMERA_MARGIN: f64 = 0.05;

/// A standard direction to look at a mesh from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum View {
    /// Looking along −z (x to the right, y up).
    Front,
    /// Looking along −x (y up).
    Side,
    /// Looking along −y (x to the right).
    Top,
    /// Isometric, from (+1, +1, +1).
    Iso,
}

impl View {
    /// The four standard views, in the order `all` draws them (left to right).
    pub const ALL: [View; 4] = [View::Front, View::Side, View::Top, View::Iso];

    /// Unit vectors (right, up, towards the viewer) of the view; a right-handed frame.
    pub fn frame(self) -> (DVec3, DVec3, DVec3) {
        match self {
            View::Front => (DVec3::X, DVec3::Y, DVec3::Z),
            View::Side => (DVec3::NEG_Z, DVec3::Y, DVec3::X),
            View::Top => (DVec3::X, DVec3::NEG_Z, DVec3::Y),
            View::Iso => {
                let back = DVec3::ONE.normalize();
                let right = DVec3::Y.cross(back).normalize();
                (right, back.cross(right), back)
            }
        }
    }
}

/// An orthographic camera: world points to (column, row, depth) in a picture of
/// `width` x `height` pixels, pixel `(i, j)` covering `[i, i + 1) x [j, j + 1)`, rows from the
/// top; smaller depth is nearer the viewer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    right: DVec3,
    up: DVec3,
    back: DVec3,
    /// World point shown at the picture's centre.
    center: DVec3,
    /// Pixels per world unit.
    scale: f64,
    width: f64,
    height: f64,
}

impl Camera {
    /// The camera for `view` that fits `bounds` into `width` x `height` pixels.
    pub fn fit(view: View, bounds: &Aabb, width: u32, height: u32) -> Camera {
        let (right, up, back) = view.frame();
        let (mut u_min, mut u_max, mut v_min, mut v_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for corner in 0..8 {
            let pick = |bit: u32, low: f64, high: f64| if corner & bit == 0 { low } else { high };
            let p = DVec3::new(
                pick(1, bounds.min.x, bounds.max.x),
                pick(2, bounds.min.y, bounds.max.y),
                pick(4, bounds.min.z, bounds.max.z),
            );
            u_min = u_min.min(p.dot(right));
            u_max = u_max.max(p.dot(right));
            v_min = v_min.min(p.dot(up));
            v_max = v_max.max(p.dot(up));
        }
        let usable = 1.0 - 2.0 * CAMERA_MARGIN;
        let (w, h) = (f64::from(width), f64::from(height));
        let fit_u = if u_max > u_min {
            w * usable / (u_max - u_min)
        } else {
            f64::INFINITY
        };
        let fit_v = if v_max > v_min {
            h * usable / (v_max - v_min)
        } else {
            f64::INFINITY
        };
        let scale = match fit_u.min(fit_v) {
            s if s.is_finite() && s > 0.0 => s,
            _ => 1.0,
        };
        Camera {
            right,
            up,
            back,
            center: bounds.center(),
            scale,
            width: w,
            height: h,
        }
    }

    /// (column, row, depth) of the world point `p`.
    pub fn project(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        DVec3::new(
            0.5 * self.width + d.dot(self.right) * self.scale,
            0.5 * self.height - d.dot(self.up) * self.scale,
            -d.dot(self.back),
        )
    }

    /// Unit vector from the scene towards the viewer.
    pub fn towards_viewer(&self) -> DVec3 {
        self.back
    }

    /// The light direction (towards the light): a headlight raised and moved to the left.
    pub fn light(&self) -> DVec3 {
        (self.back + 0.5 * self.up - 0.35 * self.right).normalize()
    }

    /// Pixels per world unit.
    pub fn scale(&self) -> f64 {
        self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_right_handed_and_orthonormal() {
        for view in View::ALL {
            let (r, u, b) = view.frame();
            assert!((r.cross(u) - b).length() < 1e-12, "{view:?}");
            assert!((r.length() - 1.0).abs() < 1e-12 && (u.length() - 1.0).abs() < 1e-12);
            assert!(r.dot(u).abs() < 1e-12);
        }
    }

    #[test]
    fn fitted_box_fills_the_picture_inside_the_margin() {
        let bounds = Aabb {
            min: DVec3::new(-1.0, -0.5, 0.0),
            max: DVec3::new(3.0, 0.5, 1.0),
        };
        let camera = Camera::fit(View::Front, &bounds, 200, 100);
        // 4 units wide into 180 pixels, 1 unit high into 90: width limits, 45 px per unit.
        assert!((camera.scale() - 45.0).abs() < 1e-12);
        let low = camera.project(DVec3::new(-1.0, -0.5, 1.0));
        assert!((low.x - 10.0).abs() < 1e-12 && (low.y - 72.5).abs() < 1e-12);
        assert!(low.z < camera.project(DVec3::new(-1.0, -0.5, 0.0)).z);
    }
}
