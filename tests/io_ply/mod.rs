//! PLY reader and writer: every file of the shared format corpus, header and body errors,
//! element order, chunking, round trips of random meshes, and random bytes that must never
//! make the reader panic.

use std::fs;
use std::path::{Path, PathBuf};

use glam::DVec3;
use octosurf::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};
use octosurf::io::ply::{PlyReader, PlyWriter};
use octosurf::io::{MeshSink, MeshSource, PointSource, WriteOptions};
use octosurf::Error;
use proptest::prelude::*;

use crate::common::{octosurf, shared_data};

// ----- helpers -----

/// Reads every vertex and face, `chunk` at a time.
fn read_all(reader: &mut PlyReader, chunk: usize) -> octosurf::Result<(PointChunk, FaceList)> {
    let mut vertices = PointChunk::for_schema(reader.schema());
    let mut batch = PointChunk::default();
    while reader.read_chunk(&mut batch, chunk)? > 0 {
        assert!(batch.len() <= chunk);
        vertices.extend_from(&batch);
    }
    let mut faces = FaceList::new();
    let mut face_batch = FaceList::new();
    while reader.read_faces(&mut face_batch, chunk)? > 0 {
        assert!(face_batch.len() <= chunk);
        faces.extend_from(&face_batch, 0);
    }
    Ok((vertices, faces))
}

fn read_path(path: &Path) -> octosurf::Result<(PointSchema, PointChunk, FaceList)> {
    let mut reader = PlyReader::open(path)?;
    let (vertices, faces) = read_all(&mut reader, 1000)?;
    Ok((reader.schema().clone(), vertices, faces))
}

/// Element names, counts and property lines of a header, parsed here independently of the
/// library (split on whitespace, no validation).
fn header_elements(path: &Path) -> Vec<(String, u64, Vec<String>)> {
    let bytes = fs::read(path).expect("read file");
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .expect("a well-formed file has end_header");
    let text = String::from_utf8_lossy(&bytes[..end]);
    let mut elements: Vec<(String, u64, Vec<String>)> = Vec::new();
    for line in text.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.first() {
            Some(&"element") => elements.push((
                words[1].to_string(),
                words[2].parse().expect("count"),
                Vec::new(),
            )),
            Some(&"property") => elements
                .last_mut()
                .expect("property after element")
                .2
                .push(words[1..].join(" ")),
            _ => {}
        }
    }
    elements
}

fn ply_files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = fs::read_dir(dir)
        .expect("list dir")
        .map(|e| e.expect("dir entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            ply_files_under(&path, out);
        } else if path.extension().is_some_and(|e| e == "ply") {
            out.push(path);
        }
    }
}

fn meant_to_fail(path: &Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase());
    name.is_some_and(|n| {
        n.contains("err") || n.contains("invalid") || MALFORMED_UNMARKED.contains(&n.as_str())
    })
}

/// Corpus files whose names do not say so but whose bodies do not match their headers:
/// `fuze_ascii.ply`'s face lines carry 6 values past the declared properties (lenient
/// readers drop them; octosurf names the line, as for any line with extra values).
const MALFORMED_UNMARKED: &[&str] = &["fuze_ascii.ply"];

fn shared_ply_files() -> Option<Vec<PathBuf>> {
    let dir = shared_data()?.join("formats");
    let mut files = Vec::new();
    ply_files_under(&dir, &mut files);
    assert!(files.len() > 40, "the format corpus has its PLY files");
    Some(files)
}

fn write_temp(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    fs::write(&path, bytes).expect("write temp file");
    path
}

// ----- the shared corpus -----

