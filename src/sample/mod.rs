//! Test clouds with exact normals: area-uniform samples of analytic shapes (sphere, torus,
//! box, and a genus-2 double torus) and of a mesh's surface, with optional noise, drawn in
//! seeded chunks so a cloud is reproducible byte for byte and can be arbitrarily large.
//!
//! The shapes also expose their exact signed distance, normals, genus, area and volume, so
//! that later stages can measure a reconstruction against the true surface. This module does
//! no file I/O: `octosurf sample` streams the chunks into an `io::MeshSink`.
//!
//! `scan` makes virtual range scans (rays from sensors around a shape: sphere-traced on an
//! analytic shape, cast on a mesh by `raycast`); `uneven` makes one half of a cloud sparser;
//! `terrain` an airborne-lidar-like terrain with buildings (an open surface).
//!
//! Entry points: `Shape::standard`, `virtual_scan`, `MeshSampler::new`, `MeshRayCaster::new`,
//! `Uneven::new`, `stream_samples`, `sample_points`.

mod double_torus;
mod mesh;
mod noise;
mod raycast;
mod rng;
mod scan;
mod shapes;
mod stream;
mod surface;
mod terrain;
mod uneven;

pub use double_torus::DoubleTorus;
pub use mesh::MeshSampler;
pub use noise::Noise;
pub use raycast::{MeshRayCaster, RayHit};
pub use rng::Rng;
pub use scan::{sensor_positions, virtual_scan, RayTarget, ScanOptions};
pub use shapes::{Cuboid, Shape, Sphere, Torus, SHAPE_NAMES};
pub use stream::{sample_chunk, sample_points, stream_samples, SampleOptions, SAMPLE_CHUNK};
pub use surface::{PointSampler, Surface};
pub use terrain::{Building, Terrain};
pub use uneven::Uneven;
