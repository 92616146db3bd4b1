//! Range scans registered by a `.conf` file (the Stanford scanning repository's format): each
//! `bmesh FILE tx ty tz qx qy qz qw` line names a scan and its pose, with
//! p_world = R(q)⁻¹ · p + t; `mesh` lines (reference frames) and the `camera` line are
//! parsed and checked but name no scan. Normals are estimated in each scan's own frame, where the sensor
//! looks along −z from the +z side, oriented to face it, then moved to the world frame with the
//! positions, and all scans are merged into one stream.
//!
//! This module owns the `.conf` syntax and the per-scan loop. It does not read the scanner's
//! `range_grid` (neighbours come from k-NN, which works on any cloud) and does no plane fitting
//! itself (`estimate.rs`).

use std::fs;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};

use super::estimate::NormalParams;
use super::orient::Orientation;
use crate::core::{PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::{self, MeshSink, DEFAULT_CHUNK};

/// One scan of a `.conf` file: its file (resolved against the `.conf`'s folder) and pose.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanEntry {
    /// The scan's point file.
    pub file: PathBuf,
    /// Where the scan's frame sits in the world.
    pub translation: DVec3,
    /// The unit quaternion `q` of the line; the scan-to-world rotation is its inverse.
    pub rotation: DQuat,
}

impl ScanEntry {
    /// A scan-frame position in the world frame: R(q)⁻¹ · p + t.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        self.rotation.inverse() * p + self.translation
    }

    /// A scan-frame direction (normal) in the world frame: R(q)⁻¹ · n.
    pub fn direction_to_world(&self, n: DVec3) -> DVec3 {
        self.rotation.inverse() * n
    }
}

/// The scans of a `.conf` file, in file order, and the other lines of the format.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanSet {
    /// The scans, in file order.
    pub scans: Vec<ScanEntry>,
    /// `mesh NAME tx ty tz qx qy qz qw` lines: frames of reference meshes (a registered
    /// model, often absent from the scans' folder), kept for information and never read.
    pub references: Vec<ScanEntry>,
    /// The `camera tx ty tz qx qy qz qw` line's pose (the viewer's, not a scanner's), if any.
    pub camera: Option<(DVec3, DQuat)>,
}

/// Parses a `.conf` file (the scanalyze format): `bmesh FILE pose` lines are the scans,
/// `mesh NAME pose` lines reference frames and `camera pose` the viewer, where a pose is
/// `tx ty tz qx qy qz qw`; blank lines and `#` comments are skipped.
///
/// # Errors
/// `Error::Io` when the file cannot be read; `Error::Syntax` (with the line) for a line that
/// is not a keyword followed by a name (for `bmesh` and `mesh`) and seven finite numbers, a
/// zero quaternion, an unknown keyword, or a file without any `bmesh` line.
pub fn read_conf(path: &Path) -> Result<ScanSet> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let folder = path.parent().unwrap_or(Path::new("."));
    let mut set = ScanSet::default();
    let mut lines = 0;
    for (index, line) in text.lines().enumerate() {
        let number = index as u64 + 1;
        lines = number;
        let mut words = line.split_whitespace();
        let syntax = |message: String| Error::syntax(path, number, message);
        match words.next() {
            None => continue,
            Some(w) if w.starts_with('#') => continue,
            Some("camera") => {
                let (translation, rotation) =
                    parse_pose("camera", &words.collect::<Vec<_>>()).map_err(syntax)?;
                set.camera = Some((translation, rotation));
            }
            Some(keyword @ ("bmesh" | "mesh")) => {
                let entry = parse_mesh_line(keyword, words.collect(), folder).map_err(syntax)?;
                if keyword == "bmesh" {
                    set.scans.push(entry);
                } else {
                    set.references.push(entry);
                }
            }
            Some(other) => {
                return Err(syntax(format!(
                    "unknown keyword {other:?}; expected \"bmesh\", \"mesh\" or \"camera\""
                )))
            }
        }
    }
    if set.scans.is_empty() {
        return Err(Error::syntax(
            path,
            lines.max(1),
            "no `bmesh FILE tx ty tz qx qy qz qw` line: the file lists no scans",
        ));
    }
    Ok(set)
}

/// A `bmesh` or `mesh` line after its keyword: a file name and a pose.
fn parse_mesh_line(
    keyword: &str,
    words: Vec<&str>,
    folder: &Path,
) -> std::result::Result<ScanEntry, String> {
    let [file, rest @ ..] = words.as_slice() else {
        return Err(format!("{keyword} line without a file name"));
    };
    let (translation, rotation) = parse_pose(&format!("{keyword} {file}"), rest)?;
    Ok(ScanEntry {
        file: folder.join(file),
        translation,
        rotation,
    })
}