#[test]
fn every_well_formed_shared_ply_reads_with_its_header_counts() {
    let Some(files) = shared_ply_files() else {
        return;
    };
    for path in files.iter().filter(|p| !meant_to_fail(p)) {
        let elements = header_elements(path);
        let count_of = |name: &str| elements.iter().find(|e| e.0 == name).map(|e| e.1);
        let mut reader =
            PlyReader::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let info = reader.info();
        let declared: Vec<(String, u64, Vec<String>)> = info
            .elements
            .iter()
            .map(|e| (e.name.clone(), e.count, e.properties.clone()))
            .collect();
        let names_counts = |v: &[(String, u64, Vec<String>)]| {
            v.iter()
                .map(|e| (e.0.clone(), e.1, e.2.len()))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            names_counts(&declared),
            names_counts(&elements),
            "{}",
            path.display()
        );

        let (vertices, faces) =
            read_all(&mut reader, 777).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let vertex_count = count_of("vertex").unwrap_or(0);
        assert_eq!(vertices.len() as u64, vertex_count, "{}", path.display());
        assert_eq!(reader.point_count(), Some(vertex_count));
        let schema = reader.schema();
        if schema.has_normals() {
            assert_eq!(vertices.normals.len(), vertices.len());
        }
        if schema.has_colors {
            assert_eq!(vertices.colors.len(), vertices.len());
        }
        for column in &vertices.extras {
            assert_eq!(column.len(), vertices.len());
        }
        if count_of("tristrips").is_none() {
            assert_eq!(
                faces.len() as u64,
                count_of("face").unwrap_or(0),
                "{}",
                path.display()
            );
        }
        assert!(
            faces
                .max_index()
                .map_or(true, |m| u64::from(m) < vertex_count),
            "{}",
            path.display()
        );
    }
}

#[test]
fn files_meant_to_be_rejected_give_errors_naming_the_file() {
    let Some(files) = shared_ply_files() else {
        return;
    };
    let rejected: Vec<&PathBuf> = files.iter().filter(|p| meant_to_fail(p)).collect();
    assert!(!rejected.is_empty());
    for path in rejected {
        let err = match read_path(path) {
            Ok(_) => panic!("{} should be rejected", path.display()),
            Err(e) => e.to_string(),
        };
        let name = path.file_name().expect("name").to_string_lossy();
        assert!(err.contains(name.as_ref()), "{err}");
    }
}

#[test]
fn tinyply_icosahedron_first_vertex_and_encodings() {
    let Some(dir) = shared_data() else {
        return;
    };
    let dir = dir.join("formats/tinyply");
    let (schema, binary, binary_faces) = read_path(&dir.join("icosahedron.ply")).expect("binary");
    // The first record, decoded by hand from the file's bytes.
    assert_eq!(binary.positions[0], DVec3::new(0.0, 0.0, -1.0));
    assert_eq!(
        binary.normals[0],
        DVec3::new(3.695_487_976_074_218_8e-6, 0.0, -4.160_775_661_468_506)
    );
    assert_eq!(schema.position_type, ScalarType::F32);
    assert_eq!(schema.normal_type, Some(ScalarType::F32));
    let (_, ascii, ascii_faces) = read_path(&dir.join("icosahedron_ascii.ply")).expect("ascii");
    assert_eq!(binary_faces, ascii_faces);
    assert_eq!(binary_faces.len(), 20);
    assert!(binary_faces.is_triangles());
    for (a, b) in binary.positions.iter().zip(&ascii.positions) {
        assert!((*a - *b).abs().max_element() < 1e-5, "{a} vs {b}");
    }
}

#[test]
fn happly_platonic_shelf_ascii_binary_and_big_endian_agree() {
    let Some(dir) = shared_data() else {
        return;
    };
    let dir = dir.join("formats/happly");
    // The little-endian and ASCII files put the face element before the vertex element.
    let little = read_path(&dir.join("platonic_shelf.ply")).expect("little endian");
    let ascii = read_path(&dir.join("platonic_shelf_ascii.ply")).expect("ascii");
    let big = read_path(&dir.join("platonic_shelf_big_endian.ply")).expect("big endian");
    assert_eq!(little.1.len(), 50);
    assert_eq!(little.2.len(), 50);
    assert_eq!(little.0.position_type, ScalarType::F64);
    assert_eq!(little, big);
    assert_eq!(little, ascii);
}

