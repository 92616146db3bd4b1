//! The command line as a user meets it: a closed pipe, options out of range, an output that
//! is an input, outputs that cannot be written, missing inputs, `iso` levels, empty results,
//! `-q`, and `check --require`.

use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common::{octosurf, octosurf_ok};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_octosurf"))
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A small oriented sphere cloud and a closed tetrahedron in `dir`.
fn inputs(dir: &Path) -> (PathBuf, PathBuf) {
    let cloud = dir.join("sphere.ply");
    octosurf_ok(&[
        "sample",
        "sphere",
        "-n",
        "3000",
        "-o",
        cloud.to_str().unwrap(),
    ]);
    let tet = dir.join("tet.off");
    std::fs::write(
        &tet,
        "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
    )
    .expect("write tet");
    (cloud, tet)
}

/// Runs the binary with its standard output a pipe whose reading end is already closed.
fn with_closed_stdout(args: &[&str]) -> Output {
    let mut fds = [0; 2];
    // SAFETY: `pipe` fills the two descriptors of the array it is given.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    // SAFETY: both descriptors were just made by `pipe` and are owned here only.
    let (read_end, write_end) =
        unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    drop(read_end);
    bin()
        .args(args)
        .stdout(Stdio::from(write_end))
        .stderr(Stdio::piped())
        .output()
        .expect("runs")
}

#[test]
fn a_closed_stdout_is_a_quiet_success_for_every_printing_verb() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, tet) = inputs(dir.path());
    let job = dir.path().join("job");
    octosurf_ok(&[
        "-q",
        "ingest",
        cloud.to_str().unwrap(),
        "--job",
        job.to_str().unwrap(),
        "--depth",
        "4",
    ]);
    let (cloud, tet, job) = (
        cloud.to_str().unwrap(),
        tet.to_str().unwrap(),
        job.to_str().unwrap(),
    );
    for args in [
        vec!["info", cloud],
        vec!["info", "--json", cloud],
        vec!["info", job],
        vec!["info", "--json", job],
        vec!["check", tet],
        vec!["check", "--json", tet],
        vec!["check", "--json", "--self-intersections", tet],
    ] {
        let out = with_closed_stdout(&args);
        assert!(
            out.status.success(),
            "{args:?}: {:?} {}",
            out.status,
            text(&out.stderr)
        );
        assert!(out.stderr.is_empty(), "{args:?}: {}", text(&out.stderr));
    }
}

#[test]
fn options_out_of_their_range_are_refused_naming_the_bound() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, tet) = inputs(dir.path());
    let (cloud, tet) = (cloud.to_str().unwrap(), tet.to_str().unwrap());
    let out = dir.path().join("out.ply");
    let out = out.to_str().unwrap();
    let job = dir.path().join("job");
    let job = job.to_str().unwrap();
    // The deepest supported depth is the library's, whatever it is.
    let deepest = octosurf::octree::MAX_BUILD_DEPTH;
    let depth_300 = format!("300 is not in 1..={deepest}");
    let depth_0 = format!("0 is not in 1..={deepest}");
    // Threads: eight per core this process may use, named with the count and the cores.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads_bound = format!("at most {} here (8 per core, {cores} cores", 8 * cores);
    let one_too_many = (8 * cores + 1).to_string();
    for (args, expected) in [
        (
            vec![
                "subdivide",
                tet,
                "--scheme",
                "loop",
                "--levels",
                "40",
                "-o",
                out,
            ],
            "at most",
        ),
        (
            vec!["--threads", "100000", "info", tet],
            threads_bound.as_str(),
        ),
        (
            vec!["--threads", &one_too_many, "info", tet],
            threads_bound.as_str(),
        ),
        (
            vec!["--threads", "-2", "info", tet],
            "threads: expected at least 1",
        ),
        (
            vec!["ingest", cloud, "--job", job, "--depth", "300"],
            depth_300.as_str(),
        ),
        (
            vec!["reconstruct", cloud, "-o", out, "--depth", "0"],
            depth_0.as_str(),
        ),
        (
            vec!["reconstruct", cloud, "-o", out, "--memory", "-5G"],
            "must be above 0",
        ),
        (
            vec!["reconstruct", cloud, "-o", out, "--min-component", "2"],
            "from 0 to 1",
        ),
        (
            vec![
                "reconstruct",
                cloud,
                "-o",
                out,
                "--method",
                "hoppe",
                "--resolution",
                "100000",
            ],
            "2..=1024",
        ),
        (
            vec!["render", tet, "-o", "x.png", "--size", "100000x10"],
            "from 1 to 8192",
        ),
        (
            vec!["solve", "--job", job, "--iters", "0"],
            "0 is not in 1..=1000",
        ),
        (
            vec!["sample", "sphere", "-n", "0", "-o", out],
            "0 is not in 1..",
        ),
        (
            vec!["sample", "sphere", "--outliers", "-0.5", "-o", out],
            "from 0 to 1",
        ),
        // Negative counts are named as such, whatever the option's integer type.
        (
            vec!["sample", "sphere", "-n", "-5", "-o", out],
            "-5 is not in 1..",
        ),
        (
            vec!["normals", cloud, "-o", out, "--normals-k", "-3"],
            "-3 is not in 3..=1024",
        ),
        (
            vec![
                "subdivide",
                tet,
                "--scheme",
                "loop",
                "--levels",
                "-1",
                "-o",
                out,
            ],
            "-1 is not in 0..=64",
        ),
        (
            vec!["render", tet, "-o", "x.png", "--size", "-5x5"],
            "bad size \"-5\"",
        ),
        (
            vec![
                "iso", tet, "--dims", "-8,8,8", "--type", "u8", "--level", "1", "-o", out,
            ],
            "-8 in \"-8,8,8\" is not a sample count",
        ),
    ] {
        let run = octosurf(&args);
        let said = text(&run.stderr);
        assert!(!run.status.success(), "{args:?} succeeded");
        assert!(
            said.contains(expected),
            "{args:?}: expected {expected:?} in: {said}"
        );
        assert!(!said.contains("panicked"), "{args:?}: {said}");
    }
    assert!(!Path::new(out).exists(), "a refused run wrote its output");
    // A point whose first coordinate is negative is a value, not an option.
    octosurf_ok(&["-q", "normals", cloud, "-o", out, "--viewpoint", "-1,2,3"]);
    // The bound itself is accepted.
    octosurf_ok(&["-q", "--threads", &(8 * cores).to_string(), "info", tet]);
}

