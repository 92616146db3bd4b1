//! The sparse TSDF volume and the fusion of one depth frame into it (Curless & Levoy 1996;
//! KinectFusion, Newcombe et al. 2011), over voxel blocks found by hashing block coordinates
//! (Nießner et al. 2013).
//!
//! Only blocks of `BLOCK`³ voxels that some frame's truncation band touched exist. Each voxel
//! keeps a truncated signed distance in units of the truncation (`+1` free space in front of
//! the surface, `−1` just behind it), a weight, and optionally a colour. Fusing a frame
//! (1) collects the blocks its rays' bands cross, (2) updates every voxel of those blocks by
//! projecting it into the image: the running weighted average of `min(1, (d − z) / T)` where
//! `d` is the measured depth at the voxel's pixel and `z` the voxel's depth (projective
//! distance); voxels more than `T` behind the surface are left alone. Blocks are independent,
//! so the update runs in parallel and the result does not depend on the thread count.
//!
//! Where the blocks live (memory or the job's spill log) is `blocks`'s business.
//!
//! # References
//! - B. Curless, M. Levoy, "A Volumetric Method for Building Complex Models from Range
//!   Images", SIGGRAPH 1996.
//! - R. Newcombe et al., "KinectFusion: Real-Time Dense Surface Mapping and Tracking", 2011.
//! - M. Nießner et al., "Real-time 3D Reconstruction at Scale using Voxel Hashing", 2013.

use glam::{DMat4, DVec3, Vec3};
use rayon::prelude::*;

use crate::tsdf::frames::{ColorImage, DepthImage, Intrinsics};

/// Voxels per block edge.
pub const BLOCK: usize = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;

/// Integer coordinates of a block (voxel coordinates divided by `BLOCK`, rounded down).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct BlockKey(pub [i32; 3]);

impl BlockKey {
    /// Packs the key into one `u64` (21 bits per axis, offset so negatives sort correctly).
    pub fn pack(self) -> u64 {
        let enc = |c: i32| (i64::from(c) + (1 << 20)) as u64 & 0x1f_ffff;
        (enc(self.0[2]) << 42) | (enc(self.0[1]) << 21) | enc(self.0[0])
    }

    /// Inverse of `pack`.
    pub fn unpack(packed: u64) -> BlockKey {
        let dec = |bits: u64| ((bits & 0x1f_ffff) as i64 - (1 << 20)) as i32;
        BlockKey([dec(packed), dec(packed >> 21), dec(packed >> 42)])
    }
}

/// One block's voxels, x fastest, then y, then z.
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    /// The truncated signed distance per voxel.
    pub tsdf: Vec<f32>,
    /// The accumulated weight per voxel.
    pub weight: Vec<f32>,
    /// Empty when colour is not fused.
    pub color: Vec<[u8; 3]>,
}

impl Block {
    /// A block nobody has observed (weight 0 everywhere).
    pub fn empty(with_color: bool) -> Block {
        Block {
            tsdf: vec![1.0; BLOCK_VOXELS],
            weight: vec![0.0; BLOCK_VOXELS],
            color: if with_color {
                vec![[0; 3]; BLOCK_VOXELS]
            } else {
                Vec::new()
            },
        }
    }
}

/// Index of voxel `(x, y, z)` inside a block.
pub fn voxel_index(x: usize, y: usize, z: usize) -> usize {
    x + BLOCK * (y + BLOCK * z)
}

/// The voxel edge length (metres) when none is given (`octosurf fuse --voxel`, Python's
/// `fuse(voxel=...)`, [`FusionParams::default`]).
pub const DEFAULT_VOXEL: f64 = 0.01;

/// Fusion parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FusionParams {
    /// Voxel edge length (metres).
    pub voxel: f64,
    /// Truncation distance T (metres); default 3 voxels.
    pub truncation: f64,
    /// Depths beyond this are ignored (metres).
    pub max_depth: f64,
    /// Weights stop growing here, so that a changing scene can still update.
    pub max_weight: f32,
}

impl FusionParams {
    /// Defaults for a voxel size: truncation 3 voxels, max depth 4 m, weight cap 128.
    pub fn with_voxel(voxel: f64) -> FusionParams {
        FusionParams {
            voxel,
            truncation: 3.0 * voxel,
            max_depth: 4.0,
            max_weight: 128.0,
        }
    }
}

impl Default for FusionParams {
    /// [`FusionParams::with_voxel`] of [`DEFAULT_VOXEL`].
    fn default() -> Self {
        FusionParams::with_voxel(DEFAULT_VOXEL)
    }
}