#[test]
fn colours_come_from_float_and_diffuse_properties() {
    let Some(dir) = shared_data() else {
        return;
    };
    // Float colours in [0, 1] (0 0 1 for every vertex), alpha kept as an extra.
    let (schema, vertices, faces) =
        read_path(&dir.join("formats/assimp/float-color.ply")).expect("float colours");
    assert!(schema.has_colors);
    assert_eq!(schema.extras, [("alpha".to_string(), ScalarType::F32)]);
    assert_eq!(vertices.colors, [[0, 0, 255]; 3]);
    assert_eq!(vertices.positions[2], DVec3::new(200.0, 200.0, 0.0));
    assert_eq!(faces.face(0), &[0, 1, 2]);
    // `diffuse_red …` as colours; the first record decoded by hand: colour 57 59 19, psz 0.
    let (schema, vertices, _) =
        read_path(&dir.join("formats/assimp/pond.0.ply")).expect("diffuse colours");
    assert!(schema.has_colors && schema.has_normals());
    assert_eq!(schema.extras, [("psz".to_string(), ScalarType::F32)]);
    assert_eq!(vertices.colors[0], [57, 59, 19]);
    assert_eq!(vertices.positions[0].x, f64::from(1.1775f32));
    assert_eq!(vertices.extras[0][0], 0.0);
}

#[test]
fn elephant_tristrips_become_triangles() {
    let Some(dir) = shared_data() else {
        return;
    };
    let path = dir.join("formats/tinyply/elephant.ply");
    let mut reader = PlyReader::open(&path).expect("open");
    assert_eq!(reader.face_count(), None);
    let (vertices, faces) = read_all(&mut reader, 4096).expect("read");
    assert_eq!(vertices.len(), 19_753);
    assert!(faces.is_triangles());
    // One strip of 51,449 indices with 4,053 restarts; counted with a separate Python
    // decoder of the file: 39,290 non-degenerate triangles.
    assert_eq!(faces.len(), 39_290);
}

#[test]
fn tiny_buffers_and_chunks_give_the_same_mesh() {
    let Some(dir) = shared_data() else {
        return;
    };
    for name in [
        "tinyply/sofa.ply",
        "tinyply/icosahedron_ascii.ply",
        "trimesh/metadata.ply",
        "happly/platonic_shelf.ply",
        "trimesh/points_ascii_with_lists.ply",
    ] {
        let path = dir.join("formats").join(name);
        let mut whole = PlyReader::open(&path).expect("open");
        let expected = read_all(&mut whole, 1 << 20).expect("read");
        let mut tiny = PlyReader::open_with_buffer(&path, 16).expect("open");
        let got = read_all(&mut tiny, 3).expect("read in small pieces");
        assert_eq!(got, expected, "{name}");
    }
}

// ----- hand-made files: errors and element order -----

fn syntax_error(bytes: &[u8]) -> (u64, String) {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write_temp(dir.path(), "bad.ply", bytes);
    match PlyReader::open(&path) {
        Err(Error::Syntax {
            line,
            message,
            path: p,
        }) => {
            assert_eq!(p, path);
            (line, message)
        }
        Err(other) => panic!("expected a syntax error, got {other}"),
        Ok(_) => panic!("expected a syntax error"),
    }
}

#[test]
fn header_errors_name_the_line_and_what_was_expected() {
    let (line, message) =
        syntax_error(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n");
    assert_eq!(line, 5);
    assert!(message.contains("end_header"), "{message}");

    let (line, message) = syntax_error(
        b"ply\nformat ascii 1.0\ncomment x\nelement vertex 1\nproperty float128 x\nend_header\n",
    );
    assert_eq!(line, 5);
    assert!(message.contains("unknown type \"float128\""), "{message}");

    let (line, message) =
        syntax_error(b"ply\r\nformat ascii 1.0\r\nproperty float x\r\nend_header\r\n");
    assert_eq!(line, 3);
    assert!(message.contains("before any `element`"), "{message}");

    let (line, message) = syntax_error(b"ply\nformat binary_middle_endian 1.0\nend_header\n");
    assert_eq!(line, 2);
    assert!(
        message.contains("expected `format ascii|binary_little_endian"),
        "{message}"
    );

    let (line, message) = syntax_error(b"ply\nformat ascii\nend_header\n");
    assert_eq!(line, 2);
    assert!(message.contains("format"), "{message}");

    let (line, _) = syntax_error(b"PNG\n");
    assert_eq!(line, 1);
}

const TRIANGLE_HEADER: &str = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
                               property float x\nproperty float y\nproperty float z\n\
                               element face 1\nproperty list uchar int vertex_indices\n\
                               end_header\n";

fn triangle_body(indices: [i32; 3]) -> Vec<u8> {
    let mut body = Vec::new();
    for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for c in v {
            body.extend_from_slice(&c.to_le_bytes());
        }
    }
    body.push(3);
    for i in indices {
        body.extend_from_slice(&i.to_le_bytes());
    }
    body
}

