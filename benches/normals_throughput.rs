//! Throughput of normal estimation on a 1M-point cloud with k = 16, in wall time and in CPU
//! time, for the target (≥ 1M points/s on 2 cores) on a machine that may be shared.
//!
//! Not a criterion bench: criterion measures wall time only, and on a loaded machine the wall
//! rate says more about the neighbours' builds than about this code. Each run times
//! `estimate_oriented(.., Orientation::None)` (Morton order, grid neighbour search, plane
//! fits, back to the input's order) and reads the process's user + system CPU seconds around
//! it. The CPU-normalised rate, points / (user + sys) × threads, is what the wall rate would be
//! with every thread on a core of its own; it is an estimate of the quiet-machine figure, not a
//! measurement of it (the wall rate is printed beside it, with the load average).
//!
//! Run: `CARGO_TARGET_DIR=... cargo bench --bench normals_throughput` (options after `--`:
//! `--points N` (default 1000000), `--runs R` (default 5), `--k K` (default 16), `--shape
//! torus|sphere|double-torus`, `--csv FILE` to append one line per run). The thread count is
//! rayon's (`RAYON_NUM_THREADS`).

use std::io::Write;
use std::time::Instant;

use octosurf::memory::cpu_seconds;
use octosurf::normals::{estimate_oriented, NormalParams, Orientation};
use octosurf::sample::{Rng, Shape};

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|t| t.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn main() {
    let mut points = 1_000_000usize;
    let mut runs = 5usize;
    let mut k = 16usize;
    let mut shape_name = String::from("torus");
    let mut csv: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = |name: &str| {
            args.next()
                .unwrap_or_else(|| panic!("{name} needs a value"))
        };
        match arg.as_str() {
            "--points" => points = value("--points").parse().expect("--points N"),
            "--runs" => runs = value("--runs").parse().expect("--runs R"),
            "--k" => k = value("--k").parse().expect("--k K"),
            "--shape" => shape_name = value("--shape"),
            "--csv" => csv = Some(value("--csv")),
            // cargo bench passes --bench; criterion-style filters are ignored.
            _ => {}
        }
    }
    let shape = Shape::standard(&shape_name, 1.0).expect("a standard shape name");
    let positions = shape.sample(points, &mut Rng::new(1)).positions;
    let params = NormalParams { k, radius: None };
    let threads = rayon::current_num_threads();
    println!(
        "normal estimation, {points} points on a {shape_name}, k = {k}, {threads} threads \
         (release build, estimate_oriented without orientation)"
    );
    println!(
        "{:>4} {:>9} {:>9} {:>12} {:>14} {:>16}  load",
        "run", "wall s", "cpu s", "pts/s wall", "pts per cpu-s", "pts/s cpu-norm."
    );
    let mut best_wall = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    for run in 0..runs {
        let load = load_average();
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let estimate =
            estimate_oriented(&positions, &params, &Orientation::None).expect("estimation");
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        std::hint::black_box(&estimate);
        let per_cpu = points as f64 / cpu.max(1e-9);
        println!(
            "{run:>4} {wall:>9.3} {cpu:>9.2} {:>12.0} {per_cpu:>14.0} {:>16.0}  {load}",
            points as f64 / wall,
            per_cpu * threads as f64,
        );
        best_wall = best_wall.min(wall);
        best_cpu = best_cpu.min(cpu);
        if let Some(path) = &csv {
            let mut file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .expect("CSV file");
            writeln!(
                file,
                "{shape_name},{points},{k},{threads},{run},{wall:.4},{cpu:.3},{}",
                load.replace(' ', ";")
            )
            .expect("CSV line");
        }
    }
    let per_cpu = points as f64 / best_cpu.max(1e-9);
    println!(
        "best: {:.0} pts/s wall, {per_cpu:.0} pts per CPU-second, {:.0} pts/s CPU-normalised \
         on {threads} threads (target 1000000 on 2 cores)",
        points as f64 / best_wall,
        per_cpu * threads as f64,
    );
}
