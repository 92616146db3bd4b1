//! The seed inputs of the fuzz runner: one small valid file (with its companion files) per
//! reader and encoding, made with octosurf's own writers where it has them and by hand
//! otherwise. Every seed must read without error (`main` checks that first).

use std::io::Write;
use std::path::Path;

use glam::DVec3;
use octosurf::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};
use octosurf::io::{self, pcd, WriteOptions};

/// Which reader a case goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reader {
    /// `io::open_mesh` (PLY, OFF, OBJ, XYZ, PCD, LAS/LAZ by extension).
    Mesh,
    /// `volume_io::read_volume` (NIfTI, MetaImage, NRRD by extension).
    Volume,
    /// `grid::image2d::read_grid2` (PGM, CSV).
    Grid,
    /// `tsdf::frames::read_depth_png`.
    DepthPng,
    /// `normals::read_conf`, then the positions of each scan it names.
    Conf,
}

/// One input: its files (the first is the one the reader opens), all in one folder.
#[derive(Clone, Debug)]
pub struct Case {
    pub name: &'static str,
    pub reader: Reader,
    /// True when the main file is text (the mutator then also edits numbers and tokens).
    pub text: bool,
    pub files: Vec<(String, Vec<u8>)>,
}

impl Case {
    /// The main file's name.
    pub fn main_file(&self) -> &str {
        &self.files[0].0
    }
}

/// A small closed mesh (an octahedron) with normals, colours and one extra property.
fn octahedron() -> PolyMesh {
    let positions = vec![
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
        DVec3::Z,
        -DVec3::Z,
    ];
    let triangles = [
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    let count = positions.len();
    PolyMesh {
        vertices: PointChunk {
            normals: positions.clone(),
            colors: (0..count).map(|i| [i as u8 * 40, 200, 7]).collect(),
            extras: vec![(0..count).map(|i| i as f64 * 0.25).collect()],
            positions,
        },
        schema: PointSchema {
            position_type: ScalarType::F32,
            normal_type: Some(ScalarType::F32),
            has_colors: true,
            extras: vec![("quality".into(), ScalarType::F32)],
        },
        faces: FaceList::from_triangles(&triangles),
    }
}

/// The bytes octosurf's writer makes for `mesh` as `name` (by extension).
fn written(dir: &Path, name: &str, mesh: &PolyMesh, ascii: bool) -> Vec<u8> {
    let path = dir.join(name);
    io::write_mesh(&path, mesh, &WriteOptions { ascii }).expect("seed writer");
    std::fs::read(&path).expect("seed read back")
}

/// The bytes of a PCD of `mesh`'s vertices in `encoding`.
fn pcd_bytes(dir: &Path, mesh: &PolyMesh, encoding: pcd::PcdEncoding) -> Vec<u8> {
    use octosurf::io::MeshSink;
    let path = dir.join("seed.pcd");
    let mut sink =
        Box::new(pcd::PcdWriter::with_encoding(&path, &mesh.schema, encoding).expect("pcd"));
    sink.write_vertices(&mesh.vertices).expect("pcd vertices");
    sink.finish().expect("pcd finish");
    std::fs::read(&path).expect("pcd read back")
}

/// A big-endian binary PLY of the octahedron's positions and faces, by hand (the writer
/// only makes the machine's endianness).
fn big_endian_ply(mesh: &PolyMesh) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_big_endian 1.0\ncomment seed\nelement vertex {}\nproperty double x\n\
         property double y\nproperty double z\nelement face {}\n\
         property list uchar uint vertex_indices\nend_header\n",
        mesh.vertex_count(),
        mesh.face_count()
    )
    .into_bytes();
    for p in &mesh.vertices.positions {
        for c in p.to_array() {
            out.extend(c.to_be_bytes());
        }
    }
    for face in mesh.faces.iter() {
        out.push(face.len() as u8);
        for &v in face {
            out.extend(v.to_be_bytes());
        }
    }
    out
}

