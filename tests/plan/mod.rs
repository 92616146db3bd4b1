//! `octosurf plan`: the Slurm scripts (a chain of array jobs, each stage `afterok` on every
//! task of the one before, `--requeue`, the per-task memory) and the submit script run
//! against a stand-in `sbatch`; the `--local` plan run end to end (its assembly as tasks too)
//! gives the mesh of one `reconstruct`, byte for byte.

use std::path::Path;
use std::process::Command;

use crate::common::octosurf_ok;

fn sphere(dir: &Path, points: &str) -> String {
    let cloud = dir.join("sphere.ply");
    let c = cloud.to_str().expect("utf-8").to_string();
    octosurf_ok(&["-q", "sample", "sphere", "-n", points, "-o", &c]);
    c
}

fn plan(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .arg("plan")
        .args(args)
        .output()
        .expect("runs")
}

#[test]
fn plan_slurm_writes_a_chain_of_requeueable_array_jobs_with_the_memory_asked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = sphere(dir.path(), "3000");
    let job = dir.path().join("job");
    let j = job.to_str().expect("utf-8");
    let out = plan(&[
        &cloud,
        "--job",
        j,
        "-o",
        "mesh.ply",
        "--depth",
        "5",
        "--slurm",
        "--tasks",
        "3",
        "--mem",
        "2G",
        "--partition",
        "batch",
        "--time",
        "00:30:00",
        "--account",
        "lab",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let slurm = job.join("slurm");
    let submit = slurm.join("submit.sbatch");
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("sbatch {}", submit.display()),
        "stdout is the one command that submits the chain"
    );
    let read = |name: &str| std::fs::read_to_string(slurm.join(name)).expect(name);
    let names = [
        "01-ingest-scan.sbatch",
        "02-ingest-spill.sbatch",
        "03-ingest-merge.sbatch",
        "04-ingest-closure.sbatch",
        "05-ingest.sbatch",
        "06-solve-coarse.sbatch",
        "07-solve-slabs.sbatch",
        "08-solve.sbatch",
        "09-extract.sbatch",
        "10-components.sbatch",
        "11-assemble-pieces.sbatch",
        "12-assemble.sbatch",
    ];
    for name in names {
        let script = read(name);
        for line in [
            "#SBATCH --requeue",
            "#SBATCH --mem=2048M",
            "#SBATCH --partition=batch",
            "#SBATCH --time=00:30:00",
            "#SBATCH --account=lab",
        ] {
            assert!(script.contains(line), "{name} lacks {line}:\n{script}");
        }
        assert!(
            script.contains("--memory 2G"),
            "the budget is --mem:\n{script}"
        );
        assert!(
            script.contains("scontrol requeue"),
            "{name} requeues itself when cancelled"
        );
    }
    // One input: one scan task; the other arrays have three.
    assert!(read(names[0]).contains("#SBATCH --array=0-0"));
    assert!(read(names[0]).contains("--task \"$task\" --tasks 1 --scan-tasks"));
    assert!(read(names[1]).contains("#SBATCH --array=0-2"));
    assert!(read(names[2]).contains("--task \"$task\" --tasks 3 --merge-tasks"));
    assert!(read(names[3]).contains("--task \"$task\" --tasks 3 --closure-tasks"));
    assert!(read(names[5]).contains("solve --job") && read(names[5]).contains("--coarse-levels"));
    assert!(read(names[6]).contains("solve --job") && read(names[6]).contains("--tasks 3"));
    assert!(read(names[8]).contains("--task \"$task\" --tasks 3"));
    assert!(read(names[10]).contains("--task \"$task\" --tasks 3 --assembly-tasks"));
    for single in [4, 5, 7, 11] {
        assert!(
            !read(names[single]).contains("--array"),
            "{} is one process",
            names[single]
        );
    }
    assert!(
        read(names[11]).contains("-o "),
        "the assembly's finish writes the output"
    );
    // The submit script, run against a stand-in sbatch that logs its arguments.
    let bin = dir.path().join("bin");
    std::fs::create_dir_all(&bin).expect("bin");
    let log = dir.path().join("sbatch.log");
    let fake = format!(
        "#!/bin/sh\nn=$(wc -l < {log} 2>/dev/null || echo 0)\necho \"$*\" >> {log}\necho $((n + 100))\n",
        log = log.display()
    );
    std::fs::write(bin.join("sbatch"), fake).expect("fake sbatch");
    let status = Command::new("chmod")
        .args(["+x", bin.join("sbatch").to_str().expect("utf-8")])
        .status()
        .expect("chmod");
    assert!(status.success());
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let ran = Command::new("bash")
        .arg(&submit)
        .env("PATH", path)
        .output()
        .expect("bash");
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let calls = std::fs::read_to_string(&log).expect("log");
    let calls: Vec<&str> = calls.lines().collect();
    let after = |ids: &str, file: &str| format!("--parsable --dependency=afterok:{ids} {file}");
    assert_eq!(
        calls,
        [
            "--parsable 01-ingest-scan.sbatch".to_string(),
            after("100_0", names[1]),
            after("101_0:101_1:101_2", names[2]),
            after("102_0:102_1:102_2", names[3]),
            after("103_0:103_1:103_2", names[4]),
            after("104", names[5]),
            after("105", names[6]),
            after("106_0:106_1:106_2", names[7]),
            after("107", names[8]),
            after("108_0:108_1:108_2", names[9]),
            after("109_0:109_1:109_2", names[10]),
            after("110_0:110_1:110_2", names[11]),
        ]
    );
    let jobs = std::fs::read_to_string(slurm.join("jobs.txt")).expect("jobs.txt");
    assert!(jobs.contains("02-ingest-spill.sbatch 101 3"), "{jobs}");
}