/// A depth frame ready to fuse: image, camera, pose, and a per-pixel confidence.
pub struct FrameView<'a> {
    /// The depth image.
    pub depth: &'a DepthImage,
    /// Its colour image, when fusing colour.
    pub color: Option<&'a ColorImage>,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Camera-to-world transform (metres).
    pub camera_to_world: DMat4,
    /// The inverse of `camera_to_world`, computed once per frame.
    pub world_to_camera: DMat4,
    /// Per-pixel weight of an observation: the cosine between the viewing ray and the surface
    /// normal estimated from neighbouring depths (0 where it cannot be estimated).
    pub confidence: Vec<f32>,
}

/// Smallest confidence an observation gets: grazing views still count, a little.
const MIN_CONFIDENCE: f32 = 0.05;

impl<'a> FrameView<'a> {
    /// A frame with its confidence computed from the depth image.
    pub fn new(
        depth: &'a DepthImage,
        color: Option<&'a ColorImage>,
        intrinsics: Intrinsics,
        camera_to_world: DMat4,
    ) -> Self {
        FrameView {
            depth,
            color,
            intrinsics,
            camera_to_world,
            world_to_camera: camera_to_world.inverse(),
            confidence: view_confidence(depth, intrinsics),
        }
    }
}

/// The cosine between each pixel's ray and the surface normal from central differences of
/// the back-projected depth image. Grazing observations carry the largest projective-distance
/// error, so they are weighted down (Curless & Levoy weight by the same angle).
pub fn view_confidence(depth: &DepthImage, k: Intrinsics) -> Vec<f32> {
    let (w, h) = (depth.width, depth.height);
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    // Ray slopes per column and per row, so back-projection is two multiplications.
    let slope_x: Vec<f32> = (0..w).map(|u| (u as f32 - cx) / fx).collect();
    let slope_y: Vec<f32> = (0..h).map(|v| (v as f32 - cy) / fy).collect();
    let point = |u: usize, v: usize| {
        let d = depth.metres[v * w + u];
        Vec3::new(slope_x[u] * d, slope_y[v] * d, d)
    };
    let mut confidence = vec![MIN_CONFIDENCE; w * h];
    confidence
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(v, row)| {
            if v == 0 || v + 1 >= h {
                return;
            }
            for (u, out) in row.iter_mut().enumerate().take(w.saturating_sub(1)).skip(1) {
                let at = |u: usize, v: usize| depth.metres[v * w + u];
                if at(u, v) <= 0.0
                    || at(u - 1, v) <= 0.0
                    || at(u + 1, v) <= 0.0
                    || at(u, v - 1) <= 0.0
                    || at(u, v + 1) <= 0.0
                {
                    continue;
                }
                let c = point(u, v);
                let normal =
                    (point(u + 1, v) - point(u - 1, v)).cross(point(u, v + 1) - point(u, v - 1));
                let norms = normal.length_squared() * c.length_squared();
                if norms > 0.0 {
                    *out = (normal.dot(c).abs() / norms.sqrt()).max(MIN_CONFIDENCE);
                }
            }
        });
    confidence
}

/// `x.floor() as i32` without a libm call (the default x86-64 target has no SSE4.1 `roundsd`).
#[inline]
fn floor_i32(x: f64) -> i32 {
    let truncated = x as i32;
    truncated - i32::from(x < f64::from(truncated))
}

/// Pixel stride of the block search (in both directions).
const ALLOCATION_STRIDE: usize = 2;