#[test]
fn an_output_that_is_an_input_is_refused_unless_forced_and_links_are_written_through() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, tet) = inputs(dir.path());
    let before = std::fs::read(&cloud).expect("cloud");
    let link = dir.path().join("link.ply");
    std::os::unix::fs::symlink("sphere.ply", &link).expect("symlink");
    let (c, t, l) = (
        cloud.to_str().unwrap(),
        tet.to_str().unwrap(),
        link.to_str().unwrap(),
    );
    for args in [
        vec!["reconstruct", c, "-o", c, "--depth", "4"],
        vec![
            "reconstruct",
            c,
            "-o",
            l,
            "--method",
            "hoppe",
            "--resolution",
            "16",
        ],
        vec!["normals", c, "-o", c],
        vec!["convert", c, l],
        vec!["sample", "--mesh", t, "-o", t],
        vec!["subdivide", t, "--scheme", "loop", "-o", t],
    ] {
        let run = octosurf(&args);
        let said = text(&run.stderr);
        assert!(!run.status.success(), "{args:?} succeeded");
        assert!(
            said.contains("is the input") && said.contains("--force"),
            "{args:?}: {said}"
        );
    }
    assert_eq!(
        std::fs::read(&cloud).expect("cloud"),
        before,
        "an input was changed"
    );
    // Forced, the input is replaced through the link, which stays a link.
    let off = dir.path().join("sphere.off");
    octosurf_ok(&["convert", c, off.to_str().unwrap()]);
    octosurf_ok(&["convert", off.to_str().unwrap(), l, "--force"]);
    assert!(std::fs::symlink_metadata(&link)
        .expect("link")
        .file_type()
        .is_symlink());
    let info = text(&octosurf(&["info", c]).stdout);
    assert!(info.contains("points:    3000"), "{info}");
}

#[test]
fn an_output_folder_that_is_missing_stops_the_run_before_any_work() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, _) = inputs(dir.path());
    let temp = dir.path().join("tmp");
    std::fs::create_dir(&temp).expect("tmp");
    let out = dir.path().join("missing/mesh.ply");
    let run = bin()
        .args([
            "reconstruct",
            cloud.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ])
        .env("TMPDIR", &temp)
        .output()
        .expect("runs");
    let said = text(&run.stderr);
    assert!(!run.status.success());
    assert!(
        said.contains("the folder") && said.contains("does not exist"),
        "{said}"
    );
    assert_eq!(
        std::fs::read_dir(&temp).expect("tmp").count(),
        0,
        "a temporary job was made"
    );
    // A folder that takes no new file, even for root (tests run as root in CI, where a
    // chmod would not stop a write): refused before any work too.
    let run = bin()
        .args([
            "reconstruct",
            cloud.to_str().unwrap(),
            "-o",
            "/proc/octosurf-mesh.ply",
        ])
        .env("TMPDIR", &temp)
        .output()
        .expect("runs");
    let said = text(&run.stderr);
    assert!(!run.status.success());
    assert!(said.contains("does not take new files"), "{said}");
    assert_eq!(std::fs::read_dir(&temp).expect("tmp").count(), 0, "{said}");
}

