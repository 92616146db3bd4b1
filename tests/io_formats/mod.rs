//! OFF, OBJ, XYZ, PCD and LAS/LAZ: the shared data files read with the right counts and
//! values, malformed inputs fail with errors naming the line, and every writer/reader pair
//! round-trips random clouds and meshes (exactly for text and binary, within the scale for
//! LAS). Also the LZF codec behind PCD's `binary_compressed`.

use std::fs;
use std::path::{Path, PathBuf};

use glam::DVec3;
use proptest::prelude::*;

use octosurf::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};
use octosurf::io::pcd::{PcdEncoding, PcdReader, PcdWriter};
use octosurf::io::{self, MeshSink, WriteOptions};
use octosurf::Error;

use crate::common::{shared_data, shared_file};

fn read(path: &Path) -> PolyMesh {
    io::read_mesh(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn write(path: &Path, mesh: &PolyMesh, ascii: bool) {
    io::write_mesh(path, mesh, &WriteOptions { ascii })
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// Every file under `dir` (recursively) whose extension is `ext`.
fn files_with_extension(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).expect("readable folder") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case(ext))
            {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

/// Reads vertices and faces to the end, returning the counts or the first error.
fn read_counts(path: &Path) -> octosurf::Result<(u64, u64, Option<u64>, Option<u64>)> {
    let mut source = io::open_mesh(path)?;
    let (declared_v, declared_f) = (source.point_count(), source.face_count());
    let mut chunk = PointChunk::default();
    let mut vertices = 0u64;
    while source.read_chunk(&mut chunk, 1000)? > 0 {
        vertices += chunk.len() as u64;
    }
    let mut faces = FaceList::new();
    let mut face_total = 0u64;
    while source.read_faces(&mut faces, 1000)? > 0 {
        face_total += faces.len() as u64;
    }
    Ok((vertices, face_total, declared_v, declared_f))
}

/// The `vertices faces` counts of an OFF header, found independently of the reader: the
/// first two integers after the keyword, comments removed.
fn off_header_counts(path: &Path) -> (u64, u64) {
    let text = fs::read_to_string(path).expect("text");
    let mut numbers = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or_default())
        .flat_map(|l| l.split_whitespace())
        .map(|t| t.rsplit("OFF").next().unwrap_or_default())
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<u64>().expect("header count"));
    (
        numbers.next().expect("vertex count"),
        numbers.next().expect("face count"),
    )
}

#[test]
fn every_shared_off_file_reads_with_its_header_counts_and_invalid_ones_fail() {
    let Some(data) = shared_data() else { return };
    let files = files_with_extension(&data.join("formats"), "off");
    assert!(files.len() >= 5, "found {files:?}");
    for path in files {
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        let result = read_counts(&path);
        if name.contains("invalid") {
            assert!(result.is_err(), "{} should be rejected", path.display());
            continue;
        }
        let (v, f, declared_v, declared_f) =
            result.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(
            (Some(v), Some(f)),
            (declared_v, declared_f),
            "{}",
            path.display()
        );
        assert_eq!((v, f), off_header_counts(&path), "{}", path.display());
    }
}

#[test]
fn off_with_comments_and_face_colours_reads_a_cube() {
    let Some(path) = shared_file("formats/trimesh/comments.off") else {
        return;
    };
    let mesh = read(&path);
    assert_eq!((mesh.vertex_count(), mesh.face_count()), (8, 6));
    assert!(mesh.faces.iter().all(|f| f.len() == 4));
    assert_eq!(mesh.positions()[1], DVec3::new(0.0, 1.632993, 1.154701));
    let glued = shared_file("formats/trimesh/whitespace.off").expect("beside comments.off");
    assert_eq!(read(&glued), mesh);
}

#[test]
fn bunny_off_has_the_documented_counts() {
    let Some(path) = shared_file("meshes/bunny.off") else {
        return;
    };
    let mesh = read(&path);
    assert_eq!(mesh.vertex_count(), 34_835);
    assert_eq!(mesh.face_count(), 69_666);
    assert!(mesh.faces.is_triangles());
    assert_eq!(mesh.faces.max_index(), Some(34_834));
}

/// The numbers of the first data line of an ascii PCD file, parsed independently.
fn first_ascii_pcd_row(path: &Path) -> Vec<f32> {
    let text = fs::read_to_string(path).expect("text");
    let mut lines = text.lines();
    lines.by_ref().find(|l| l.starts_with("DATA"));
    let row = lines.next().expect("a data line");
    row.split_whitespace()
        .map(|t| t.parse().expect("number"))
        .collect()
}

/// The bytes after the `DATA` line of a PCD file.
fn pcd_body(path: &Path) -> Vec<u8> {
    let bytes = fs::read(path).expect("bytes");
    let at = bytes
        .windows(5)
        .position(|w| w == b"DATA ")
        .expect("a DATA line");
    let end = at + bytes[at..].iter().position(|&b| b == b'\n').expect("eol") + 1;
    bytes[end..].to_vec()
}

fn f32_at(bytes: &[u8], at: usize) -> f64 {
    f64::from(f32::from_le_bytes([
        bytes[at],
        bytes[at + 1],
        bytes[at + 2],
        bytes[at + 3],
    ]))
}

#[test]
fn ascii_pcd_bunny_has_397_points_with_normals_and_curvature() {
    let Some(path) = shared_file("pcd/bun0.pcd") else {
        return;
    };
    let mesh = read(&path);
    assert_eq!(mesh.vertex_count(), 397);
    assert_eq!(mesh.schema.normal_type, Some(ScalarType::F32));
    assert_eq!(
        mesh.schema.extras,
        [("curvature".to_string(), ScalarType::F32)]
    );
    let row = first_ascii_pcd_row(&path);
    let expect = |i: usize| f64::from(row[i]);
    assert_eq!(
        mesh.positions()[0],
        DVec3::new(expect(0), expect(1), expect(2))
    );
    assert_eq!(
        mesh.vertices.normals[0],
        DVec3::new(expect(3), expect(4), expect(5))
    );
    assert_eq!(mesh.vertices.extras[0][0], expect(6));
    let reader = PcdReader::open(&path).expect("opens");
    assert_eq!(reader.viewpoint(), Some(([0.0; 3], [1.0, 0.0, 0.0, 0.0])));
}

#[test]
fn binary_pcd_has_1000_points_with_colours_and_normals() {
    let Some(path) = shared_file("pcd/colored_cloud.pcd") else {
        return;
    };
    let mesh = read(&path);
    assert_eq!(mesh.vertex_count(), 1000);
    assert!(mesh.schema.has_colors && mesh.schema.has_normals());
    // Fields x y z rgb normal_x normal_y normal_z curvature, 4 bytes each.
    let body = pcd_body(&path);
    for i in [0, 1, 999] {
        let r = i * 32;
        let p = DVec3::new(f32_at(&body, r), f32_at(&body, r + 4), f32_at(&body, r + 8));
        assert_eq!(mesh.positions()[i], p, "point {i}");
        let rgb = [body[r + 14], body[r + 13], body[r + 12]];
        assert_eq!(mesh.vertices.colors[i], rgb, "point {i}");
    }
    for n in &mesh.vertices.normals {
        assert!(n.is_nan() || (n.length() - 1.0).abs() < 1e-3, "{n}");
    }
}

#[test]
fn compressed_pcd_has_13704_points_that_survive_a_binary_round_trip() {
    let Some(path) = shared_file("pcd/milk.pcd") else {
        return;
    };
    let reader = PcdReader::open(&path).expect("opens");
    assert_eq!(reader.encoding(), PcdEncoding::BinaryCompressed);
    let mesh = read(&path);
    assert_eq!(mesh.vertex_count(), 13_704);
    let finite: Vec<DVec3> = mesh
        .positions()
        .iter()
        .copied()
        .filter(|p| p.is_finite())
        .collect();
    assert!(finite.len() > 10_000, "{} finite points", finite.len());
    let size = octosurf::core::Aabb::from_points(&finite).size();
    assert!(
        size.max_element() < 5.0 && size.min_element() > 0.01,
        "{size}"
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let copy = dir.path().join("milk_copy.pcd");
    write(&copy, &mesh, false);
    let back = read(&copy);
    assert_eq!(back.vertex_count(), mesh.vertex_count());
    for (a, b) in back.positions().iter().zip(mesh.positions()) {
        assert_eq!(
            a.to_array().map(f64::to_bits),
            b.to_array().map(f64::to_bits)
        );
    }
}

#[test]
fn las_and_laz_of_the_same_survey_give_identical_points() {
    let (Some(las), Some(laz)) = (
        shared_file("lidar/simple.las"),
        shared_file("lidar/simple.laz"),
    ) else {
        return;
    };
    let a = read(&las);
    let b = read(&laz);
    assert_eq!(a.vertex_count(), 1065);
    assert!(a.schema.has_colors);
    assert_eq!(a.vertices, b.vertices);
    assert_eq!(a.schema, b.schema);
    let bounds = a.bounds();
    assert!(bounds.size().min_element() > 1.0, "{bounds:?}");
    let names: Vec<&str> = a.schema.extras.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["intensity", "classification", "return_number", "gps_time"]
    );
}

#[test]
fn las_1_3_vegetation_has_10683_points() {
    let Some(path) = shared_file("lidar/vegetation_1_3.las") else {
        return;
    };
    let (v, f, declared, _) = read_counts(&path).expect("reads");
    assert_eq!((v, f, declared), (10_683, 0, Some(10_683)));
}

#[test]
fn laz_written_by_us_reads_back_like_the_las() {
    let Some(path) = shared_file("lidar/simple.las") else {
        return;
    };
    let mesh = read(&path);
    let dir = tempfile::tempdir().expect("tempdir");
    let (las, laz) = (dir.path().join("a.las"), dir.path().join("a.laz"));
    write(&las, &mesh, false);
    write(&laz, &mesh, false);
    let (a, b) = (read(&las), read(&laz));
    assert_eq!(a.vertices, b.vertices);
    assert_eq!(a.vertices.colors, mesh.vertices.colors);
    assert_eq!(a.vertices.extras, mesh.vertices.extras);
    for (p, q) in a.positions().iter().zip(mesh.positions()) {
        assert!((*p - *q).abs().max_element() <= 0.0005 + 1e-9, "{p} vs {q}");
    }
}

// ---------------------------------------------------------------- malformed text inputs

fn error_of(name: &str, text: &str) -> Error {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(name);
    fs::write(&path, text).expect("write");
    match read_counts(&path) {
        Ok(counts) => panic!("{name} should fail, read {counts:?}"),
        Err(e) => e,
    }
}

fn assert_syntax_at(e: &Error, expected_line: u64, needle: &str) {
    match e {
        Error::Syntax { line, message, .. } => {
            assert_eq!(*line, expected_line, "{e}");
            assert!(message.contains(needle), "{e} should mention {needle:?}");
        }
        other => panic!("expected a syntax error, got {other}"),
    }
}

#[test]
fn malformed_off_files_name_the_line() {
    let e = error_of("a.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n");
    assert_syntax_at(&e, 6, "vertex 3");
    let e = error_of("b.off", "OFF\n3 1\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n");
    assert_syntax_at(&e, 4, "zero");
    let e = error_of("c.off", "OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
    assert_syntax_at(&e, 6, "face 0");
    let e = error_of("d.off", "OFF\n3 2\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    assert_syntax_at(&e, 7, "face 1 of 2");
    let e = error_of("e.off", "PLY\n3 1\n");
    assert_syntax_at(&e, 1, "OFF keyword");
    let e = error_of("f.off", "OFF\n3 one\n");
    assert_syntax_at(&e, 2, "face count");
    let e = error_of("g.off", "OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n");
    assert_syntax_at(&e, 6, "expected 4 vertex indices");
}

#[test]
fn malformed_obj_files_name_the_line() {
    let e = error_of("a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
    assert_syntax_at(&e, 4, "out of range");
    let e = error_of("b.obj", "v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n");
    assert_syntax_at(&e, 2, "\"x\"");
    let e = error_of("c.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n");
    assert_syntax_at(&e, 3, "at least 3");
    let e = error_of("d.obj", "v 0 0 0\nf -2 1 1\n");
    assert_syntax_at(&e, 2, "relative");
    let e = error_of("e.obj", "v 0 0\n");
    assert_syntax_at(&e, 1, "3 coordinates");
}

#[test]
fn malformed_xyz_files_name_the_line() {
    let e = error_of("a.xyz", "1 2 3\n4 5 6\n7 8\n");
    assert_syntax_at(&e, 3, "3 columns");
    let e = error_of("b.xyz", "# c\n1 2 3 0 0 1\n1 2 3 0 0 nope\n");
    assert_syntax_at(&e, 3, "nope");
    let e = error_of("c.xyz", "1 2 3 4\n");
    assert_syntax_at(&e, 1, "found 4");
}

#[test]
fn malformed_pcd_files_are_rejected_with_a_message() {
    let header = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n";
    let e = error_of("a.pcd", &format!("{header}DATA ascii\n1 2 3\n4 5\n"));
    assert_syntax_at(&e, 11, "expected 3 values");
    let e = error_of("b.pcd", &format!("{header}DATA ascii\n1 2 3\n"));
    assert_syntax_at(&e, 11, "point 1 of 2");
    let e = error_of("c.pcd", &format!("{header}DATA binary\n0123456789ab"));
    assert!(matches!(e, Error::Element { index: 1, .. }), "{e}");
    let e = error_of(
        "d.pcd",
        &format!("{header}DATA binary_compressed\n\x05\0\0\0\x18\0\0\0\x20abc"),
    );
    assert!(matches!(e, Error::Format { .. }), "{e}");
    let e = error_of(
        "e.pcd",
        "VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n",
    );
    assert!(e.to_string().contains("x y z"), "{e}");
    let e = error_of("f.pcd", "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\n");
    assert!(matches!(e, Error::Syntax { line: 4, .. }), "{e}");
}

#[test]
fn obj_normals_follow_the_corners_when_consistent() {
    let dir = tempfile::tempdir().expect("tempdir");
    let base = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 1 0\nvn 1 0 0\n";
    let mapped = dir.path().join("mapped.obj");
    fs::write(&mapped, format!("{base}f 1//3 2//2 3//1\n")).expect("write");
    let mesh = read(&mapped);
    assert_eq!(
        mesh.vertices.normals,
        [DVec3::X, DVec3::Y, DVec3::Z],
        "vertex i takes the normal its corners name"
    );
    let conflicting = dir.path().join("conflict.obj");
    fs::write(
        &conflicting,
        format!("{base}f 1//3 2//2 3//1\nf 1//1 3//1 2//2\n"),
    )
    .expect("write");
    let mesh = read(&conflicting);
    assert!(!mesh.schema.has_normals() && mesh.vertices.normals.is_empty());
    assert_eq!(mesh.face_count(), 2);
    let relative = dir.path().join("relative.obj");
    fs::write(
        &relative,
        "o x\nv 0 0 0\nv 1 0 0\nvt 0 0\nv 0 1 0\ng y\nf -3/1 -2/1 -1/1\nv 1 1 0\nf -3 -1 -2\n",
    )
    .expect("write");
    let mesh = read(&relative);
    assert_eq!(
        mesh.faces,
        FaceList::from_triangles(&[[0, 1, 2], [1, 3, 2]])
    );
}

// ---------------------------------------------------------------- round trips

fn finite_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO,
        -1e6..1e6f64,
    ]
}

fn vec3() -> impl Strategy<Value = DVec3> {
    (finite_f64(), finite_f64(), finite_f64()).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

fn f32_vec3() -> impl Strategy<Value = DVec3> {
    let f = prop_oneof![
        proptest::num::f32::NORMAL | proptest::num::f32::ZERO,
        -1e3..1e3f32
    ];
    (f.clone(), f.clone(), f).prop_map(|(x, y, z)| DVec3::new(x.into(), y.into(), z.into()))
}

/// A random mesh: `n` vertices with normals and colours as asked, polygon faces.
fn mesh_strategy(
    normals: bool,
    colors: bool,
    faces: bool,
    position: BoxedStrategy<DVec3>,
) -> impl Strategy<Value = PolyMesh> {
    (1usize..40).prop_flat_map(move |n| {
        let polygons = if faces {
            proptest::collection::vec(proptest::collection::vec(0..n as u32, 3..7), 0..30).boxed()
        } else {
            Just(Vec::new()).boxed()
        };
        (
            proptest::collection::vec(position.clone(), n),
            proptest::collection::vec(vec3(), if normals { n } else { 0 }),
            proptest::collection::vec(any::<[u8; 3]>(), if colors { n } else { 0 }),
            polygons,
        )
            .prop_map(move |(positions, normal_list, color_list, polygons)| {
                let mut face_list = FaceList::new();
                for p in &polygons {
                    face_list.push(p);
                }
                PolyMesh {
                    vertices: PointChunk {
                        positions,
                        normals: normal_list,
                        colors: color_list,
                        extras: Vec::new(),
                    },
                    schema: PointSchema {
                        position_type: ScalarType::F64,
                        normal_type: normals.then_some(ScalarType::F64),
                        has_colors: colors,
                        extras: Vec::new(),
                    },
                    faces: face_list,
                }
            })
    })
}

fn bits(v: &[DVec3]) -> Vec<[u64; 3]> {
    v.iter().map(|p| p.to_array().map(f64::to_bits)).collect()
}

fn assert_same_mesh(back: &PolyMesh, mesh: &PolyMesh) {
    assert_eq!(
        bits(&back.vertices.positions),
        bits(&mesh.vertices.positions)
    );
    assert_eq!(bits(&back.vertices.normals), bits(&mesh.vertices.normals));
    assert_eq!(back.vertices.colors, mesh.vertices.colors);
    assert_eq!(back.faces, mesh.faces);
}

fn round_trip(name: &str, mesh: &PolyMesh, ascii: bool) -> PolyMesh {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(name);
    write(&path, mesh, ascii);
    read(&path)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn off_round_trips_exactly(
        mesh in any::<(bool, bool)>().prop_flat_map(|(n, c)| mesh_strategy(n, c, true, vec3().boxed())),
    ) {
        let back = round_trip("m.off", &mesh, true);
        assert_same_mesh(&back, &mesh);
        prop_assert_eq!(back.schema.has_normals(), mesh.schema.has_normals());
    }

    #[test]
    fn obj_round_trips_exactly(
        mesh in any::<(bool, bool)>().prop_flat_map(|(n, c)| mesh_strategy(n, c, true, vec3().boxed())),
    ) {
        let back = round_trip("m.obj", &mesh, true);
        assert_same_mesh(&back, &mesh);
    }

    #[test]
    fn xyz_round_trips_exactly(
        mesh in any::<bool>().prop_flat_map(|n| mesh_strategy(n, false, false, vec3().boxed())),
    ) {
        let back = round_trip("c.xyz", &mesh, true);
        assert_same_mesh(&back, &mesh);
    }

    #[test]
    fn pcd_round_trips_exactly_in_every_encoding(
        mut mesh in any::<(bool, bool)>().prop_flat_map(|(n, c)| mesh_strategy(n, c, false, f32_vec3().boxed())),
        f32_normals in any::<bool>(),
        encoding in prop_oneof![Just(PcdEncoding::Ascii), Just(PcdEncoding::Binary), Just(PcdEncoding::BinaryCompressed)],
        seed in any::<u64>(),
    ) {
        mesh.schema.position_type = ScalarType::F32;
        if f32_normals && mesh.schema.has_normals() {
            mesh.schema.normal_type = Some(ScalarType::F32);
            for n in &mut mesh.vertices.normals {
                *n = n.as_vec3().as_dvec3();
            }
        }
        let n = mesh.vertex_count();
        mesh.schema.extras = vec![
            ("label".into(), ScalarType::U8),
            ("ring".into(), ScalarType::I16),
            ("time".into(), ScalarType::F64),
        ];
        mesh.vertices.extras = vec![
            (0..n).map(|i| ((seed >> (i % 56)) & 0xff) as f64).collect(),
            (0..n).map(|i| (i as f64) * -37.0).collect(),
            (0..n).map(|i| (seed as f64) / (i as f64 + 3.0)).collect(),
        ];
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("c.pcd");
        let mut sink = PcdWriter::with_encoding(&path, &mesh.schema, encoding).expect("create");
        sink.write_vertices(&mesh.vertices).expect("write");
        Box::new(sink).finish().expect("finish");
        let back = read(&path);
        prop_assert_eq!(&back.schema, &mesh.schema);
        prop_assert_eq!(PcdReader::open(&path).expect("opens").encoding(), encoding);
        assert_same_mesh(&back, &PolyMesh { faces: FaceList::new(), ..mesh.clone() });
        prop_assert_eq!(&back.vertices.extras, &mesh.vertices.extras);
    }

    #[test]
    fn las_round_trips_within_half_the_scale(
        points in proptest::collection::vec(
            (-5e5..5e5f64, -5e5..5e5f64, -1e3..1e3f64, any::<[u8; 3]>(), any::<u16>(), 0u8..12, 0u8..6, 0.0..1e6f64),
            1..60,
        ),
        laz in any::<bool>(),
    ) {
        let mut chunk = PointChunk::default();
        let mut extras = vec![Vec::new(); 4];
        for &(x, y, z, c, intensity, class, ret, gps) in &points {
            chunk.positions.push(DVec3::new(x, y, z));
            chunk.colors.push(c);
            for (column, v) in extras.iter_mut().zip([f64::from(intensity), f64::from(class), f64::from(ret), gps]) {
                column.push(v);
            }
        }
        chunk.extras = extras;
        let schema = PointSchema {
            position_type: ScalarType::F64,
            normal_type: None,
            has_colors: true,
            extras: vec![
                ("intensity".into(), ScalarType::U16),
                ("classification".into(), ScalarType::U8),
                ("return_number".into(), ScalarType::U8),
                ("gps_time".into(), ScalarType::F64),
            ],
        };
        let mesh = PolyMesh { vertices: chunk, schema: schema.clone(), faces: FaceList::new() };
        let back = round_trip(if laz { "c.laz" } else { "c.las" }, &mesh, false);
        prop_assert_eq!(&back.schema, &schema);
        prop_assert_eq!(&back.vertices.colors, &mesh.vertices.colors);
        prop_assert_eq!(&back.vertices.extras, &mesh.vertices.extras);
        for (p, q) in back.positions().iter().zip(mesh.positions()) {
            prop_assert!((*p - *q).abs().max_element() <= 0.0005 + 1e-9, "{} vs {}", p, q);
        }
    }
}

#[test]
fn text_writers_stream_a_cloud_given_in_chunks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let schema = PointSchema {
        position_type: ScalarType::F64,
        normal_type: Some(ScalarType::F64),
        ..PointSchema::default()
    };
    for name in ["c.xyz", "c.off", "c.obj", "c.pcd", "c.las"] {
        let path = dir.path().join(name);
        let mut sink = io::create_sink(&path, &schema, &WriteOptions::default()).expect("create");
        let mut total = 0;
        for k in 0..3 {
            let chunk = PointChunk {
                positions: (0..100)
                    .map(|i| DVec3::splat(f64::from(k * 100 + i)))
                    .collect(),
                normals: vec![DVec3::Z; 100],
                ..PointChunk::default()
            };
            total += chunk.len();
            sink.write_vertices(&chunk).expect("write");
        }
        assert!(!path.exists(), "{name} appears only at finish");
        sink.finish().expect("finish");
        let mut source = io::open_points(&path).expect("open");
        let (bounds, count) = io::scan_bounds(source.as_mut()).expect("scan");
        assert_eq!(count as usize, total, "{name}");
        assert_eq!(bounds.max, DVec3::splat(299.0), "{name}");
    }
}

// ---------------------------------------------------------------- corrupted inputs

/// Small valid files of every format, as bytes: text ones written by hand, binary ones by
/// our writers.
fn sample_files() -> Vec<(&'static str, Vec<u8>)> {
    let mut files: Vec<(&'static str, Vec<u8>)> = vec![
        ("a.off", b"COFF\n# c\n4 2 0\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n1 1 0.5 1 1 1\n3 0 1 2\n3 1 3 2 0.5 0.5 0.5\n".to_vec()),
        ("a.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvt 0 0\nf 1/1/1 2/1/2 3/1/3\nf -3//1 -2//2 -1//3\n".to_vec()),
        ("a.xyz", b"0 0 0 0 0 1\n1,0,0,0,0,1\n# c\n0 1 0 0 0 1\n".to_vec()),
    ];
    let dir = tempfile::tempdir().expect("tempdir");
    let schema = PointSchema {
        position_type: ScalarType::F32,
        normal_type: Some(ScalarType::F32),
        has_colors: true,
        extras: vec![("intensity".into(), ScalarType::U16)],
    };
    let chunk = PointChunk {
        positions: (0..20)
            .map(|i| DVec3::new(f64::from(i), 0.5, -2.0))
            .collect(),
        normals: vec![DVec3::Z; 20],
        colors: (0..20u8).map(|i| [i, 2 * i, 255 - i]).collect(),
        extras: vec![(0..20).map(f64::from).collect()],
    };
    for (name, encoding) in [
        ("a_ascii.pcd", PcdEncoding::Ascii),
        ("a_binary.pcd", PcdEncoding::Binary),
        ("a_compressed.pcd", PcdEncoding::BinaryCompressed),
    ] {
        let path = dir.path().join(name);
        let mut sink = PcdWriter::with_encoding(&path, &schema, encoding).expect("create");
        sink.write_vertices(&chunk).expect("write");
        Box::new(sink).finish().expect("finish");
        files.push((name, fs::read(&path).expect("bytes")));
    }
    for name in ["a.las", "a.laz"] {
        let path = dir.path().join(name);
        let mesh = PolyMesh {
            vertices: chunk.clone(),
            schema: schema.clone(),
            faces: FaceList::new(),
        };
        write(&path, &mesh, false);
        files.push((name, fs::read(&path).expect("bytes")));
    }
    files
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Truncated or corrupted files give an error or a (wrong but) complete read, never a
    /// panic or a hang.
    #[test]
    fn corrupted_files_never_panic(
        which in 0usize..8,
        cut in any::<proptest::sample::Index>(),
        flips in proptest::collection::vec((any::<proptest::sample::Index>(), any::<u8>()), 0..4),
    ) {
        static FILES: std::sync::OnceLock<Vec<(&'static str, Vec<u8>)>> = std::sync::OnceLock::new();
        let files = FILES.get_or_init(sample_files);
        let (name, bytes) = &files[which % files.len()];
        let mut bytes = bytes.clone();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        bytes.truncate(cut.index(bytes.len() + 1));
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join(name);
        fs::write(&path, &bytes).expect("write");
        let _ = read_counts(&path);
    }
}

// ---------------------------------------------------------------- format details

fn read_text(name: &str, text: &str) -> PolyMesh {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(name);
    fs::write(&path, text).expect("write");
    read(&path)
}

#[test]
fn coff_colours_read_as_bytes_or_unit_floats() {
    let mesh = read_text(
        "c.off",
        "COFF 3 1 0\n0 0 0 255 128 0 255\n1 0 0 1.0 0.5 0\n0 1 0 0 0 1\n3 0 1 2 0.1 0.2 0.3\n",
    );
    assert_eq!(
        mesh.vertices.colors,
        [[255, 128, 0], [255, 128, 0], [0, 0, 1]]
    );
    let noff = read_text("n.off", "NOFF\n1 0 0\n1 2 3 0 0 -1\n");
    assert_eq!(noff.vertices.normals, [DVec3::NEG_Z]);
    assert_eq!(noff.positions(), [DVec3::new(1.0, 2.0, 3.0)]);
}

#[test]
fn obj_ignores_what_it_does_not_use_and_reads_vertex_colours() {
    let mesh = read_text(
        "c.obj",
        "mtllib a.mtl\no thing\nv 0 0 0 1 0 0\nv 1 0 0 0 0.5 1\nv 0 1 0 0 1 0\ns off\nusemtl red\nvt 0.5 0.5\nl 1 2\ng side\nf 1/1 2/1 3/1\n",
    );
    assert_eq!(mesh.vertex_count(), 3);
    assert_eq!(
        mesh.vertices.colors,
        [[255, 0, 0], [0, 128, 255], [0, 255, 0]]
    );
    assert_eq!(mesh.faces, FaceList::from_triangles(&[[0, 1, 2]]));
    let weighted = read_text("w.obj", "v 1 2 3 0.5\n");
    assert_eq!(weighted.positions(), [DVec3::new(1.0, 2.0, 3.0)]);
    assert!(!weighted.schema.has_colors);
}

#[test]
fn pcd_0_6_headers_packed_rgb_and_nan_points_read() {
    // Version 0.6 has no COUNT and no VIEWPOINT; the rgb float has the colour's bits.
    let rgb = f32::from_bits(0x00ff_8001);
    let text = format!(
        "# old\nVERSION .6\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3 {rgb:e}\nnan nan nan 4294901760\n"
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("old.pcd");
    fs::write(&path, text).expect("write");
    assert_eq!(PcdReader::open(&path).expect("opens").viewpoint(), None);
    let mesh = read(&path);
    assert_eq!(mesh.vertices.colors, [[255, 128, 1], [255, 0, 0]]);
    assert_eq!(mesh.positions()[0], DVec3::new(1.0, 2.0, 3.0));
    assert!(
        mesh.positions()[1].is_nan(),
        "PCL's invalid points are kept as NaN"
    );
    let descriptor = read_text(
        "d.pcd",
        "VERSION 0.7\nFIELDS x y z _ hist\nSIZE 4 4 4 1 2\nTYPE F F F U U\nCOUNT 1 1 1 1 3\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 1 2 3 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3 0 7 8 9\n",
    );
    let names: Vec<&str> = descriptor
        .schema
        .extras
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(names, ["hist_0", "hist_1", "hist_2"]);
    assert_eq!(
        descriptor.vertices.extras,
        [vec![7.0], vec![8.0], vec![9.0]]
    );
}

/// Reads `path` with chunks of at most `max` vertices and faces.
fn read_in_chunks(path: &Path, max: usize) -> PolyMesh {
    let mut source = io::open_mesh(path).expect("opens");
    let schema = source.schema().clone();
    let mut vertices = PointChunk::for_schema(&schema);
    let mut chunk = PointChunk::for_schema(&schema);
    while source.read_chunk(&mut chunk, max).expect("vertices") > 0 {
        assert!(chunk.len() <= max);
        vertices.extend_from(&chunk);
    }
    let mut faces = FaceList::new();
    let mut batch = FaceList::new();
    while source.read_faces(&mut batch, max).expect("faces") > 0 {
        assert!(batch.len() <= max);
        faces.extend_from(&batch, 0);
    }
    PolyMesh {
        vertices,
        schema,
        faces,
    }
}

#[test]
fn small_chunks_read_the_same_as_one_big_read() {
    let n = 2500u32;
    let mut mesh = PolyMesh::from_triangles(
        (0..n)
            .map(|i| DVec3::new(f64::from(i), f64::from(i % 17) * 0.25, -f64::from(i) / 8.0))
            .collect(),
        &(0..n - 2).map(|i| [i, i + 1, i + 2]).collect::<Vec<_>>(),
    );
    mesh.schema.position_type = ScalarType::F32;
    mesh.schema.normal_type = Some(ScalarType::F32);
    mesh.schema.has_colors = true;
    mesh.vertices.normals = vec![DVec3::Y; n as usize];
    mesh.vertices.colors = (0..n).map(|i| [i as u8, (i / 7) as u8, 3]).collect();
    let dir = tempfile::tempdir().expect("tempdir");
    for name in ["m.off", "m.obj", "m.xyz", "m.pcd", "m.las", "m.laz"] {
        let path = dir.path().join(name);
        write(&path, &mesh, false);
        let whole = read(&path);
        assert_eq!(read_in_chunks(&path, 7), whole, "{name}");
        assert_eq!(whole.vertex_count(), n as usize, "{name}");
    }
    let path = dir.path().join("m_compressed.pcd");
    let mut sink = PcdWriter::with_encoding(&path, &mesh.schema, PcdEncoding::BinaryCompressed)
        .expect("create");
    sink.write_vertices(&mesh.vertices).expect("write");
    Box::new(sink).finish().expect("finish");
    assert_eq!(read_in_chunks(&path, 7).vertices, mesh.vertices);
    // OFF faces can be read without reading the vertices first.
    let off = dir.path().join("m.off");
    let mut source = io::open_mesh(&off).expect("opens");
    let mut faces = FaceList::new();
    assert_eq!(source.read_faces(&mut faces, 10).expect("faces"), 10);
    assert_eq!(faces.face(9), [9, 10, 11]);
}

#[test]
fn info_refuses_what_check_refuses_and_says_what_is_wrong_with_which_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.path().join(name);
        fs::write(&path, bytes).expect("write");
        path
    };
    let cases = [
        (
            write(
                "bad-face.off",
                b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n",
            ),
            "bad-face.off:6",
        ),
        (
            write(
                "bad-count.off",
                b"OFF\n3 1 0 junk\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            ),
            "bad-count.off:2",
        ),
        (
            write("short.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 3\n"),
            "short.obj:3",
        ),
        (
            write("empty.las", b""),
            "empty.las: not a LAS file: the file is empty",
        ),
        (
            write("empty.laz", b""),
            "empty.laz: not a LAZ file: the file is empty",
        ),
        (
            write("short.las", b"LASF"),
            "short.las: not a LAS file: the file has 4 bytes, and a LAS header takes at least 227 bytes",
        ),
        (dir.path().join("missing"), "missing: No such file"),
        (dir.path().join("missing.ply"), "missing.ply: No such file"),
    ];
    for (path, expected) in &cases {
        let p = path.to_str().unwrap();
        for verb in ["info", "check"] {
            let run = crate::common::octosurf(&[verb, p]);
            let said = String::from_utf8_lossy(&run.stderr);
            assert_eq!(run.status.code(), Some(1), "{verb} {p}: {said}");
            assert!(
                said.contains(expected),
                "{verb} {p}: expected {expected:?} in {said}"
            );
        }
    }
}

#[test]
fn a_conf_with_camera_and_mesh_lines_registers_its_bmesh_scans() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scan = dir.path().join("scan.ply");
    let scan_path = scan.to_str().unwrap();
    crate::common::octosurf_ok(&["sample", "sphere", "-n", "2000", "-o", scan_path]);
    let conf = dir.path().join("scans.conf");
    fs::write(
        &conf,
        "camera 0.1 0.2 -0.7 0 0.97 -0.23 0.01\r\n\
         mesh registered_model.ply 0 0 0 0 0 0 1\r\n\
         bmesh scan.ply 0 0 0 0 0 0 1\r\n\
         bmesh scan.ply 0.5 0 0 0 0 0.7071 0.7071\r\n",
    )
    .expect("conf");
    let out = dir.path().join("merged.ply");
    crate::common::octosurf_ok(&[
        "normals",
        "--scans",
        conf.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let merged = io::read_mesh(&out).expect("merged cloud");
    assert_eq!(
        merged.vertex_count(),
        4000,
        "both bmesh scans, and no reference mesh"
    );
}