#[test]
fn truncated_body_names_the_element_and_index() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut bytes = TRIANGLE_HEADER.as_bytes().to_vec();
    bytes.extend_from_slice(&triangle_body([0, 1, 2])[..12 * 2 + 5]);
    let path = write_temp(dir.path(), "cut.ply", &bytes);
    match read_path(&path) {
        Err(Error::Element {
            element,
            index,
            message,
            ..
        }) => {
            assert_eq!((element.as_str(), index), ("vertex", 2));
            assert!(message.contains("file ends"), "{message}");
        }
        other => panic!("expected a truncation error, got {other:?}"),
    }

    let ascii = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                  property float z\nend_header\n0 0 0\n1 0 0\n";
    let path = write_temp(dir.path(), "cut_ascii.ply", ascii);
    match read_path(&path) {
        Err(Error::Element { element, index, .. }) => {
            assert_eq!((element.as_str(), index), ("vertex", 2))
        }
        other => panic!("expected a truncation error, got {other:?}"),
    }
}

/// A body of `n` vertices (x = index, y = 2 index, z = 0) and one face, binary or ASCII.
fn counted_vertices(n: u32, binary: bool) -> Vec<u8> {
    let format = if binary {
        "binary_little_endian"
    } else {
        "ascii"
    };
    let mut bytes = format!(
        "ply\nformat {format} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
         property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    .into_bytes();
    for i in 0..n {
        let v = [i as f32, 2.0 * i as f32, 0.0];
        if binary {
            v.iter()
                .for_each(|c| bytes.extend_from_slice(&c.to_le_bytes()));
        } else {
            bytes.extend_from_slice(format!("{} {} {}\n", v[0], v[1], v[2]).as_bytes());
        }
    }
    if binary {
        bytes.push(3);
        [0i32, 1, 2]
            .iter()
            .for_each(|i| bytes.extend_from_slice(&i.to_le_bytes()));
    } else {
        bytes.extend_from_slice(b"3 0 1 2\n");
    }
    bytes
}

/// `skip_points` (a seek over a binary body, reading an ASCII one) moves past exactly the
/// points asked, fewer at the end, through any buffer size, and the vertices and faces read
/// after it are the ones a reader that read those points gives.
#[test]
fn skipping_points_seeks_past_binary_vertices_and_keeps_the_rest() {
    let dir = tempfile::tempdir().expect("tempdir");
    for binary in [true, false] {
        let path = write_temp(dir.path(), "counted.ply", &counted_vertices(1000, binary));
        for (first, skip) in [(0, 0), (0, 37), (10, 20), (0, 999), (3, 1000), (0, 1500)] {
            for buffer in [16, 1 << 16] {
                let mut reader = PlyReader::open_with_buffer(&path, buffer).expect("open");
                let mut head = PointChunk::default();
                assert_eq!(reader.read_chunk(&mut head, first).expect("read"), first);
                let skipped = reader.skip_points(skip).expect("skip");
                let start = (first as u64 + skip).min(1000);
                assert_eq!(
                    skipped,
                    start - first as u64,
                    "binary {binary}, {first}+{skip}"
                );
                let (rest, faces) = read_all(&mut reader, 100).expect("the rest");
                assert_eq!(rest.len() as u64, 1000 - start);
                assert!(rest.positions.iter().enumerate().all(|(i, p)| *p
                    == DVec3::new(
                        (start + i as u64) as f64,
                        2.0 * (start + i as u64) as f64,
                        0.0
                    )));
                assert_eq!(faces.len(), 1);
            }
        }
    }
    // A body cut inside the vertices: the seek is an error naming the vertex it ends in.
    let mut cut = counted_vertices(1000, true);
    cut.truncate(cut.len() - 13 - 12 * 500 - 5);
    let path = write_temp(dir.path(), "cut.ply", &cut);
    let mut reader = PlyReader::open(&path).expect("open");
    match reader.skip_points(800) {
        Err(Error::Element { element, index, .. }) => {
            assert_eq!((element.as_str(), index), ("vertex", 499));
        }
        other => panic!("expected a truncation error, got {other:?}"),
    }
}

#[test]
fn face_index_out_of_range_is_an_element_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut bytes = TRIANGLE_HEADER.as_bytes().to_vec();
    bytes.extend_from_slice(&triangle_body([0, 1, 3]));
    let path = write_temp(dir.path(), "range.ply", &bytes);
    match read_path(&path) {
        Err(Error::Element {
            element,
            index,
            message,
            ..
        }) => {
            assert_eq!((element.as_str(), index), ("face", 0));
            assert!(message.contains("vertex index 3 out of range"), "{message}");
        }
        other => panic!("expected a range error, got {other:?}"),
    }
}

