//! Where ingest reads points from: the `Inputs` trait (a fixed, ordered list of sources that
//! can be reopened, because a resumed job reads an input again from its start), files opened
//! through `crate::io::open_points`, and a synthetic cloud for tests and benchmarks.
//!
//! The synthetic cloud is named `synthetic:sphere:N[:bad=K]`: `N` points on a sphere of
//! radius 2 around (1, 2, 3) with exact normals, deterministic, and with every `K`-th point
//! made invalid (NaN position, or zero normal) when `bad=K` is given. It lets the CLI and
//! the benchmarks run without any reader and with no file I/O.
//!
//! Inputs do not filter or transform points; the passes do.

use std::path::PathBuf;

use glam::DVec3;

use crate::core::{PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::{PointSource, SourceInfo};
use crate::job::InputIdentity;

/// An ordered list of point sources that can each be opened any number of times and give
/// the same points every time.
pub trait Inputs: Sync {
    /// Number of inputs.
    fn len(&self) -> usize;

    /// True when there is no input.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A name for messages.
    fn name(&self, index: usize) -> String;

    /// What identifies input `index` (to refuse a changed input on an existing job).
    ///
    /// # Errors
    /// `Error::Io` when a file cannot be inspected.
    fn identity(&self, index: usize) -> Result<InputIdentity>;

    /// Opens input `index` from its start.
    ///
    /// # Errors
    /// Whatever opening the source fails with (missing file, bad header).
    fn open(&self, index: usize) -> Result<Box<dyn PointSource>>;

    /// The file input `index` is read from, when it is one (its bytes may then be read
    /// directly, e.g. memory-mapped, instead of through `open`).
    fn path(&self, _index: usize) -> Option<PathBuf> {
        None
    }
}

/// Inputs given on the command line: file paths, or `synthetic:` names.
pub struct FileInputs {
    paths: Vec<PathBuf>,
}

impl FileInputs {
    /// The inputs at `paths`, in order.
    pub fn new(paths: Vec<PathBuf>) -> FileInputs {
        FileInputs { paths }
    }

    fn synthetic(&self, index: usize) -> Option<Result<SyntheticSphere>> {
        let text = self.paths[index].to_str()?;
        text.starts_with("synthetic:")
            .then(|| SyntheticSphere::parse(text))
    }
}

impl Inputs for FileInputs {
    fn len(&self) -> usize {
        self.paths.len()
    }

    fn name(&self, index: usize) -> String {
        self.paths[index].display().to_string()
    }

    fn identity(&self, index: usize) -> Result<InputIdentity> {
        match self.synthetic(index) {
            Some(s) => Ok(InputIdentity::of_name(&s?.name())),
            None => InputIdentity::of_file(&self.paths[index]),
        }
    }

    fn open(&self, index: usize) -> Result<Box<dyn PointSource>> {
        match self.synthetic(index) {
            Some(s) => Ok(Box::new(s?)),
            None => crate::io::open_points(&self.paths[index]),
        }
    }

    fn path(&self, index: usize) -> Option<PathBuf> {
        match self.synthetic(index) {
            Some(_) => None,
            None => Some(self.paths[index].clone()),
        }
    }
}

/// Sources made in memory, e.g. by tests: each `open` calls the function again.
pub struct SourceInputs<F> {
    names: Vec<String>,
    make: F,
}

impl<F> SourceInputs<F>
where
    F: Fn(usize) -> Result<Box<dyn PointSource>> + Sync,
{
    /// `names.len()` inputs; input `i` is opened with `make(i)`.
    pub fn new(names: Vec<String>, make: F) -> Self {
        SourceInputs { names, make }
    }
}

impl<F> Inputs for SourceInputs<F>
where
    F: Fn(usize) -> Result<Box<dyn PointSource>> + Sync,
{
    fn len(&self) -> usize {
        self.names.len()
    }
    fn name(&self, index: usize) -> String {
        self.names[index].clone()
    }
    fn identity(&self, index: usize) -> Result<InputIdentity> {
        Ok(InputIdentity::of_name(&self.names[index]))
    }
    fn open(&self, index: usize) -> Result<Box<dyn PointSource>> {
        (self.make)(index)
    }
}

/// A deterministic cloud on a sphere with exact normals (see the module docs for its name).
#[derive(Clone, Debug)]
pub struct SyntheticSphere {
    count: u64,
    bad_every: u64,
    next: u64,
    schema: PointSchema,
}

impl SyntheticSphere {
    /// `count` points; every `bad_every`-th invalid (0: none).
    pub fn new(count: u64, bad_every: u64) -> SyntheticSphere {
        SyntheticSphere {
            count,
            bad_every,
            next: 0,
            schema: PointSchema {
                normal_type: Some(ScalarType::F32),
                ..PointSchema::positions(ScalarType::F32)
            },
        }
    }

    /// Parses `synthetic:sphere:N[:bad=K]`.
    ///
    /// # Errors
    /// `Error::InvalidArgument` for anything else.
    pub fn parse(text: &str) -> Result<SyntheticSphere> {
        let bad = || {
            Error::InvalidArgument(format!(
                "{text:?}: expected synthetic:sphere:N or synthetic:sphere:N:bad=K"
            ))
        };
        let mut parts = text.split(':');
        if parts.next() != Some("synthetic") || parts.next() != Some("sphere") {
            return Err(bad());
        }
        let count = parts.next().and_then(|n| n.parse().ok()).ok_or_else(bad)?;
        let bad_every = match parts.next() {
            None => 0,
            Some(p) => p
                .strip_prefix("bad=")
                .and_then(|k| k.parse().ok())
                .ok_or_else(bad)?,
        };
        if parts.next().is_some() {
            return Err(bad());
        }
        Ok(SyntheticSphere::new(count, bad_every))
    }

    /// The canonical name.
    pub fn name(&self) -> String {
        if self.bad_every == 0 {
            format!("synthetic:sphere:{}", self.count)
        } else {
            format!("synthetic:sphere:{}:bad={}", self.count, self.bad_every)
        }
    }

    /// Point `i`: position and normal.
    pub fn point(&self, i: u64) -> (DVec3, DVec3) {
        // Spherical Fibonacci lattice: even cover, no randomness.
        let t = (i as f64 + 0.5) / self.count.max(1) as f64;
        let z = 1.0 - 2.0 * t;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let a = i as f64 * 2.399_963_229_728_653;
        let normal = DVec3::new(r * a.cos(), r * a.sin(), z);
        let position = DVec3::new(1.0, 2.0, 3.0) + normal * 2.0;
        if self.bad_every > 0 && i % self.bad_every == self.bad_every - 1 {
            if (i / self.bad_every) % 2 == 0 {
                return (DVec3::new(f64::NAN, 0.0, 0.0), normal);
            }
            return (position, DVec3::ZERO);
        }
        (position, normal)
    }
}

impl PointSource for SyntheticSphere {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        Some(self.count)
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        chunk.clear();
        let n = (self.count - self.next).min(max as u64);
        for i in self.next..self.next + n {
            let (p, nrm) = self.point(i);
            chunk.positions.push(p);
            chunk.normals.push(nrm);
        }
        self.next += n;
        Ok(n as usize)
    }

    fn info(&self) -> SourceInfo {
        SourceInfo {
            format: "synthetic".into(),
            encoding: "generated".into(),
            ..SourceInfo::default()
        }
    }
}
