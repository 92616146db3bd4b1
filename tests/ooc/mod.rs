//! Out of core as a user sees it: a run under a cgroup memory cap smaller than its data
//! (page cache counted) gives the uncapped bytes and reads its job only a few times over.
//! Skips with a message where no memory cgroup can be made (not root, no controller).

use std::path::Path;

use crate::common::{octosurf_ok, tree_bytes, MemoryCap};

/// The cap of the test: above the process's own peak (its text, the solve's fixed grids:
/// about 50 MiB), below what the run touches (a 44 MB job directory plus its scratch).
const CAP: u64 = 72 << 20;

/// Most bytes a capped run may read from disk, per byte its job directory ends up holding.
/// At the cap above it reads about 0.6× (26 MB of 44 MB); a pass that went back to looking
/// things up in no order over the finest level would read many times its arrays.
const READS_PER_JOB_BYTE: u64 = 3;

#[test]
fn under_a_memory_cap_a_run_writes_the_uncapped_bytes_and_reads_its_job_at_most_thrice() {
    let Some(cap) = MemoryCap::new(CAP) else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = dir.path().join("torus.ply");
    let cloud_s = cloud.to_string_lossy().into_owned();
    octosurf_ok(&["--quiet", "sample", "torus", "-n", "100000", "-o", &cloud_s]);
    let run = |name: &str| {
        let job = dir.path().join(format!("{name}.job"));
        let mesh = dir.path().join(format!("{name}.ply"));
        let args = [
            "--quiet".to_string(),
            "reconstruct".to_string(),
            cloud_s.clone(),
            "--depth".to_string(),
            "8".to_string(),
            "--memory".to_string(),
            "8M".to_string(),
            "--job".to_string(),
            job.to_string_lossy().into_owned(),
            "-o".to_string(),
            mesh.to_string_lossy().into_owned(),
        ];
        (job, mesh, args)
    };
    let (_, free_mesh, free_args) = run("free");
    let free: Vec<&str> = free_args.iter().map(String::as_str).collect();
    octosurf_ok(&free);
    let (capped_job, capped_mesh, capped_args) = run("capped");
    let capped: Vec<&str> = capped_args.iter().map(String::as_str).collect();
    let out = cap
        .command(Path::new(env!("CARGO_BIN_EXE_octosurf")), &capped)
        .output()
        .expect("sh runs");
    assert!(
        out.status.success(),
        "the capped run failed ({:?}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let (a, b) = (
        std::fs::read(&free_mesh).expect("uncapped mesh"),
        std::fs::read(&capped_mesh).expect("capped mesh"),
    );
    assert!(a == b, "the capped mesh differs from the uncapped one");
    let stats: serde_json::Value = serde_json::from_slice(
        &std::fs::read(capped_job.join("stats.json")).expect("the capped run's stats"),
    )
    .expect("stats are JSON");
    let read = stats["reconstruct"]["bytes_read"]
        .as_u64()
        .expect("bytes_read in the stats");
    let job_bytes = tree_bytes(&capped_job);
    assert!(
        job_bytes > CAP / 2,
        "the job is too small to test the cap: {job_bytes} bytes"
    );
    assert!(
        read <= READS_PER_JOB_BYTE * job_bytes,
        "under a {} MiB cap the run read {read} bytes for a job of {job_bytes} bytes (at most \
         {READS_PER_JOB_BYTE}× allowed)",
        CAP >> 20
    );
}