#[test]
fn plan_slurm_needs_a_memory_and_refuses_a_bad_partition() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = sphere(dir.path(), "1000");
    let j = dir.path().join("job");
    let j = j.to_str().expect("utf-8");
    let out = plan(&[&cloud, "--job", j, "-o", "m.ply", "--slurm"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--memory"));
    let out = plan(&[
        &cloud,
        "--job",
        j,
        "-o",
        "m.ply",
        "--slurm",
        "--mem",
        "1G",
        "--partition",
        "a;b",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--partition"));
}

/// An input without normals is planned (the scan tasks estimate them): every ingest stage
/// gets the normals options, negative viewpoint coordinates in one word.
#[test]
fn plan_takes_inputs_without_normals_and_passes_the_normals_options() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = dir.path().join("bare.xyz");
    std::fs::write(&cloud, "0 0 0\n1 0 0\n0 1 0\n0 0 1\n").expect("write");
    let j = dir.path().join("job");
    let out = plan(&[
        cloud.to_str().expect("utf-8"),
        "--job",
        j.to_str().expect("utf-8"),
        "-o",
        "m.ply",
        "--local",
        "--normals-k",
        "12",
        "--viewpoint=-1,2,3",
    ]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ingest: Vec<&str> = said
        .lines()
        .filter(|l| !l.starts_with('#') && l.contains(" ingest "))
        .collect();
    assert_eq!(
        ingest.len(),
        14,
        "a scan task, 4 spill, 4 merge and 4 closure tasks, the finish:\n{said}"
    );
    for line in ingest {
        assert!(
            line.contains("--normals auto --normals-k 12 --confidence auto --viewpoint=-1,2,3"),
            "{line}"
        );
    }
}

/// Runs `plan --local` with `extra` for a 20,000-point sphere at depth 6 in `dir/job`, then
/// the plan's commands; returns the planned mesh.
fn run_local_plan(dir: &Path, cloud: &str, extra: &[&str]) -> std::path::PathBuf {
    let job = dir.join("job");
    let planned = dir.join("planned.ply");
    let mut args = vec![
        cloud,
        "--job",
        job.to_str().expect("utf-8"),
        "-o",
        planned.to_str().expect("utf-8"),
        "--depth",
        "6",
        "--memory",
        "64M",
        "--local",
        "--tasks",
        "3",
    ];
    args.extend(extra);
    let out = plan(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let script = String::from_utf8_lossy(&out.stdout).into_owned();
    let ran = Command::new("sh")
        .arg("-c")
        .arg(&script)
        .output()
        .expect("sh");
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    planned
}

/// `reconstruct` of `cloud` at depth 6, keeping its job in `dir/single`; returns the mesh.
fn reconstruct(dir: &Path, cloud: &str) -> std::path::PathBuf {
    let single = dir.join("single.ply");
    let job = dir.join("single");
    octosurf_ok(&[
        "-q",
        "reconstruct",
        cloud,
        "--depth",
        "6",
        "--job",
        job.to_str().expect("utf-8"),
        "-o",
        single.to_str().expect("utf-8"),
    ]);
    single
}

/// The mean distance of a watertight mesh's vertices to the unit sphere `octosurf sample`
/// samples.
fn sphere_error(mesh: &Path) -> f64 {
    let mesh = octosurf::io::read_mesh(mesh).expect("mesh");
    let check = octosurf::mesh::check(&mesh);
    assert!(check.watertight, "{check:?}");
    let p = &mesh.vertices.positions;
    p.iter().map(|v| (v.length() - 1.0).abs()).sum::<f64>() / p.len() as f64
}

/// The point and level files of a job's store.
fn store_files(job: &Path) -> Vec<(String, Vec<u8>)> {
    let dir = job.join("octree");
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .expect("store")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("points.") || n.starts_with("level-"))
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).expect("read");
            (n, bytes)
        })
        .collect();
    files.sort();
    files
}

