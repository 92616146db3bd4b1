//! Depth fusion: synthetic depth images of known shapes fuse into a field whose zero set lies
//! on the true surface; resumed runs equal uninterrupted ones; the real 7-Scenes frames fuse.

use glam::{DMat4, DVec3};

use octosurf::tsdf::integrate_frame;
use octosurf::tsdf::BlockStore;
use octosurf::tsdf::FrameView;
use octosurf::tsdf::VoxelLookup;
use octosurf::tsdf::{look_at, render_depth, SdfShape};
use octosurf::tsdf::{FusionParams, Intrinsics};

const INTRINSICS: Intrinsics = Intrinsics {
    fx: 320.0,
    fy: 320.0,
    cx: 159.5,
    cy: 119.5,
};

/// Camera poses on a sphere of `radius` around the origin, looking at it (Fibonacci spiral).
fn orbit(views: usize, radius: f64) -> Vec<DMat4> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..views)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / views as f64;
            let r = (1.0 - y * y).sqrt();
            let phi = golden * i as f64;
            let eye = DVec3::new(r * phi.cos(), y, r * phi.sin()) * radius;
            let up = if y.abs() > 0.9 { DVec3::X } else { DVec3::Y };
            look_at(eye, DVec3::ZERO, up)
        })
        .collect()
}

fn fuse_shape(shape: &SdfShape, params: &FusionParams, views: usize) -> BlockStore {
    let mut store = BlockStore::temporary(None, false, 1 << 16).expect("store");
    for (i, pose) in orbit(views, 1.0).into_iter().enumerate() {
        let depth = render_depth(shape, INTRINSICS, 320, 240, pose, 3.0);
        let view = FrameView::new(&depth, None, INTRINSICS, pose);
        integrate_frame(&mut store, &view, params, i as u64).expect("fuse");
    }
    store
}

/// Mean and max |signed distance| of the fused field at points of the true surface, in voxels.
fn surface_error(store: &mut BlockStore, params: &FusionParams, points: &[DVec3]) -> (f64, f64) {
    let mut lookup = VoxelLookup::new(store, params.voxel);
    let mut errors = Vec::new();
    for &p in points {
        if let Some(tsdf) = lookup.sample(p).expect("sample") {
            errors.push((f64::from(tsdf) * params.truncation / params.voxel).abs());
        }
    }
    assert!(
        errors.len() * 10 >= points.len() * 9,
        "only {} of {} surface points observed",
        errors.len(),
        points.len()
    );
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let max = errors.iter().copied().fold(0.0, f64::max);
    (mean, max)
}

fn sphere_points(n: usize, radius: f64) -> Vec<DVec3> {
    orbit(n, radius)
        .iter()
        .map(|m| m.transform_point3(DVec3::ZERO))
        .collect()
}

#[test]
fn fused_sphere_zero_set_is_within_half_a_voxel() {
    let shape = SdfShape::Sphere {
        center: DVec3::ZERO,
        radius: 0.3,
    };
    let params = FusionParams::with_voxel(0.01);
    let mut store = fuse_shape(&shape, &params, 60);
    let (mean, max) = surface_error(&mut store, &params, &sphere_points(2000, 0.3));
    eprintln!("sphere: mean {mean:.3} voxel, max {max:.3} voxel");
    assert!(mean < 0.25, "mean error {mean} voxels");
    assert!(max < 0.5, "max error {max} voxels");
}

#[test]
fn fused_torus_zero_set_is_within_half_a_voxel() {
    let shape = SdfShape::Torus {
        center: DVec3::ZERO,
        major: 0.25,
        minor: 0.1,
    };
    let params = FusionParams::with_voxel(0.01);
    let mut store = fuse_shape(&shape, &params, 60);
    let points: Vec<DVec3> = (0..2000)
        .map(|i| {
            let u = i as f64 * 0.618_033_988_75 * std::f64::consts::TAU;
            let v = i as f64 / 2000.0 * std::f64::consts::TAU;
            let ring = 0.25 + 0.1 * v.cos();
            DVec3::new(ring * u.cos(), ring * u.sin(), 0.1 * v.sin())
        })
        .collect();
    let (mean, max) = surface_error(&mut store, &params, &points);
    eprintln!("torus: mean {mean:.3} voxel, max {max:.3} voxel");
    assert!(mean < 0.2, "mean error {mean} voxels");
    assert!(max < 0.5, "max error {max} voxels");
}