/// A little-endian NIfTI-1 header (352 bytes with the extension flag) for `u8` voxels.
fn nifti(dims: [i16; 3], values: &[u8]) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (k, d) in [3, dims[0], dims[1], dims[2], 1, 1, 1, 1]
        .iter()
        .enumerate()
    {
        h[40 + 2 * k..42 + 2 * k].copy_from_slice(&d.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes()); // datatype: unsigned char
    h[72..74].copy_from_slice(&8i16.to_le_bytes()); // bits per voxel
    for (k, p) in [1.0f32, 1.5, 1.5, 2.0].iter().enumerate() {
        h[76 + 4 * k..80 + 4 * k].copy_from_slice(&p.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes()); // vox_offset
    h[123] = 2; // xyzt_units: millimetres
    h[344..348].copy_from_slice(b"n+1\0");
    h.extend_from_slice(values);
    h
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    encoder.write_all(bytes).expect("gzip");
    encoder.finish().expect("gzip")
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut encoder = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    encoder.write_all(bytes).expect("zlib");
    encoder.finish().expect("zlib")
}

/// 4×3×2 voxels, a bright blob in the middle.
fn voxels() -> Vec<u8> {
    (0..24u8)
        .map(|i| if (8..16).contains(&i) { 200 } else { i })
        .collect()
}

fn case(name: &'static str, reader: Reader, text: bool, files: Vec<(&str, Vec<u8>)>) -> Case {
    Case {
        name,
        reader,
        text,
        files: files.into_iter().map(|(n, b)| (n.to_string(), b)).collect(),
    }
}

/// Every seed, made in `dir` (a scratch folder).
pub fn all(dir: &Path) -> Vec<Case> {
    use Reader::*;
    let mesh = octahedron();
    let cloud = PolyMesh {
        faces: FaceList::new(),
        ..mesh.clone()
    };
    let v = voxels();
    let mha_header = "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementSpacing = 1 1 2\n\
                      Offset = -1 0 3\nElementType = MET_UCHAR\n";
    let nrrd_header = "NRRD0004\n# seed\ntype: uint8\ndimension: 3\nsizes: 4 3 2\n\
                       space directions: (1,0,0) (0,1,0) (0,0,2)\nspace origin: (0,0,0)\n";
    let mut depth = Vec::new();
    {
        let path = dir.join("seed.png");
        let image = octosurf::tsdf::DepthImage {
            width: 5,
            height: 4,
            metres: (0..20).map(|i| 0.5 + i as f32 * 0.01).collect(),
        };
        octosurf::tsdf::write_depth_png(&path, &image, 1000.0).expect("png");
        depth.extend(std::fs::read(&path).expect("png read back"));
    }
    let scan = written(dir, "scan.ply", &cloud, true);
    vec![
        case("ply-ascii", Mesh, true, vec![("m.ply", written(dir, "s.ply", &mesh, true))]),
        case("ply-binary-le", Mesh, false, vec![("m.ply", written(dir, "s.ply", &mesh, false))]),
        case("ply-binary-be", Mesh, false, vec![("m.ply", big_endian_ply(&mesh))]),
        case("off", Mesh, true, vec![("m.off", written(dir, "s.off", &mesh, true))]),
        case("obj", Mesh, true, vec![("m.obj", written(dir, "s.obj", &mesh, true))]),
        case("xyz", Mesh, true, vec![("m.xyz", written(dir, "s.xyz", &cloud, true))]),
        case("pcd-ascii", Mesh, true, vec![("m.pcd", pcd_bytes(dir, &cloud, pcd::PcdEncoding::Ascii))]),
        case("pcd-binary", Mesh, false, vec![("m.pcd", pcd_bytes(dir, &cloud, pcd::PcdEncoding::Binary))]),
        case(
            "pcd-compressed",
            Mesh,
            false,
            vec![("m.pcd", pcd_bytes(dir, &cloud, pcd::PcdEncoding::BinaryCompressed))],
        ),
        case("las", Mesh, false, vec![("m.las", written(dir, "s.las", &cloud, false))]),
        case("laz", Mesh, false, vec![("m.laz", written(dir, "s.laz", &cloud, false))]),
        case("nifti", Volume, false, vec![("v.nii", nifti([4, 3, 2], &v))]),
        case("nifti-gz", Volume, false, vec![("v.nii.gz", gzip(&nifti([4, 3, 2], &v)))]),
        case(
            "metaimage-mha",
            Volume,
            true,
            vec![("v.mha", [format!("{mha_header}ElementDataFile = LOCAL\n").into_bytes(), v.clone()].concat())],
        ),
        case(
            "metaimage-mhd",
            Volume,
            true,
            vec![
                ("v.mhd", format!("{mha_header}ElementDataFile = v.raw\n").into_bytes()),
                ("v.raw", v.clone()),
            ],
        ),
        case(
            "metaimage-zlib",
            Volume,
            true,
            vec![(
                "v.mha",
                [
                    format!(
                        "{mha_header}CompressedData = True\nCompressedDataSize = {}\nElementDataFile = LOCAL\n",
                        zlib(&v).len()
                    )
                    .into_bytes(),
                    zlib(&v),
                ]
                .concat(),
            )],
        ),
        case(
            "nrrd-raw",
            Volume,
            true,
            vec![("v.nrrd", [format!("{nrrd_header}encoding: raw\n\n").into_bytes(), v.clone()].concat())],
        ),
        case(
            "nrrd-gzip",
            Volume,
            true,
            vec![("v.nrrd", [format!("{nrrd_header}encoding: gzip\n\n").into_bytes(), gzip(&v)].concat())],
        ),
        case(
            "nrrd-ascii",
            Volume,
            true,
            vec![(
                "v.nrrd",
                format!(
                    "{nrrd_header}encoding: ascii\n\n{}\n",
                    v.iter().map(u8::to_string).collect::<Vec<_>>().join(" ")
                )
                .into_bytes(),
            )],
        ),
        case(
            "nrrd-detached",
            Volume,
            true,
            vec![
                ("v.nhdr", format!("{nrrd_header}encoding: raw\ndata file: v.raw\n").into_bytes()),
                ("v.raw", v.clone()),
            ],
        ),
        case("pgm-text", Grid, true, vec![("g.pgm", b"P2\n# seed\n4 3\n255\n0 10 20 30\n40 250 250 70\n80 90 100 110\n".to_vec())]),
        case(
            "pgm-binary",
            Grid,
            false,
            vec![("g.pgm", [b"P5\n4 3\n65535\n".to_vec(), (0..12u16).flat_map(|i| (i * 5000).to_be_bytes()).collect()].concat())],
        ),
        case("csv", Grid, true, vec![("g.csv", b"# seed\n0,1,2\n3,9,5\n6;7;8\n".to_vec())]),
        case("depth-png", DepthPng, false, vec![("d.png", depth)]),
        case(
            "conf",
            Conf,
            true,
            vec![
                (
                    "s.conf",
                    b"camera 0 0 1 0 0 0 1\nmesh reference.ply 0 0 0 0 0 0 1\n\
                      bmesh scan.ply 0.1 0 0 0 0 0.7071 0.7071\nbmesh scan.ply 0 0 0 0 0 0 1\n"
                        .to_vec(),
                ),
                ("scan.ply", scan),
            ],
        ),
    ]
}