#[test]
fn faces_can_be_read_before_vertices_and_around_extra_elements() {
    let dir = tempfile::tempdir().expect("tempdir");
    let header = "ply\r\nformat binary_big_endian 1.0\r\ncomment extra elements around\r\n\
                  element junk 2\r\nproperty list uint short stuff\r\nproperty double w\r\n\
                  element face 2\r\nproperty uchar flags\r\nproperty list ushort uint vertex_index\r\n\
                  element vertex 4\r\nobj_info between\r\nproperty int16 x\r\nproperty int16 y\r\n\
                  property int16 z\r\nproperty uint8 red\r\nproperty uint8 green\r\nproperty uint8 blue\r\n\
                  property ushort quality\r\nelement tail 3\r\nproperty int t\r\nend_header\r\n";
    let mut body = Vec::new();
    for n in [3u32, 0] {
        body.extend_from_slice(&n.to_be_bytes());
        for k in 0..n {
            body.extend_from_slice(&(k as i16).to_be_bytes());
        }
        body.extend_from_slice(&1.5f64.to_be_bytes());
    }
    for face in [[0u32, 1, 2], [0, 2, 3]] {
        body.push(7);
        body.extend_from_slice(&3u16.to_be_bytes());
        for i in face {
            body.extend_from_slice(&i.to_be_bytes());
        }
    }
    for v in 0..4i16 {
        for c in [v, -v, 2 * v] {
            body.extend_from_slice(&c.to_be_bytes());
        }
        body.extend_from_slice(&[10 * v as u8, 20, 30]);
        body.extend_from_slice(&(1000 + v as u16).to_be_bytes());
    }
    body.extend_from_slice(&[0u8; 12]);
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend_from_slice(&body);
    let path = write_temp(dir.path(), "order.ply", &bytes);

    let mut reader = PlyReader::open(&path).expect("open");
    let schema = reader.schema().clone();
    assert_eq!(schema.position_type, ScalarType::I16);
    assert!(schema.has_colors);
    assert_eq!(schema.extras, [("quality".to_string(), ScalarType::U16)]);
    let mut faces = FaceList::new();
    assert_eq!(reader.read_faces(&mut faces, 10).expect("faces first"), 2);
    assert_eq!(faces.face(1), &[0, 2, 3]);
    let mut chunk = PointChunk::default();
    assert_eq!(reader.read_chunk(&mut chunk, 3).expect("vertices"), 3);
    assert_eq!(chunk.positions[2], DVec3::new(2.0, -2.0, 4.0));
    assert_eq!(reader.read_faces(&mut faces, 10).expect("faces done"), 0);
    assert_eq!(reader.read_chunk(&mut chunk, 3).expect("last vertex"), 1);
    assert_eq!(chunk.colors[0], [30, 20, 30]);
    assert_eq!(chunk.extras[0], [1003.0]);
    assert_eq!(reader.read_chunk(&mut chunk, 3).expect("end"), 0);
}

#[test]
fn writer_omits_faces_when_none_and_refuses_dangling_indices() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = PolyMesh::from_triangles(vec![DVec3::X, DVec3::Y], &[]);
    let path = dir.path().join("cloud.ply");
    octosurf::io::write_mesh(&path, &cloud, &WriteOptions::default()).expect("write");
    let names: Vec<String> = header_elements(&path).into_iter().map(|e| e.0).collect();
    assert_eq!(names, ["vertex"]);

    let bad = PolyMesh::from_triangles(vec![DVec3::X, DVec3::Y], &[[0, 1, 2]]);
    let path = dir.path().join("bad.ply");
    let err = octosurf::io::write_mesh(&path, &bad, &WriteOptions::default())
        .expect_err("index 2 of 2 vertices");
    assert!(err.to_string().contains("vertex 2"), "{err}");
    assert!(!path.exists());
}