/// The blocks whose voxels a frame's truncation band can reach, sorted and deduplicated.
pub fn touched_blocks(frame: &FrameView<'_>, params: &FusionParams) -> Vec<BlockKey> {
    let inv_block = 1.0 / (params.voxel * BLOCK as f64);
    let k = frame.intrinsics;
    let origin = frame.camera_to_world.transform_point3(DVec3::ZERO);
    let depth = frame.depth;
    let slope_x: Vec<f64> = (0..depth.width).map(|u| (u as f64 - k.cx) / k.fx).collect();
    // Samples along each ray's band, at most half a block apart.
    let steps = (4.0 * params.truncation * inv_block).ceil().max(1.0) as i32;
    let spacing = 2.0 * params.truncation / f64::from(steps);
    let max_depth = params.max_depth as f32;
    // Blocks are many pixels wide at any useful depth, so every other pixel finds them all.
    let mut packed: Vec<u64> = (0..depth.height)
        .into_par_iter()
        .step_by(ALLOCATION_STRIDE)
        .flat_map_iter(|v| {
            let mut row = Vec::new();
            let slope_y = (v as f64 - k.cy) / k.fy;
            for u in (0..depth.width).step_by(ALLOCATION_STRIDE) {
                let d = depth.metres[v * depth.width + u];
                if d <= 0.0 || d > max_depth {
                    continue;
                }
                let ray_camera = DVec3::new(slope_x[u], slope_y, 1.0);
                let surface = frame
                    .camera_to_world
                    .transform_point3(ray_camera * f64::from(d));
                let direction = (surface - origin).normalize_or_zero();
                for s in 0..=steps {
                    let p = (surface + direction * (f64::from(s) * spacing - params.truncation))
                        * inv_block;
                    let key = BlockKey([floor_i32(p.x), floor_i32(p.y), floor_i32(p.z)]);
                    row.push(key.pack());
                }
            }
            row.sort_unstable();
            row.dedup();
            row
        })
        .collect();
    packed.par_sort_unstable();
    packed.dedup();
    packed.into_iter().map(BlockKey::unpack).collect()
}

/// Fuses `frame` into one block. Returns true when some voxel changed.
pub fn integrate_block(
    key: BlockKey,
    block: &mut Block,
    frame: &FrameView<'_>,
    params: &FusionParams,
) -> bool {
    let world_to_camera = frame.world_to_camera;
    let k = frame.intrinsics;
    let voxel = params.voxel;
    let base = DVec3::new(
        f64::from(key.0[0]) * BLOCK as f64,
        f64::from(key.0[1]) * BLOCK as f64,
        f64::from(key.0[2]) * BLOCK as f64,
    ) * voxel;
    // Voxel centres sit at integer voxel coordinates times `voxel`; march in camera space.
    let origin = world_to_camera.transform_point3(base).as_vec3();
    let step_x = world_to_camera
        .transform_vector3(DVec3::X * voxel)
        .as_vec3();
    let step_y = world_to_camera
        .transform_vector3(DVec3::Y * voxel)
        .as_vec3();
    let step_z = world_to_camera
        .transform_vector3(DVec3::Z * voxel)
        .as_vec3();
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    let truncation = params.truncation as f32;
    let inv_truncation = 1.0 / truncation;
    let max_depth = params.max_depth as f32;
    let (width, height) = (frame.depth.width as f32, frame.depth.height as f32);
    if !block_may_see_image(
        origin,
        [step_x, step_y, step_z],
        (fx, fy, cx, cy),
        (width, height),
    ) {
        return false;
    }
    let image_width = frame.depth.width;
    let mut changed = false;
    let with_color = frame.color.is_some() && !block.color.is_empty();
    // Branch-free voxel update: whether a voxel is observed is data-dependent and poorly
    // predicted, so every voxel computes its update and keeps it only when observed.
    for z in 0..BLOCK {
        for y in 0..BLOCK {
            let mut p: Vec3 = origin + step_y * y as f32 + step_z * z as f32;
            for x in 0..BLOCK {
                if x > 0 {
                    p += step_x;
                }
                // Nearest pixel: floor(x + 0.5), as a cast once the value is known positive.
                // Behind the camera u and v are negative or NaN, and fail the test below.
                let inv_z = 1.0 / p.z;
                let u = fx * p.x * inv_z + cx + 0.5;
                let v = fy * p.y * inv_z + cy + 0.5;
                let inside = p.z > 0.0 && u >= 0.0 && v >= 0.0 && u < width && v < height;
                let pixel = if inside {
                    v as usize * image_width + u as usize
                } else {
                    0
                };
                let d = frame.depth.metres.get(pixel).copied().unwrap_or(0.0);
                let sdf = d - p.z;
                let observed_here = inside & (d > 0.0) & (d <= max_depth) & (sdf >= -truncation);
                let value = (sdf * inv_truncation).min(1.0);
                let observed = frame.confidence.get(pixel).copied().unwrap_or(1.0);
                let i = voxel_index(x, y, z);
                let w = block.weight[i];
                let new_weight = w + observed;
                let fused = (block.tsdf[i] * w + value * observed) / new_weight;
                block.tsdf[i] = if observed_here { fused } else { block.tsdf[i] };
                block.weight[i] = if observed_here {
                    new_weight.min(params.max_weight)
                } else {
                    w
                };
                changed |= observed_here;
                if with_color && observed_here {
                    if let (Some(color), Some(old)) = (frame.color, block.color.get(i).copied()) {
                        if let Some(&c) = color.rgb.get(pixel) {
                            let blend = |o: u8, n: u8| {
                                ((f32::from(o) * w + f32::from(n) * observed) / new_weight).round()
                                    as u8
                            };
                            block.color[i] = [
                                blend(old[0], c[0]),
                                blend(old[1], c[1]),
                                blend(old[2], c[2]),
                            ];
                        }
                    }
                }
            }
        }
    }
    changed
}

