//! The readers' fuzz runner, on stable Rust: mutates a seed file of every reader (PLY ascii
//! and both binaries, OFF, OBJ, XYZ, PCD in its three encodings, LAS, LAZ, NIfTI plain and
//! gzipped, MetaImage inline, detached and zlib, NRRD raw, gzip, ascii and detached, PGM text
//! and binary, CSV grids, depth PNG, `.conf` scan lists) and feeds the result to the reader.
//!
//! Each case must:
//! - not panic (in any thread);
//! - finish within `--case-seconds` (the run aborts, naming the case, when one does not);
//! - never have more bytes allocated than 64 MiB plus 64 times the case's size (the
//!   allocator refuses the allocation and the run aborts, naming the case): a header that
//!   claims 10^12 vertices must not reserve memory for them;
//! - when refused, give an error that names the file;
//! - for point and mesh files, be accepted by the streaming reader (`info`) exactly when the
//!   whole-file reader (`check`) accepts it, and once accepted, be written by every writer
//!   that accepts it into a file that reads back with the same counts: no writer emits
//!   what a reader refuses.
//!
//! ```text
//! cargo run --example fuzz -- --seconds 60            # what .ci/run does
//! cargo run --release --example fuzz -- --seconds 3600 --seed 7   # a longer run
//! cargo run --example fuzz -- --replay target/fuzz/failures/ply-ascii-.../m.ply
//! ```
//!
//! Failing inputs are saved under `target/fuzz/failures/`; the case being run is always in
//! `target/fuzz/current/` (left there when the run aborts).

mod alloc;
mod mutate;
mod seeds;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use octosurf::core::PolyMesh;
use octosurf::io::{self, pcd, MeshSink, WriteOptions};

use seeds::{Case, Reader};

#[global_allocator]
static GLOBAL: alloc::Counting = alloc::Counting;

/// Bytes every case may allocate whatever its size (the readers' chunk buffers).
const ALLOCATION_FLOOR: usize = 64 << 20;
/// Bytes per byte of input a case may allocate beyond the floor.
const ALLOCATION_PER_BYTE: usize = 64;

struct Options {
    seconds: f64,
    seed: u64,
    case_seconds: f64,
    only: Option<String>,
    replay: Option<PathBuf>,
}

fn parse_options() -> Result<Options, String> {
    let mut options = Options {
        seconds: 60.0,
        seed: 1,
        case_seconds: 10.0,
        only: None,
        replay: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or(format!("{flag} needs a value"));
        let number = |text: String| text.parse::<f64>().map_err(|e| format!("{flag}: {e}"));
        match flag.as_str() {
            "--seconds" => options.seconds = number(value()?)?,
            "--case-seconds" => options.case_seconds = number(value()?)?,
            "--seed" => options.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--only" => options.only = Some(value()?),
            "--replay" => options.replay = Some(PathBuf::from(value()?)),
            other => {
                return Err(format!(
                    "unknown option {other}; expected --seconds S, --case-seconds S, --seed N, \
                     --only SEED-NAME-PREFIX, --replay FILE"
                ))
            }
        }
    }
    Ok(options)
}

/// What a case did.
enum Verdict {
    Accepted,
    Refused,
}

/// The reader for a path, by its name.
fn reader_for(path: &Path) -> Reader {
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".conf") {
        Reader::Conf
    } else if name.ends_with(".png") {
        Reader::DepthPng
    } else if name.ends_with(".pgm") || name.ends_with(".csv") {
        Reader::Grid
    } else if octosurf::volume_io::VolumeFormat::from_path(path).is_some() {
        Reader::Volume
    } else {
        Reader::Mesh
    }
}

/// Runs the reader on `path`; `Err` is a broken property (not a refused file).
fn check(reader: Reader, path: &Path, scratch: &Path) -> Result<Verdict, String> {
    let refused = |e: octosurf::Error| named(path, e).map(|()| Verdict::Refused);
    match reader {
        Reader::Mesh => check_mesh(path, scratch),
        Reader::Volume => match octosurf::volume_io::read_volume(path) {
            Ok(_) => Ok(Verdict::Accepted),
            Err(e) => refused(e),
        },
        Reader::Grid => match octosurf::grid::image2d::read_grid2(path) {
            Ok(_) => Ok(Verdict::Accepted),
            Err(e) => refused(e),
        },
        Reader::DepthPng => match octosurf::tsdf::read_depth_png(path, 1000.0) {
            Ok(_) => Ok(Verdict::Accepted),
            Err(e) => refused(e),
        },
        Reader::Conf => {
            let set = match octosurf::normals::read_conf(path) {
                Ok(set) => set,
                Err(e) => return refused(e),
            };
            for scan in &set.scans {
                if let Err(e) = octosurf::normals::read_positions(&scan.file) {
                    return named(&scan.file, e).map(|()| Verdict::Refused);
                }
            }
            Ok(Verdict::Accepted)
        }
    }
}

