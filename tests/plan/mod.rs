//! `octosurf plan`: the Slurm scripts (a chain of array jobs, each stage `afterok` on every
//! task of the one before, `--requeue`, the per-task memory) and the submit script run
//! against a stand-in `sbatch`; the `--local` plan run end to end gives the mesh of one
//! `reconstruct`, byte for byte.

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
        "03-ingest.sbatch",
        "04-solve.sbatch",
        "05-extract.sbatch",
        "06-components.sbatch",
        "07-assemble.sbatch",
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
    assert!(read(names[4]).contains("--task \"$task\" --tasks 3"));
    assert!(
        !read(names[2]).contains("--array"),
        "the finish is one process"
    );
    assert!(
        read(names[6]).contains("-o "),
        "the assembly writes the output"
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
    assert_eq!(calls.len(), 7, "{calls:?}");
    assert_eq!(calls[0], "--parsable 01-ingest-scan.sbatch");
    assert_eq!(
        calls[1],
        "--parsable --dependency=afterok:100_0 02-ingest-spill.sbatch"
    );
    assert_eq!(
        calls[2],
        "--parsable --dependency=afterok:101_0:101_1:101_2 03-ingest.sbatch"
    );
    assert_eq!(
        calls[3],
        "--parsable --dependency=afterok:102 04-solve.sbatch"
    );
    assert_eq!(
        calls[6],
        "--parsable --dependency=afterok:105_0:105_1:105_2 07-assemble.sbatch"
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

#[test]
fn plan_local_runs_end_to_end_and_gives_the_mesh_of_reconstruct() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = sphere(dir.path(), "20000");
    let job = dir.path().join("job");
    let planned = dir.path().join("planned.ply");
    let out = plan(&[
        &cloud,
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
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let script = String::from_utf8_lossy(&out.stdout).into_owned();
    let commands = script
        .lines()
        .filter(|l| l.contains("octosurf") && !l.starts_with('#'));
    assert_eq!(commands.count(), 1 + 3 + 1 + 1 + 3 + 3 + 1, "{script}");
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
    let single = dir.path().join("single.ply");
    octosurf_ok(&[
        "-q",
        "reconstruct",
        &cloud,
        "--depth",
        "6",
        "-o",
        single.to_str().expect("utf-8"),
    ]);
    let (a, b) = (
        std::fs::read(&planned).expect("planned"),
        std::fs::read(&single).expect("single"),
    );
    assert!(
        !a.is_empty() && a == b,
        "the plan's mesh is reconstruct's, byte for byte"
    );
}