#[test]
fn binary_vertices_with_a_list_property_read_record_by_record() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n\
                      property list uchar float junk\nproperty double y\nproperty float z\n\
                      end_header\n"
        .to_vec();
    for (v, junk) in [(1.0f32, 2u8), (-3.5, 0)] {
        bytes.extend_from_slice(&v.to_le_bytes());
        bytes.push(junk);
        for k in 0..junk {
            bytes.extend_from_slice(&f32::from(k).to_le_bytes());
        }
        bytes.extend_from_slice(&(f64::from(v) * 2.0).to_le_bytes());
        bytes.extend_from_slice(&(v + 1.0).to_le_bytes());
    }
    let path = write_temp(dir.path(), "listy.ply", &bytes);
    let (schema, vertices, faces) = read_path(&path).expect("read");
    assert_eq!(
        schema.position_type,
        ScalarType::F64,
        "mixed float/double positions"
    );
    assert!(schema.extras.is_empty());
    assert_eq!(
        vertices.positions,
        [DVec3::new(1.0, 2.0, 2.0), DVec3::new(-3.5, -7.0, -2.5)]
    );
    assert!(faces.is_empty());
}

#[test]
fn ascii_body_errors_name_the_file_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = b"ply\r\nformat ascii 1.0\r\ncomment c\r\nelement vertex 2\r\nproperty float x\r\n\
                 property float y\r\nproperty float z\r\nproperty uchar red\r\nend_header\r\n\
                 0 0 0 1\r\n1 1 oops 2\r\n";
    let path = write_temp(dir.path(), "oops.ply", text);
    match read_path(&path) {
        Err(Error::Syntax { line, message, .. }) => {
            assert_eq!(line, 11);
            assert!(
                message.contains("vertex 1") && message.contains("\"oops\""),
                "{message}"
            );
        }
        other => panic!("expected a syntax error, got {other:?}"),
    }
}

#[test]
fn ascii_lists_with_negative_counts_extra_values_or_too_few_corners_are_errors_naming_the_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                property float z\nelement face 1\nproperty list int int vertex_indices\nend_header\n";
    let vertices = "0 0 0\n1 0 0\n0 1 0\n";
    for (body, line, expected) in [
        (
            format!("{vertices}-3 0 1 2\n"),
            13,
            "-3 is not a number of items",
        ),
        (format!("{vertices}3 0 1 2 7 8\n"), 13, "extra value \"7\""),
        (
            "0 0 0 5\n1 0 0\n0 1 0\n3 0 1 2\n".to_string(),
            10,
            "extra value \"5\"",
        ),
        (
            format!("{vertices}2 0 1\n"),
            13,
            "2 corners; a face needs at least 3",
        ),
        (format!("{vertices}0\n"), 13, "0 corners"),
    ] {
        let path = write_temp(dir.path(), "bad.ply", format!("{head}{body}").as_bytes());
        match read_path(&path) {
            Err(Error::Syntax {
                line: l, message, ..
            }) => {
                assert_eq!(l, line, "{body:?}: {message}");
                assert!(message.contains(expected), "{body:?}: {message}");
            }
            other => panic!("{body:?}: expected a syntax error, got {other:?}"),
        }
        // `convert` refuses it too, so it never writes an OFF that octosurf refuses.
        let off = dir.path().join("bad.off");
        let run =
            crate::common::octosurf(&["convert", path.to_str().unwrap(), off.to_str().unwrap()]);
        assert!(!run.status.success() && !off.exists(), "{body:?}");
    }
}