/// Distance (in voxels) of every mesh vertex to the true surface: (mean, max).
fn vertex_error(mesh: &octosurf::core::PolyMesh, shape: &SdfShape, voxel: f64) -> (f64, f64) {
    let d: Vec<f64> = mesh
        .positions()
        .iter()
        .map(|&p| shape.distance(p).abs() / voxel)
        .collect();
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    (mean, d.iter().copied().fold(0.0, f64::max))
}

#[test]
fn fused_sphere_meshes_watertight_and_on_the_surface() {
    let shape = SdfShape::Sphere {
        center: DVec3::ZERO,
        radius: 0.3,
    };
    let params = FusionParams::with_voxel(0.01);
    let mut store = fuse_shape(&shape, &params, 60);
    let mesh = octosurf::tsdf::extract_mesh(&mut store, params.voxel).expect("mesh");
    let report = octosurf::mesh::check(&mesh);
    assert!(report.watertight, "{report:?}");
    assert!(report.oriented, "{report:?}");
    assert_eq!(report.components, 1, "{report:?}");
    assert_eq!(report.genus, Some(0));
    assert!(
        report.volume.is_some_and(|v| v > 0.0),
        "outward orientation: {:?}",
        report.volume
    );
    let (mean, max) = vertex_error(&mesh, &shape, params.voxel);
    eprintln!(
        "sphere mesh: {} vertices, mean {mean:.3} voxel, max {max:.3} voxel",
        mesh.vertex_count()
    );
    assert!(mean < 0.25 && max < 0.5, "mean {mean}, max {max}");
}

#[test]
fn spilling_blocks_does_not_change_the_mesh() {
    let shape = SdfShape::Sphere {
        center: DVec3::new(0.01, -0.02, 0.005),
        radius: 0.25,
    };
    let params = FusionParams::with_voxel(0.02);
    let fuse = |budget: usize| {
        let mut store = BlockStore::temporary(None, false, budget).expect("store");
        for (i, pose) in orbit(12, 1.0).into_iter().enumerate() {
            let depth = render_depth(&shape, INTRINSICS, 320, 240, pose, 3.0);
            let view = FrameView::new(&depth, None, INTRINSICS, pose);
            integrate_frame(&mut store, &view, &params, i as u64).expect("fuse");
        }
        let spilled = store.spill_count();
        (
            octosurf::tsdf::extract_mesh(&mut store, params.voxel).expect("mesh"),
            spilled,
        )
    };
    let (roomy, none) = fuse(1 << 20);
    let (tight, some) = fuse(8);
    assert_eq!(none, 0);
    assert!(some > 0, "the tight run must spill");
    assert_eq!(roomy, tight);
    let report = octosurf::mesh::check(&roomy);
    assert!(report.watertight, "{report:?}");
}

#[test]
fn fused_box_faces_are_within_half_a_voxel() {
    let half = DVec3::new(0.2, 0.15, 0.1);
    let shape = SdfShape::Box {
        center: DVec3::ZERO,
        half,
    };
    let params = FusionParams::with_voxel(0.01);
    let mut store = fuse_shape(&shape, &params, 40);
    // Points on the six faces, more than a truncation away from edges (where the views of two
    // faces meet and projective distances disagree most).
    let mut points = Vec::new();
    for axis in 0..3 {
        for side in [-1.0, 1.0] {
            for i in 0..200 {
                let a = (i as f64 * 0.618_034).fract() * 1.2 - 0.6;
                let b = (i as f64 * 0.414_214).fract() * 1.2 - 0.6;
                let mut p = DVec3::ZERO;
                p[axis] = side * half[axis];
                p[(axis + 1) % 3] = a * half[(axis + 1) % 3];
                p[(axis + 2) % 3] = b * half[(axis + 2) % 3];
                points.push(p);
            }
        }
    }
    let (mean, max) = surface_error(&mut store, &params, &points);
    eprintln!("box: mean {mean:.3} voxel, max {max:.3} voxel");
    assert!(mean < 0.2 && max < 0.5, "mean {mean}, max {max}");
}

fn synthetic_sequence(dir: &std::path::Path, frames: usize) {
    let shape = SdfShape::Torus {
        center: DVec3::new(0.0, 0.0, 0.0),
        major: 0.25,
        minor: 0.1,
    };
    octosurf::tsdf::write_sequence(dir, &shape, INTRINSICS, (320, 240), &orbit(frames, 1.0))
        .expect("write sequence");
}

