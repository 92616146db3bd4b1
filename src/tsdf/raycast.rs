//! Renders depth images of analytic shapes by sphere tracing their signed distance functions,
//! for testing and benchmarking fusion against a known surface.

use glam::{DMat4, DVec3};
use rayon::prelude::*;

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::tsdf::frames::{write_depth_png, DepthImage, Intrinsics};

/// A shape with an exact (or conservative) signed distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SdfShape {
    /// A ball.
    Sphere {
        /// The centre.
        center: DVec3,
        /// The radius.
        radius: f64,
    },
    /// An axis-aligned box.
    Box {
        /// The centre.
        center: DVec3,
        /// Half the edge lengths.
        half: DVec3,
    },
    /// A torus around the z axis through `center`.
    Torus {
        /// The centre.
        center: DVec3,
        /// Radius of the tube's centre circle.
        major: f64,
        /// Radius of the tube.
        minor: f64,
    },
}

impl SdfShape {
    /// Signed distance from `p` (negative inside).
    pub fn distance(&self, p: DVec3) -> f64 {
        match *self {
            SdfShape::Sphere { center, radius } => (p - center).length() - radius,
            SdfShape::Box { center, half } => {
                let q = (p - center).abs() - half;
                q.max(DVec3::ZERO).length() + q.x.max(q.y).max(q.z).min(0.0)
            }
            SdfShape::Torus {
                center,
                major,
                minor,
            } => {
                let q = p - center;
                let ring = (q.x * q.x + q.y * q.y).sqrt() - major;
                (ring * ring + q.z * q.z).sqrt() - minor
            }
        }
    }
}

/// Renders the z-depth (metres along the optical axis) of `shape` seen from `camera_to_world`
/// (camera looks along +z, y down, x right). Pixels that miss are 0.
pub fn render_depth(
    shape: &SdfShape,
    intrinsics: Intrinsics,
    width: usize,
    height: usize,
    camera_to_world: DMat4,
    max_depth: f64,
) -> DepthImage {
    let origin = camera_to_world.transform_point3(DVec3::ZERO);
    let metres = (0..height)
        .into_par_iter()
        .flat_map_iter(|v| {
            (0..width).map(move |u| {
                let ray_camera = DVec3::new(
                    (u as f64 - intrinsics.cx) / intrinsics.fx,
                    (v as f64 - intrinsics.cy) / intrinsics.fy,
                    1.0,
                );
                let direction = camera_to_world.transform_vector3(ray_camera).normalize();
                let mut t = 0.0;
                for _ in 0..256 {
                    let d = shape.distance(origin + direction * t);
                    if d.abs() < 1e-7 {
                        let z = t / ray_camera.length();
                        return if z <= max_depth { z as f32 } else { 0.0 };
                    }
                    t += d;
                    if t > max_depth * 2.0 {
                        break;
                    }
                }
                0.0
            })
        })
        .collect();
    DepthImage {
        width,
        height,
        metres,
    }
}

/// A camera-to-world pose at `eye` looking at `target` (camera +z forward, −y up).
pub fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> DMat4 {
    let forward = (target - eye).normalize();
    let right = forward.cross(up).normalize();
    let down = forward.cross(right);
    DMat4::from_cols(
        right.extend(0.0),
        down.extend(0.0),
        forward.extend(0.0),
        eye.extend(1.0),
    )
}

/// Writes a synthetic 7-Scenes-layout sequence of `shape` seen from `poses` into `dir`
/// (depth in millimetres, poses and intrinsics as text), for tests and benchmarks.
///
/// # Errors
/// `Error::Io` when a file cannot be written.
pub fn write_sequence(
    dir: &Path,
    shape: &SdfShape,
    intrinsics: Intrinsics,
    size: (usize, usize),
    poses: &[DMat4],
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let k = intrinsics;
    write_text(
        &dir.join("camera-intrinsics.txt"),
        &format!("{} 0 {}\n0 {} {}\n0 0 1\n", k.fx, k.cx, k.fy, k.cy),
    )?;
    for (i, pose) in poses.iter().enumerate() {
        let depth = render_depth(shape, intrinsics, size.0, size.1, *pose, 10.0);
        write_depth_png(&dir.join(format!("frame-{i:06}.depth.png")), &depth, 1000.0)?;
        let rows = pose.transpose().to_cols_array_2d();
        let text: String = rows
            .iter()
            .map(|r| format!("{:e} {:e} {:e} {:e}\n", r[0], r[1], r[2], r[3]))
            .collect();
        write_text(&dir.join(format!("frame-{i:06}.pose.txt")), &text)?;
    }
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(text.as_bytes())?;
    file.commit()
}