#[test]
fn writer_output_is_deterministic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut mesh = PolyMesh::from_triangles(
        vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z],
        &[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    );
    mesh.schema
        .extras
        .push(("quality".to_string(), ScalarType::F32));
    mesh.vertices.extras.push(vec![0.5, 1.5, 2.5, 3.5]);
    for ascii in [false, true] {
        let options = WriteOptions { ascii };
        let a = dir.path().join("a.ply");
        let b = dir.path().join("b.ply");
        octosurf::io::write_mesh(&a, &mesh, &options).expect("write a");
        octosurf::io::write_mesh(&b, &mesh, &options).expect("write b");
        assert_eq!(fs::read(&a).expect("a"), fs::read(&b).expect("b"));
        assert_eq!(octosurf::io::read_mesh(&a).expect("read back"), mesh);
    }
}

#[test]
fn cli_convert_of_a_binary_ply_keeps_every_value() {
    let Some(dir) = shared_data() else {
        return;
    };
    let input = dir.join("formats/tinyply/sofa.ply");
    let out_dir = tempfile::tempdir().expect("tempdir");
    let output = out_dir.path().join("sofa.ply");
    let run = octosurf(&[
        "convert",
        input.to_str().expect("utf8 path"),
        output.to_str().expect("utf8 path"),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let original = read_path(&input).expect("read input");
    let converted = read_path(&output).expect("read output");
    assert_eq!(converted, original);
    assert!(original.0.has_colors);
    assert_eq!(original.0.extras, [("alpha".to_string(), ScalarType::U8)]);
}

// ----- property tests -----

fn scalar_value(t: ScalarType) -> BoxedStrategy<f64> {
    use proptest::num::{f32 as pf32, f64 as pf64};
    match t {
        ScalarType::I8 => any::<i8>().prop_map(f64::from).boxed(),
        ScalarType::U8 => any::<u8>().prop_map(f64::from).boxed(),
        ScalarType::I16 => any::<i16>().prop_map(f64::from).boxed(),
        ScalarType::U16 => any::<u16>().prop_map(f64::from).boxed(),
        ScalarType::I32 => any::<i32>().prop_map(f64::from).boxed(),
        ScalarType::U32 => any::<u32>().prop_map(f64::from).boxed(),
        ScalarType::F32 => (pf32::NORMAL | pf32::SUBNORMAL | pf32::ZERO)
            .prop_map(f64::from)
            .boxed(),
        ScalarType::F64 => (pf64::NORMAL | pf64::SUBNORMAL | pf64::ZERO).boxed(),
    }
}

fn any_type() -> impl Strategy<Value = ScalarType> {
    prop::sample::select(vec![
        ScalarType::I8,
        ScalarType::U8,
        ScalarType::I16,
        ScalarType::U16,
        ScalarType::I32,
        ScalarType::U32,
        ScalarType::F32,
        ScalarType::F64,
    ])
}

fn float_type() -> impl Strategy<Value = ScalarType> {
    prop::sample::select(vec![ScalarType::F32, ScalarType::F64])
}

fn vec3(t: ScalarType, n: usize) -> BoxedStrategy<Vec<DVec3>> {
    prop::collection::vec(
        (scalar_value(t), scalar_value(t), scalar_value(t))
            .prop_map(|(x, y, z)| DVec3::new(x, y, z)),
        n,
    )
    .boxed()
}

fn random_mesh() -> impl Strategy<Value = PolyMesh> {
    let schema = (
        float_type(),
        prop::option::of(float_type()),
        any::<bool>(),
        prop::collection::vec(any_type(), 0..4),
    )
        .prop_map(
            |(position_type, normal_type, has_colors, extras)| PointSchema {
                position_type,
                normal_type,
                has_colors,
                extras: extras
                    .into_iter()
                    .enumerate()
                    .map(|(i, t)| (format!("extra_{i}"), t))
                    .collect(),
            },
        );
    (schema, 0usize..40).prop_flat_map(|(schema, n)| {
        let normals = match schema.normal_type {
            Some(t) => vec3(t, n),
            None => Just(Vec::new()).boxed(),
        };
        let colors = if schema.has_colors {
            prop::collection::vec(any::<[u8; 3]>(), n).boxed()
        } else {
            Just(Vec::new()).boxed()
        };
        let extras: Vec<_> = schema
            .extras
            .iter()
            .map(|(_, t)| prop::collection::vec(scalar_value(*t), n))
            .collect();
        let faces = if n == 0 {
            Just(Vec::new()).boxed()
        } else {
            prop::collection::vec(prop::collection::vec(0..n as u32, 3..7), 0..20).boxed()
        };
        (
            vec3(schema.position_type, n),
            normals,
            colors,
            extras,
            faces,
            Just(schema),
        )
            .prop_map(|(positions, normals, colors, extras, faces, schema)| {
                let mut face_list = FaceList::new();
                for f in &faces {
                    face_list.push(f);
                }
                PolyMesh {
                    vertices: PointChunk {
                        positions,
                        normals,
                        colors,
                        extras,
                    },
                    schema,
                    faces: face_list,
                }
            })
    })
}

fn round_trip(mesh: &PolyMesh, ascii: bool) -> (PointSchema, PointChunk, FaceList) {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("round.ply");
    let mut sink =
        Box::new(PlyWriter::create(&path, &mesh.schema, &WriteOptions { ascii }).expect("create"));
    // Interleave faces and vertices, in two halves.
    let half = mesh.vertices.len() / 2;
    let first = slice_chunk(&mesh.vertices, 0, half);
    let second = slice_chunk(&mesh.vertices, half, mesh.vertices.len());
    sink.write_vertices(&first).expect("vertices");
    sink.write_faces(&mesh.faces).expect("faces");
    sink.write_vertices(&second).expect("vertices");
    sink.finish().expect("finish");
    read_path(&path).expect("read back")
}

fn slice_chunk(chunk: &PointChunk, from: usize, to: usize) -> PointChunk {
    let part = |v: &[DVec3]| {
        if v.is_empty() {
            Vec::new()
        } else {
            v[from..to].to_vec()
        }
    };
    PointChunk {
        positions: chunk.positions[from..to].to_vec(),
        normals: part(&chunk.normals),
        colors: if chunk.colors.is_empty() {
            Vec::new()
        } else {
            chunk.colors[from..to].to_vec()
        },
        extras: chunk.extras.iter().map(|c| c[from..to].to_vec()).collect(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_meshes_round_trip_exactly_in_binary(mesh in random_mesh()) {
        let (schema, vertices, faces) = round_trip(&mesh, false);
        prop_assert_eq!(schema, mesh.schema);
        prop_assert_eq!(vertices, mesh.vertices);
        prop_assert_eq!(faces, mesh.faces);
    }

    #[test]
    fn random_meshes_round_trip_exactly_in_ascii(mesh in random_mesh()) {
        let (schema, vertices, faces) = round_trip(&mesh, true);
        prop_assert_eq!(schema, mesh.schema);
        prop_assert_eq!(vertices, mesh.vertices);
        prop_assert_eq!(faces, mesh.faces);
    }
}

proptest! {
    // Cheap cases (a few hundred bytes each): more of them for the no-panic property.
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn mutated_or_random_bytes_never_panic(
        base in 0usize..3,
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in prop::option::of(any::<prop::sample::Index>()),
        noise in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut bytes = match base {
            0 => {
                let mut b = TRIANGLE_HEADER.as_bytes().to_vec();
                b.extend_from_slice(&triangle_body([0, 1, 2]));
                b
            }
            1 => b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                   property float z\nproperty list uchar int junk\nelement face 1\n\
                   property list uchar int vertex_indices\nelement tristrips 1\n\
                   property list int int vertex_indices\nend_header\n0 0 0 1 5\n1 1 1\n\
                   3 0 1 1\n5 0 1 -1 1 0\n".to_vec(),
            _ => {
                let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty uchar x\n\
                              property uchar y\nproperty uchar z\nelement face 1\n\
                              property list uint uint vertex_indices\nend_header\n".to_vec();
                b.extend_from_slice(&noise);
                b
            }
        };
        for (at, byte) in edits {
            if !bytes.is_empty() {
                let i = at.index(bytes.len());
                bytes[i] = byte;
            }
        }
        if let Some(cut) = cut {
            let len = cut.index(bytes.len() + 1);
            bytes.truncate(len);
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write_temp(dir.path(), "fuzz.ply", &bytes);
        if let Ok(mut reader) = PlyReader::open_with_buffer(&path, 32) {
            let _ = reader.info();
            if let Ok((vertices, faces)) = read_all(&mut reader, 2) {
                prop_assert!(faces.max_index().map_or(true, |m| (m as usize) < vertices.len()));
            }
        }
    }
}