#[test]
fn a_job_stopped_between_frames_resumes_to_the_same_mesh() {
    use octosurf::tsdf::{fuse_sequence, open_sequence, FuseOptions};
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = dir.path().join("frames");
    synthetic_sequence(&frames, 12);
    let sequence = open_sequence(&frames).expect("sequence");
    let mut options = FuseOptions::with_voxel(0.02);
    let (mut store, report) = fuse_sequence(&sequence, &options).expect("fuse");
    assert!(report.complete);
    let uninterrupted = octosurf::tsdf::extract_mesh(&mut store, 0.02).expect("mesh");

    options.job = Some(dir.path().join("job"));
    options.checkpoint_every = 3;
    options.frame_budget = Some(5);
    let mut runs = 0;
    let resumed = loop {
        let (mut store, report) = fuse_sequence(&sequence, &options).expect("fuse");
        runs += 1;
        if report.complete {
            break octosurf::tsdf::extract_mesh(&mut store, 0.02).expect("mesh");
        }
    };
    assert!(runs >= 3, "{runs} runs");
    assert_eq!(resumed, uninterrupted);

    // The job is driven by one process at a time: while another holds its lock, a fusion
    // into it is refused, naming the holder, and writes nothing.
    let job = options.job.clone().expect("job");
    let state = std::fs::read(job.join("tsdf/state.bin")).expect("state");
    let held = octosurf::job::JobDir::new(&job).lock().expect("lock");
    options.frame_budget = None;
    let busy = fuse_sequence(&sequence, &options)
        .err()
        .expect("a held job is refused");
    assert!(busy.to_string().contains("in use by process"), "{busy}");
    assert_eq!(
        std::fs::read(job.join("tsdf/state.bin")).expect("state"),
        state
    );
    drop(held);

    options.params.voxel = 0.03;
    let refused = fuse_sequence(&sequence, &options)
        .err()
        .expect("other options are refused");
    assert!(
        refused.to_string().contains("other inputs or options"),
        "{refused}"
    );
}