/// An error must name the file it is about: the one opened or one in its folder (a data
/// file a header names, a scan a `.conf` lists).
fn named(path: &Path, error: octosurf::Error) -> Result<(), String> {
    let text = error.to_string();
    let folder = path
        .parent()
        .unwrap_or(Path::new("."))
        .display()
        .to_string();
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    match name {
        Some(name) if !text.contains(&name) && !text.contains(&folder) => {
            Err(format!("the error does not name the file {name}: {text}"))
        }
        _ => Ok(()),
    }
}

/// Streams a point or mesh file as `info` does (vertices, then faces), counting.
fn stream(path: &Path) -> octosurf::Result<(u64, u64)> {
    let mut source = io::open_mesh(path)?;
    let (_, vertices) = io::scan_bounds(source.as_mut())?;
    let mut faces = octosurf::core::FaceList::new();
    let mut total = 0;
    while source.read_faces(&mut faces, io::DEFAULT_CHUNK)? > 0 {
        total += faces.len() as u64;
    }
    Ok((vertices, total))
}

fn check_mesh(path: &Path, scratch: &Path) -> Result<Verdict, String> {
    let streamed = stream(path);
    let whole = io::read_mesh(path);
    match (streamed, whole) {
        (Ok(counts), Ok(mesh)) => {
            let whole_counts = (mesh.vertex_count() as u64, mesh.face_count() as u64);
            if counts != whole_counts {
                return Err(format!(
                    "streaming read {counts:?} (vertices, faces), whole read {whole_counts:?}"
                ));
            }
            round_trip(&mesh, scratch)?;
            Ok(Verdict::Accepted)
        }
        (Err(e), Err(_)) => named(path, e).map(|()| Verdict::Refused),
        (Ok(_), Err(e)) => Err(format!("streamed (info) but refused whole (check): {e}")),
        (Err(e), Ok(_)) => Err(format!(
            "read whole (check) but refused streamed (info): {e}"
        )),
    }
}

/// How a round trip writes its file.
#[derive(Clone, Copy)]
enum Writer {
    Any { ascii: bool },
    Pcd(pcd::PcdEncoding),
}

const ROUND_TRIPS: &[(&str, Writer)] = &[
    ("rt.ply", Writer::Any { ascii: true }),
    ("rt.ply", Writer::Any { ascii: false }),
    ("rt.off", Writer::Any { ascii: true }),
    ("rt.obj", Writer::Any { ascii: true }),
    ("rt.xyz", Writer::Any { ascii: true }),
    ("rt.pcd", Writer::Pcd(pcd::PcdEncoding::Ascii)),
    ("rt.pcd", Writer::Pcd(pcd::PcdEncoding::Binary)),
    ("rt.pcd", Writer::Pcd(pcd::PcdEncoding::BinaryCompressed)),
    ("rt.las", Writer::Any { ascii: false }),
    ("rt.laz", Writer::Any { ascii: false }),
];

fn write_with(path: &Path, mesh: &PolyMesh, writer: Writer) -> octosurf::Result<()> {
    match writer {
        Writer::Any { ascii } => io::write_mesh(path, mesh, &WriteOptions { ascii }),
        Writer::Pcd(encoding) => {
            let mut sink = Box::new(pcd::PcdWriter::with_encoding(path, &mesh.schema, encoding)?);
            sink.write_vertices(&mesh.vertices)?;
            sink.finish()
        }
    }
}