/// `tx ty tz qx qy qz qw`: a translation and a unit quaternion (normalised here).
fn parse_pose(what: &str, words: &[&str]) -> std::result::Result<(DVec3, DQuat), String> {
    if words.len() != 7 {
        return Err(format!(
            "{what}: expected 7 numbers (tx ty tz qx qy qz qw), found {}",
            words.len()
        ));
    }
    let mut v = [0.0f64; 7];
    for (slot, word) in v.iter_mut().zip(words) {
        *slot = word
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{what}: {word:?} is not a finite number"))?;
    }
    let q = DQuat::from_xyzw(v[3], v[4], v[5], v[6]);
    let length = q.length();
    if !length.is_finite() || length < 1e-9 {
        return Err(format!("{what}: the quaternion is zero or too large"));
    }
    Ok((DVec3::new(v[0], v[1], v[2]), q.normalize()))
}

/// The schema of merged scans: float positions and normals, `confidence` and `scan_id`.
pub fn scan_schema() -> PointSchema {
    PointSchema {
        position_type: ScalarType::F32,
        normal_type: Some(ScalarType::F32),
        has_colors: false,
        extras: vec![
            ("confidence".into(), ScalarType::F32),
            ("scan_id".into(), ScalarType::U16),
        ],
    }
}

/// Estimates normals scan by scan (in memory per scan), orients each toward its sensor
/// (+z of the scan's frame), moves points and normals to the world frame and writes them to
/// `sink` in the schema `scan_schema`, then finishes the sink. Returns the number of points.
///
/// # Errors
/// A scan that cannot be read, more than 65,536 scans, non-finite coordinates, and the
/// sink's errors.
pub fn estimate_scans(
    set: &ScanSet,
    params: &NormalParams,
    mut sink: Box<dyn MeshSink>,
) -> Result<u64> {
    let mut total = 0u64;
    for (id, scan) in set.scans.iter().enumerate() {
        let id = u16::try_from(id)
            .map_err(|_| Error::InvalidArgument("more than 65,536 scans".into()))?;
        let positions = read_positions(&scan.file)?;
        let estimate =
            super::estimate_oriented(&positions, params, &Orientation::Direction(DVec3::Z))?;
        let chunk = PointChunk {
            positions: positions.iter().map(|p| scan.to_world(*p)).collect(),
            normals: estimate
                .normals
                .iter()
                .map(|n| scan.direction_to_world(*n))
                .collect(),
            colors: Vec::new(),
            extras: vec![estimate.confidence, vec![f64::from(id); positions.len()]],
        };
        total += chunk.len() as u64;
        sink.write_vertices(&chunk)?;
    }
    sink.finish()?;
    Ok(total)
}

/// Reads all positions of a (small) cloud.
///
/// # Errors
/// As `io::open_points` and the reader.
pub fn read_positions(path: &Path) -> Result<Vec<DVec3>> {
    let mut source = io::open_points(path)?;
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut positions = Vec::new();
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        positions.extend_from_slice(&chunk.positions);
    }
    Ok(positions)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conf(text: &str) -> Result<ScanSet> {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("x.conf");
        fs::write(&path, text).expect("write");
        read_conf(&path)
    }

    #[test]
    fn conf_lines_parse_and_camera_and_mesh_lines_name_no_scan() {
        let set = conf(
            "camera 1 2 3 0 0 0 1\n\nmesh model.ply 0 0 0 0 0 0 1\r\n# note\nbmesh a.ply 1 2 3 0 0 0 2\n",
        )
        .expect("valid");
        assert_eq!(set.scans.len(), 1);
        assert_eq!(set.references.len(), 1);
        assert!(set.references[0].file.ends_with("model.ply"));
        assert_eq!(set.camera.map(|c| c.0), Some(DVec3::new(1.0, 2.0, 3.0)));
        let scan = &set.scans[0];
        assert!(scan.file.ends_with("a.ply"));
        assert_eq!(scan.translation, DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(scan.to_world(DVec3::X), DVec3::new(2.0, 2.0, 3.0));
    }

    #[test]
    fn world_transform_is_the_inverse_rotation_then_translation() {
        // q: +90° about z; its inverse takes +y to +x.
        let q = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2);
        let scan = ScanEntry {
            file: PathBuf::new(),
            translation: DVec3::Z,
            rotation: q,
        };
        let p = scan.to_world(DVec3::Y);
        assert!((p - DVec3::new(1.0, 0.0, 1.0)).length() < 1e-12, "{p:?}");
    }

    #[test]
    fn malformed_conf_lines_name_the_line() {
        for (bad, expected) in [
            ("bmesh\n", 1),
            ("bmesh a.ply 1 2 3\n", 1),
            ("bmesh a.ply 1 2 3 0 0 0 x\n", 1),
            ("bmesh a.ply 1 2 3 0 0 0 0\n", 1),
            ("\nmesh a.ply 0 0 0\nbmesh a.ply 0 0 0 0 0 0 1\n", 2),
            ("camera 1 2 3\nbmesh a.ply 0 0 0 0 0 0 1\n", 1),
            ("bmesh a.ply 0 0 0 0 0 0 1\nscan b.ply\n", 2),
            ("camera 0 0 0 0 0 0 1\n", 1),
        ] {
            match conf(bad) {
                Err(Error::Syntax { line, .. }) => assert_eq!(line, expected, "{bad:?}"),
                other => panic!("{bad:?}: expected a syntax error, got {other:?}"),
            }
        }
    }
}