/// A missing input stops `reconstruct` and `ingest` before a job is made: no temporary job
/// is left behind to "resume", and no job folder is created.
#[test]
fn a_missing_input_stops_the_run_before_a_job_is_made() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, _) = inputs(dir.path());
    let temp = dir.path().join("tmp");
    std::fs::create_dir(&temp).expect("tmp");
    let missing = dir.path().join("missing.ply");
    let out = dir.path().join("mesh.ply");
    let job = dir.path().join("job");
    let (c, m, o, j) = (
        cloud.to_str().unwrap(),
        missing.to_str().unwrap(),
        out.to_str().unwrap(),
        job.to_str().unwrap(),
    );
    for args in [
        vec!["reconstruct", c, m, "-o", o],
        vec!["reconstruct", dir.path().to_str().unwrap(), "-o", o],
        vec!["ingest", c, m, "--job", j],
    ] {
        let run = bin()
            .args(&args)
            .env("TMPDIR", &temp)
            .output()
            .expect("runs");
        let said = text(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {said}");
        assert!(
            said.contains("missing.ply") || said.contains("is a folder"),
            "{args:?}: {said}"
        );
        assert!(!said.contains("is kept"), "{args:?}: {said}");
        assert_eq!(
            std::fs::read_dir(&temp).expect("tmp").count(),
            0,
            "{args:?}: a temporary job was made"
        );
    }
    assert!(!job.exists(), "a job folder was made for a missing input");
    assert!(!out.exists());
}

/// `iso --level` must be a finite number within the volume's values: NaN, infinities and a
/// level outside the data are refused before anything is written.
#[test]
fn iso_levels_that_are_not_finite_or_outside_the_values_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let volume = dir.path().join("ramp.raw");
    let values: Vec<u8> = (0..4 * 4 * 4).map(|i| (i * 3) as u8).collect();
    std::fs::write(&volume, &values).expect("volume");
    let out = dir.path().join("iso.ply");
    let (v, o) = (volume.to_str().unwrap(), out.to_str().unwrap());
    let iso = |level: &str| {
        octosurf(&[
            "iso", v, "--dims", "4,4,4", "--type", "u8", "--level", level, "-o", o,
        ])
    };
    for (level, code, expected) in [
        ("NaN", 2, "expected a finite number"),
        ("inf", 2, "expected a finite number"),
        ("1000", 1, "--level 1000 is outside the values of"),
        ("-5", 1, "(0 to 189)"),
    ] {
        let run = iso(level);
        let said = text(&run.stderr);
        assert_eq!(run.status.code(), Some(code), "{level}: {said}");
        assert!(said.contains(expected), "{level}: {said}");
        assert!(!out.exists(), "{level}: an output was written");
    }
    let run = iso("90");
    assert!(run.status.success(), "{}", text(&run.stderr));
    let report = octosurf(&["check", "--json", o]);
    let report: serde_json::Value = serde_json::from_slice(&report.stdout).expect("json");
    assert!(report["faces"].as_u64() > Some(0), "{report}");
}

#[test]
fn empty_results_exit_3_and_inputs_without_usable_points_say_why() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, _) = inputs(dir.path());
    let out = dir.path().join("out.ply");
    let (c, o) = (cloud.to_str().unwrap(), out.to_str().unwrap());
    let run = octosurf(&["reconstruct", c, "-o", o, "--depth", "5", "--trim", "1000"]);
    assert_eq!(run.status.code(), Some(3), "{}", text(&run.stderr));
    assert!(
        text(&run.stderr).contains("is empty"),
        "{}",
        text(&run.stderr)
    );
    let line = dir.path().join("line.csv");
    std::fs::write(&line, "0,0\n1,1\n2,2\n3,3\n").expect("line");
    let run = octosurf(&["delaunay", line.to_str().unwrap(), "-o", o]);
    assert_eq!(run.status.code(), Some(3), "{}", text(&run.stderr));

    let nan = dir.path().join("nan.xyz");
    std::fs::write(&nan, "nan 0 0 0 0 1\n".repeat(20)).expect("nan");
    let same = dir.path().join("same.xyz");
    std::fs::write(&same, "0.5 0.5 0.5\n".repeat(500)).expect("same");
    let empty = dir.path().join("empty.ply");
    std::fs::write(
        &empty,
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
         property float z\nend_header\n",
    )
    .expect("empty");
    for (input, why) in [
        (&nan, "20 with a NaN or infinite coordinate"),
        (&same, "neighbours span no plane"),
        (&empty, "the inputs hold no points"),
    ] {
        let run = octosurf(&[
            "reconstruct",
            input.to_str().unwrap(),
            "-o",
            o,
            "--depth",
            "5",
        ]);
        let said = text(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{input:?}: {said}");
        assert!(
            said.contains("no usable points") && said.contains(why),
            "{input:?}: {said}"
        );
        assert!(!said.contains("is kept"), "nothing to resume: {said}");
    }
}