/// Every writer that accepts `mesh` must make a file its reader accepts, with the counts.
fn round_trip(mesh: &PolyMesh, scratch: &Path) -> Result<(), String> {
    for &(name, writer) in ROUND_TRIPS {
        let path = scratch.join(name);
        if write_with(&path, mesh, writer).is_err() {
            continue;
        }
        let back =
            io::read_mesh(&path).map_err(|e| format!("wrote {name}, which reads as: {e}"))?;
        let has_faces = io::Format::from_path(&path).is_ok_and(io::Format::has_faces);
        let faces_expected = if has_faces { mesh.face_count() } else { 0 };
        if back.vertex_count() != mesh.vertex_count() || back.face_count() != faces_expected {
            return Err(format!(
                "{name}: wrote {} vertices and {faces_expected} faces, read back {} and {}",
                mesh.vertex_count(),
                back.vertex_count(),
                back.face_count()
            ));
        }
        let _ = std::fs::remove_file(&path);
    }
    Ok(())
}

/// The panic messages of the case being run (from any thread).
static PANICS: Mutex<Vec<String>> = Mutex::new(Vec::new());
/// The most bytes any case had allocated at once (beyond what was in use before it).
static LARGEST_CASE: AtomicU64 = AtomicU64::new(0);

/// Collects panic messages; `--replay` also prints them as usual (with `RUST_BACKTRACE=1`,
/// where they came from).
fn install_panic_hook(backtraces: bool) {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = format!("{info}");
        if backtraces {
            default(info);
        }
        if let Ok(mut panics) = PANICS.lock() {
            panics.push(message);
        }
    }));
}

/// Aborts the process when a case runs longer than the bound.
struct Watchdog {
    started_ms: Arc<AtomicU64>,
    label: Arc<Mutex<String>>,
    epoch: Instant,
}

impl Watchdog {
    fn start(bound: Duration, current: PathBuf) -> Watchdog {
        let started_ms = Arc::new(AtomicU64::new(0));
        let label = Arc::new(Mutex::new(String::new()));
        let epoch = Instant::now();
        let (s, l) = (started_ms.clone(), label.clone());
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(100));
            let started = s.load(Ordering::Relaxed);
            let now = epoch.elapsed().as_millis() as u64;
            if started > 0 && now.saturating_sub(started) > bound.as_millis() as u64 {
                let label = l.lock().map(|l| l.clone()).unwrap_or_default();
                eprintln!(
                    "fuzz: FAILED: case {label} ran for more than {:.1} s; the input is in {}",
                    bound.as_secs_f64(),
                    current.display()
                );
                std::process::abort();
            }
        });
        Watchdog {
            started_ms,
            label,
            epoch,
        }
    }

    fn begin(&self, label: &str) {
        if let Ok(mut l) = self.label.lock() {
            label.clone_into(&mut l);
        }
        let now = self.epoch.elapsed().as_millis() as u64;
        self.started_ms.store(now.max(1), Ordering::Relaxed);
    }

    fn end(&self) {
        self.started_ms.store(0, Ordering::Relaxed);
    }
}

/// Writes `case`'s files into `dir` (emptied first).
fn place(case: &Case, dir: &Path) -> std::io::Result<()> {
    if dir.exists() {
        std::fs::remove_dir_all(dir)?;
    }
    std::fs::create_dir_all(dir.join("scratch"))?;
    for (name, bytes) in &case.files {
        std::fs::write(dir.join(name), bytes)?;
    }
    Ok(())
}

/// Runs one placed case under the allocation bound; `Err` names the broken property.
fn run_placed(reader: Reader, main: &Path, dir: &Path, size: usize) -> Result<Verdict, String> {
    PANICS.lock().map(|mut p| p.clear()).ok();
    let base = alloc::in_use();
    let limit = base + ALLOCATION_FLOOR + ALLOCATION_PER_BYTE * size;
    alloc::reset_peak();
    alloc::set_limit(limit);
    let scratch = dir.join("scratch");
    let outcome = std::panic::catch_unwind(|| check(reader, main, &scratch));
    alloc::set_limit(usize::MAX);
    LARGEST_CASE.fetch_max(alloc::peak().saturating_sub(base) as u64, Ordering::Relaxed);
    let panics = PANICS.lock().map(|p| p.clone()).unwrap_or_default();
    if let Some(first) = panics.first() {
        return Err(format!("panicked: {first}"));
    }
    match outcome {
        Ok(result) => result,
        Err(_) => Err("panicked".into()),
    }
}

fn case_size(case: &Case) -> usize {
    case.files.iter().map(|(_, b)| b.len()).sum()
}

