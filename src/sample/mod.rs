//! Test clouds with exact normals: area-uniform samples of analytic shapes (sphere, torus,
//! box, and a genus-2 double torus) and of a mesh's surface, with optional noise, drawn in
//! seeded chunks so a cloud is reproducible byte for byte and can be arbitrarily large.
//!
//! The shapes also expose their exact signed distance, normals, genus, area and volume, so
//! that later stages can measure a reconstruction against the true surface. This module does
//! no file I/O: `octosurf sample` streams the chunks into an `io::MeshSink`.
//!
//! `scan` makes virtual range scans (sphere-traced rays from sensors around a shape).
//!
//! Entry points: `Shape::standard`, `virtual_scan`, `MeshSampler::new`, `stream_samples`, `sample_points`.

mod double_torus;
mod mesh;
mod noise;
mod rng;
mod scan;
mod shapes;
mod stream;

pub use double_torus::DoubleTorus;
pub use mesh::MeshSampler;
pub use noise::Noise;
pub use rng::Rng;
pub use scan::{sensor_positions, virtual_scan, ScanOptions};
pub use shapes::{Cuboid, PointSampler, Shape, Sphere, Surface, Torus, SHAPE_NAMES};
pub use stream::{sample_chunk, sample_points, stream_samples, SampleOptions, SAMPLE_CHUNK};