#[test]
fn quiet_runs_print_errors_only() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, _) = inputs(dir.path());
    let job = dir.path().join("job");
    let out = dir.path().join("out.ply");
    let (c, j, o) = (
        cloud.to_str().unwrap(),
        job.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    for args in [
        vec!["-q", "ingest", c, "--job", j, "--depth", "5"],
        vec!["-q", "solve", "--job", j],
        vec!["-q", "extract", "--job", j, "-o", o],
        vec!["-q", "reconstruct", c, "-o", o, "--depth", "5"],
        vec!["-q", "normals", c, "-o", o],
        vec!["-q", "convert", c, o],
    ] {
        let said = octosurf_ok(&args);
        assert!(said.is_empty(), "{args:?} said: {said}");
    }
    let run = octosurf(&["-q", "extract", "--job", j, "-o", "/nonexistent/out.ply"]);
    assert!(!run.status.success());
    assert!(text(&run.stderr).contains("does not exist"));
}

#[test]
fn check_require_gates_a_pipeline_on_what_the_mesh_lacks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, tet) = inputs(dir.path());
    let open = dir.path().join("open.off");
    std::fs::write(&open, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").expect("open");
    let all = "watertight,manifold,oriented";
    octosurf_ok(&["check", tet.to_str().unwrap(), "--require", all]);
    let run = octosurf(&["check", open.to_str().unwrap(), "--require", all]);
    assert_eq!(run.status.code(), Some(4));
    let said = text(&run.stderr);
    assert!(said.contains("not watertight (3 boundary edges"), "{said}");
    assert!(
        !said.contains("not oriented") && !said.contains("not manifold"),
        "{said}"
    );
    octosurf_ok(&[
        "check",
        open.to_str().unwrap(),
        "--require",
        "manifold,oriented",
    ]);
}

#[test]
fn degenerate_clouds_give_a_mesh_and_a_warning_naming_what_is_degenerate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = |name: &str, points: &[[f64; 3]]| {
        let path = dir.path().join(name);
        let lines: String = points
            .iter()
            .map(|p| format!("{} {} {} 0 0 1\n", p[0], p[1], p[2]))
            .collect();
        std::fs::write(&path, lines).expect("cloud");
        path
    };
    let line: Vec<[f64; 3]> = (0..500)
        .map(|i| [f64::from(i) / 500.0, 2.0 * f64::from(i) / 500.0, 0.3])
        .collect();
    let cases = [
        (cloud("one.xyz", &[[0.1, 0.2, 0.3]]), "one position"),
        (
            cloud("two.xyz", &[[0.1, 0.2, 0.3], [0.5, 0.5, 0.5]]),
            "one line",
        ),
        (
            cloud(
                "three.xyz",
                &[[0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [0.9, 0.1, 0.4]],
            ),
            "one plane",
        ),
        (cloud("line.xyz", &line), "one line"),
        (
            cloud("same.xyz", &vec![[0.5, 0.5, 0.5]; 1000]),
            "one position",
        ),
    ];
    for (input, warning) in &cases {
        for depth in ["3", "5"] {
            let mut bytes = Vec::new();
            for threads in ["1", "2"] {
                let out = dir.path().join(format!("mesh-{threads}.ply"));
                let args = [
                    "--threads",
                    threads,
                    "reconstruct",
                    input.to_str().unwrap(),
                    "-o",
                    out.to_str().unwrap(),
                    "--depth",
                    depth,
                ];
                let said = octosurf_ok(&args);
                assert!(said.contains(warning), "{args:?}: {said}");
                let check = octosurf(&["check", "--json", out.to_str().unwrap()]);
                let report: serde_json::Value =
                    serde_json::from_slice(&check.stdout).expect("check json");
                assert!(report["faces"].as_u64() > Some(0), "{args:?}: {report}");
                assert_eq!(report["nonmanifold_edges"], 0, "{args:?}: {report}");
                assert_eq!(report["oriented"], true, "{args:?}: {report}");
                bytes.push(std::fs::read(&out).expect("mesh"));
            }
            assert!(
                bytes[0] == bytes[1],
                "{input:?} at depth {depth}: the bytes depend on threads"
            );
        }
    }
}