/// Saves a failing case under `failures/NAME-SEED-N/` and says where.
fn save_failure(case: &Case, failures: &Path, seed: u64, n: u64, why: &str) -> PathBuf {
    let dir = failures.join(format!("{}-{seed}-{n}", case.name));
    let _ = std::fs::create_dir_all(&dir);
    for (name, bytes) in &case.files {
        let _ = std::fs::write(dir.join(name), bytes);
    }
    let _ = std::fs::write(dir.join("WHY.txt"), why);
    dir
}

fn replay(path: &Path) -> ExitCode {
    let dir = path.parent().unwrap_or(Path::new("."));
    let scratch = dir.join("scratch");
    let _ = std::fs::create_dir_all(&scratch);
    let size = std::fs::metadata(path).map_or(0, |m| m.len() as usize);
    match run_placed(reader_for(path), path, dir, size) {
        Ok(Verdict::Accepted) => {
            println!("{}: accepted, every property holds", path.display());
            ExitCode::SUCCESS
        }
        Ok(Verdict::Refused) => {
            println!("{}: refused with an error naming it", path.display());
            ExitCode::SUCCESS
        }
        Err(why) => {
            println!("{}: FAILED: {why}", path.display());
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let options = match parse_options() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("fuzz: {e}");
            return ExitCode::from(2);
        }
    };
    install_panic_hook(options.replay.is_some());
    if let Some(path) = &options.replay {
        return replay(path);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz");
    let current = root.join("current");
    let failures = root.join("failures");
    let seed_dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => {
            eprintln!("fuzz: no scratch folder: {e}");
            return ExitCode::FAILURE;
        }
    };
    let seeds: Vec<Case> = seeds::all(seed_dir.path())
        .into_iter()
        .filter(|c| {
            options
                .only
                .as_ref()
                .map_or(true, |o| c.name.starts_with(o.as_str()))
        })
        .collect();
    if seeds.is_empty() {
        eprintln!("fuzz: no seed matches --only");
        return ExitCode::from(2);
    }
    let watchdog = Watchdog::start(
        Duration::from_secs_f64(options.case_seconds),
        current.clone(),
    );
    let mut failed = 0u64;
    for seed in &seeds {
        let ok = place(seed, &current).is_ok()
            && matches!(
                run_placed(
                    seed.reader,
                    &current.join(seed.main_file()),
                    &current,
                    case_size(seed)
                ),
                Ok(Verdict::Accepted)
            );
        if !ok {
            eprintln!("fuzz: the seed {} does not read", seed.name);
            failed += 1;
        }
    }
    let mut rng = mutate::Rng::new(options.seed);
    let deadline = Instant::now() + Duration::from_secs_f64(options.seconds);
    let mut stats = vec![(0u64, 0u64); seeds.len()];
    let mut n = 0u64;
    while Instant::now() < deadline {
        n += 1;
        let k = rng.below(seeds.len());
        let mut case = seeds[k].clone();
        let which = if case.files.len() > 1 && rng.chance(6) {
            1 + rng.below(case.files.len() - 1)
        } else {
            0
        };
        let text = which == 0 && case.text;
        mutate::mutate(&mut rng, &mut case.files[which].1, text);
        if let Err(e) = place(&case, &current) {
            eprintln!("fuzz: cannot write {}: {e}", current.display());
            return ExitCode::FAILURE;
        }
        watchdog.begin(&format!("{} #{n} (seed {})", case.name, options.seed));
        let verdict = run_placed(
            case.reader,
            &current.join(case.main_file()),
            &current,
            case_size(&case),
        );
        watchdog.end();
        match verdict {
            Ok(Verdict::Accepted) => stats[k].0 += 1,
            Ok(Verdict::Refused) => stats[k].1 += 1,
            Err(why) => {
                failed += 1;
                let saved = save_failure(&case, &failures, options.seed, n, &why);
                eprintln!(
                    "fuzz: FAILED: {} #{n}: {why}\n  saved in {}",
                    case.name,
                    saved.display()
                );
            }
        }
    }
    for (seed, (accepted, refused)) in seeds.iter().zip(&stats) {
        println!("{:16} {accepted:7} accepted {refused:7} refused", seed.name);
    }
    println!(
        "fuzz: {n} cases in {:.0} s (seed {}), {failed} failed, at most {:.1} MiB allocated by a case",
        options.seconds,
        options.seed,
        LARGEST_CASE.load(Ordering::Relaxed) as f64 / f64::from(1 << 20)
    );
    if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