#[test]
fn killing_fuse_at_random_moments_then_finishing_gives_the_same_bytes() {
    use std::process::Command;
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = dir.path().join("frames");
    synthetic_sequence(&frames, 40);
    let frames = frames.to_str().expect("utf-8 path").to_string();
    let clean = dir.path().join("clean.ply");
    let run = crate::common::octosurf(&[
        "fuse",
        &frames,
        "-o",
        clean.to_str().unwrap(),
        "--voxel",
        "0.01",
        "-q",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let job = dir.path().join("job");
    let out = dir.path().join("resumed.ply");
    let args = [
        "fuse",
        &frames,
        "-o",
        out.to_str().unwrap(),
        "--voxel",
        "0.01",
        "-q",
        "--job",
        job.to_str().unwrap(),
        "--checkpoint-every",
        "4",
    ];
    let mut killed_mid_run = 0;
    for delay_ms in [40u64, 80, 120, 160] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .args(args)
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn");
        if delay_ms == 40 {
            // However loaded the machine, the first run is killed only once it has written
            // a checkpoint, so that the last run has something to continue.
            let state = job.join("tsdf").join("state.bin");
            let give_up = std::time::Instant::now() + std::time::Duration::from_secs(60);
            while !state.exists()
                && child.try_wait().expect("wait").is_none()
                && std::time::Instant::now() < give_up
            {
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
        } else {
            std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        }
        if child.try_wait().expect("wait").is_none() {
            killed_mid_run += 1;
        }
        let _ = child.kill(); // SIGKILL: no chance to clean up
        let _ = child.wait();
    }
    assert!(
        killed_mid_run > 0,
        "every run finished before its kill; make the job longer"
    );
    // A run killed after renaming its output into place, before it exited, counts as killed
    // mid-run above; what it left must then be the whole output.
    if out.exists() {
        assert_eq!(
            std::fs::read(&out).expect("output of a killed run"),
            std::fs::read(&clean).expect("clean")
        );
    }
    let run = crate::common::octosurf(&args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(
        !stderr.contains("(0 resumed)"),
        "the last run must continue a killed one: {stderr}"
    );
    assert_eq!(
        std::fs::read(&out).expect("resumed"),
        std::fs::read(&clean).expect("clean")
    );
}

#[test]
fn seven_scenes_frames_fuse_into_an_edge_and_vertex_manifold_room() {
    let Some(dir) = crate::common::shared_file("depth/7scenes") else {
        return;
    };
    use octosurf::tsdf::{fuse_sequence, open_sequence, FuseOptions};
    let sequence = open_sequence(&dir).expect("sequence");
    assert_eq!(sequence.frames.len(), 150);
    let mut options = FuseOptions::with_voxel(0.02);
    options.max_frames = Some(150);
    let (mut store, report) = fuse_sequence(&sequence, &options).expect("fuse");
    assert_eq!(report.frames_fused, 150);
    let mesh = octosurf::tsdf::extract_mesh(&mut store, 0.02).expect("mesh");
    let check = octosurf::mesh::check(&mesh);
    assert_eq!(check.nonmanifold_edges, 0, "{:?}", check.pinched_vertices);
    assert_eq!(
        check.nonmanifold_vertices, 0,
        "{:?}",
        check.pinched_vertices
    );
    assert!(check.oriented, "{check:?}");
    let size = mesh.bounds().size();
    assert!(
        size.max_element() > 1.0 && size.max_element() < 10.0,
        "a room, not {size}"
    );
    assert!(check.area > 2.0, "area {}", check.area);
}

#[test]
fn fused_bytes_do_not_depend_on_the_thread_count() {
    use std::process::Command;
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = dir.path().join("frames");
    synthetic_sequence(&frames, 10);
    let run = |threads: &str| {
        let out = dir.path().join(format!("t{threads}.ply"));
        let status = Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .args(["fuse", frames.to_str().expect("utf-8"), "-o"])
            .arg(&out)
            .args(["--voxel", "0.01", "-q"])
            .env("RAYON_NUM_THREADS", threads)
            .status()
            .expect("run octosurf");
        assert!(status.success());
        std::fs::read(&out).expect("output")
    };
    let one = run("1");
    assert!(one.len() > 1000, "a real mesh");
    assert_eq!(one, run("2"));
}

/// Writes colour images beside a synthetic sequence's depth images: each pixel gets the
/// colour of the world point it sees (red where x > 0, blue elsewhere).
fn paint_sequence(dir: &std::path::Path, poses: &[DMat4]) {
    use octosurf::tsdf::{read_depth_png, write_color_png, ColorImage};
    let k = INTRINSICS;
    for (i, pose) in poses.iter().enumerate() {
        let depth =
            read_depth_png(&dir.join(format!("frame-{i:06}.depth.png")), 1000.0).expect("depth");
        let rgb = (0..depth.height)
            .flat_map(|v| (0..depth.width).map(move |u| (u, v)))
            .map(|(u, v)| {
                let d = f64::from(depth.at(u, v));
                let camera = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let world = pose.transform_point3(camera * d);
                if world.x > 0.0 {
                    [230, 20, 20]
                } else {
                    [20, 20, 230]
                }
            })
            .collect();
        let image = ColorImage {
            width: depth.width,
            height: depth.height,
            rgb,
        };
        write_color_png(&dir.join(format!("frame-{i:06}.color.png")), &image).expect("colour");
    }
}

#[test]
fn colour_images_give_vertices_the_colour_of_what_they_saw() {
    use octosurf::tsdf::{fuse_sequence, open_sequence, FuseOptions};
    let dir = tempfile::tempdir().expect("tempdir");
    let shape = SdfShape::Sphere {
        center: DVec3::ZERO,
        radius: 0.3,
    };
    let poses = orbit(16, 1.0);
    octosurf::tsdf::write_sequence(dir.path(), &shape, INTRINSICS, (320, 240), &poses)
        .expect("write sequence");
    paint_sequence(dir.path(), &poses);
    let sequence = open_sequence(dir.path()).expect("sequence");
    let voxel = 0.02;
    let (mut store, report) =
        fuse_sequence(&sequence, &FuseOptions::with_voxel(voxel)).expect("fuse");
    assert!(report.with_color);
    let mesh = octosurf::tsdf::extract_mesh(&mut store, voxel).expect("mesh");
    assert!(mesh.schema.has_colors);
    assert_eq!(mesh.vertices.colors.len(), mesh.vertex_count());
    let (mut red, mut blue) = (0, 0);
    for (p, c) in mesh.positions().iter().zip(&mesh.vertices.colors) {
        if p.x > 2.0 * voxel {
            assert!(c[0] > 150 && c[2] < 100, "{p} on the +x side is {c:?}");
            red += 1;
        } else if p.x < -2.0 * voxel {
            assert!(c[2] > 150 && c[0] < 100, "{p} on the -x side is {c:?}");
            blue += 1;
        }
    }
    assert!(red > 100 && blue > 100, "{red} red, {blue} blue");

    let mut options = FuseOptions::with_voxel(voxel);
    options.color = false;
    let (mut store, report) = fuse_sequence(&sequence, &options).expect("fuse");
    assert!(!report.with_color);
    let plain = octosurf::tsdf::extract_mesh(&mut store, voxel).expect("mesh");
    assert!(!plain.schema.has_colors);
    assert_eq!(
        plain.positions(),
        mesh.positions(),
        "colour never moves the surface"
    );
}

#[test]
fn a_tum_folder_fuses_to_the_surface_of_the_same_frames_in_seven_scenes_layout() {
    use octosurf::tsdf::render_depth;
    use octosurf::tsdf::{fuse_sequence, open_sequence, FuseOptions};
    use octosurf::tsdf::{write_depth_png, Layout};
    let dir = tempfile::tempdir().expect("tempdir");
    let shape = SdfShape::Torus {
        center: DVec3::ZERO,
        major: 0.25,
        minor: 0.1,
    };
    let poses = orbit(12, 1.0);
    let (seven, tum) = (dir.path().join("seven"), dir.path().join("tum"));
    std::fs::create_dir_all(tum.join("depth")).expect("mkdir");
    // The 7-Scenes folder stores depth at the TUM scale too, so both hold the same numbers.
    octosurf::tsdf::write_sequence(&seven, &shape, INTRINSICS, (320, 240), &poses)
        .expect("write sequence");
    let k = INTRINSICS;
    let intrinsics = format!("{} 0 {}\n0 {} {}\n0 0 1\n", k.fx, k.cx, k.fy, k.cy);
    std::fs::write(tum.join("camera-intrinsics.txt"), intrinsics).expect("write");
    let mut depth_list = String::from("# timestamp filename\n");
    let mut truth = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (i, pose) in poses.iter().enumerate() {
        let depth = render_depth(&shape, INTRINSICS, 320, 240, *pose, 10.0);
        let stamp = 1305031102.0 + i as f64 * 0.1;
        let name = format!("depth/{stamp:.6}.png");
        write_depth_png(&tum.join(&name), &depth, 5000.0).expect("tum depth");
        let seven_depth = seven.join(format!("frame-{i:06}.depth.png"));
        write_depth_png(&seven_depth, &depth, 5000.0).expect("7-scenes depth");
        depth_list += &format!("{stamp:.6} {name}\n");
        let (_, rotation, t) = pose.to_scale_rotation_translation();
        // Ground truth runs at its own rate: a few ms off the depth stamps, with extra rows.
        truth += &format!("{:.6} 9 9 9 0 0 0 1\n", stamp - 0.05);
        truth += &format!(
            "{:.6} {} {} {} {} {} {} {}\n",
            stamp + 0.003,
            t.x,
            t.y,
            t.z,
            rotation.x,
            rotation.y,
            rotation.z,
            rotation.w
        );
    }
    std::fs::write(tum.join("depth.txt"), depth_list).expect("write");
    std::fs::write(tum.join("groundtruth.txt"), truth).expect("write");

    let voxel = 0.01;
    let tum_sequence = open_sequence(&tum).expect("tum");
    assert_eq!(tum_sequence.layout, Layout::Tum);
    assert_eq!(tum_sequence.frames.len(), poses.len());
    assert_eq!(tum_sequence.depth_scale, 5000.0);
    let mut seven_options = FuseOptions::with_voxel(voxel);
    seven_options.depth_scale = Some(5000.0);
    let seven_sequence = open_sequence(&seven).expect("7-scenes");
    let mesh = |sequence: &octosurf::tsdf::Sequence, options: &FuseOptions| {
        let (mut store, _) = fuse_sequence(sequence, options).expect("fuse");
        octosurf::tsdf::extract_mesh(&mut store, voxel).expect("mesh")
    };
    let tum_options = FuseOptions::with_voxel(voxel);
    let from_tum = mesh(&tum_sequence, &tum_options);
    let from_seven = mesh(&seven_sequence, &seven_options);
    let (a, b) = (from_tum.face_count() as f64, from_seven.face_count() as f64);
    assert!(a > 1000.0 && (a - b).abs() <= 0.002 * b, "{a} vs {b} faces");
    let (mean_tum, max_tum) = vertex_error(&from_tum, &shape, voxel);
    let (mean_seven, _) = vertex_error(&from_seven, &shape, voxel);
    assert!(
        mean_tum < 0.25 && max_tum < 0.5,
        "mean {mean_tum}, max {max_tum}"
    );
    assert!(
        (mean_tum - mean_seven).abs() < 0.01,
        "{mean_tum} vs {mean_seven}"
    );
}