/// False when no voxel centre of the block (corner `origin`, axis steps of one voxel, in camera
/// space) can project into the image: all 8 corners behind the camera, or all beyond one
/// image border. Projection is monotone along each border's half-space, so the hull test on
/// the 8 corners is exact for the voxel centres inside.
fn block_may_see_image(
    origin: Vec3,
    steps: [Vec3; 3],
    (fx, fy, cx, cy): (f32, f32, f32, f32),
    (width, height): (f32, f32),
) -> bool {
    let last = (BLOCK - 1) as f32;
    let mut outside = [true; 5];
    for corner in 0..8 {
        let p = origin
            + steps[0] * if corner & 1 != 0 { last } else { 0.0 }
            + steps[1] * if corner & 2 != 0 { last } else { 0.0 }
            + steps[2] * if corner & 4 != 0 { last } else { 0.0 };
        // The image is u in [-0.5, width - 0.5), v likewise: as half-spaces in camera space.
        let left = fx * p.x + (cx + 0.5) * p.z >= 0.0;
        let right = fx * p.x + (cx + 0.5 - width) * p.z < 0.0;
        let top = fy * p.y + (cy + 0.5) * p.z >= 0.0;
        let bottom = fy * p.y + (cy + 0.5 - height) * p.z < 0.0;
        outside[0] &= p.z <= 0.0;
        outside[1] &= !left;
        outside[2] &= !right;
        outside[3] &= !top;
        outside[4] &= !bottom;
    }
    !outside.iter().any(|&o| o)
}

/// The block and voxel-in-block of integer voxel coordinates.
pub fn split_voxel(voxel: [i64; 3]) -> (BlockKey, usize) {
    let b = BLOCK as i64;
    let key = BlockKey([
        voxel[0].div_euclid(b) as i32,
        voxel[1].div_euclid(b) as i32,
        voxel[2].div_euclid(b) as i32,
    ]);
    let local = voxel_index(
        voxel[0].rem_euclid(b) as usize,
        voxel[1].rem_euclid(b) as usize,
        voxel[2].rem_euclid(b) as usize,
    );
    (key, local)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_keys_pack_and_sort_like_coordinates() {
        let keys = [
            BlockKey([-3, 0, 0]),
            BlockKey([2, -1, 0]),
            BlockKey([0, 0, -5]),
            BlockKey([1000, -1000, 77]),
        ];
        for k in keys {
            assert_eq!(BlockKey::unpack(k.pack()), k);
        }
        assert!(BlockKey([-3, 0, 0]).pack() < BlockKey([-2, 0, 0]).pack());
    }

    #[test]
    fn a_flat_wall_gives_distances_along_the_view_axis() {
        let width = 64;
        let height = 48;
        let depth = DepthImage {
            width,
            height,
            metres: vec![1.0; width * height],
        };
        let intrinsics = Intrinsics {
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
        };
        let frame = FrameView::new(&depth, None, intrinsics, DMat4::IDENTITY);
        let params = FusionParams::with_voxel(0.01);
        let blocks = touched_blocks(&frame, &params);
        assert!(!blocks.is_empty());
        let key = BlockKey([0, 0, 12]); // z from 0.96 to 1.03 m
        assert!(blocks.contains(&key));
        let mut block = Block::empty(false);
        assert!(integrate_block(key, &mut block, &frame, &params));
        for z in 0..BLOCK {
            let voxel_z = (96 + z) as f32 * 0.01;
            let expected = ((1.0 - voxel_z) / params.truncation as f32).min(1.0);
            let i = voxel_index(0, 0, z);
            assert!(
                (block.tsdf[i] - expected).abs() < 1e-4,
                "z {z}: {} vs {expected}",
                block.tsdf[i]
            );
            assert!(
                (block.weight[i] - 1.0).abs() < 1e-3,
                "a wall seen head-on has full weight"
            );
        }
    }
}