#[test]
fn plan_local_with_slab_tasks_gives_the_store_of_one_process_and_a_mesh_within_the_agreement() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = sphere(dir.path(), "20000");
    let planned = run_local_plan(dir.path(), &cloud, &[]);
    let single = reconstruct(dir.path(), &cloud);
    let planned_store = store_files(&dir.path().join("job"));
    assert!(
        planned_store.len() > 10,
        "{} store files",
        planned_store.len()
    );
    assert!(
        planned_store == store_files(&dir.path().join("single")),
        "the ingest tasks' store is one process's"
    );
    let (slabs, one) = (sphere_error(&planned), sphere_error(&single));
    eprintln!("3 slab tasks: mean error {slabs:.4e}, one process {one:.4e}");
    assert!(
        slabs <= 1.02 * one,
        "3 slabs: {slabs:.3e}, one process {one:.3e}"
    );
}

#[test]
fn plan_local_runs_end_to_end_and_gives_the_mesh_of_reconstruct() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = sphere(dir.path(), "20000");
    let out = plan(&[
        &cloud,
        "--job",
        "j",
        "-o",
        "m.ply",
        "--tasks",
        "3",
        "--solve-tasks",
        "1",
        "--local",
    ]);
    let script = String::from_utf8_lossy(&out.stdout).into_owned();
    let commands = script
        .lines()
        .filter(|l| l.contains("octosurf") && !l.starts_with('#'));
    assert_eq!(
        commands.count(),
        1 + 3 + 3 + 3 + 1 + 1 + 3 + 3 + 3 + 1,
        "{script}"
    );
    let planned = run_local_plan(dir.path(), &cloud, &["--solve-tasks", "1"]);
    let single = reconstruct(dir.path(), &cloud);
    let (a, b) = (
        std::fs::read(&planned).expect("planned"),
        std::fs::read(&single).expect("single"),
    );
    assert!(
        !a.is_empty() && a == b,
        "the plan's mesh is reconstruct's, byte for byte"
    );
}
