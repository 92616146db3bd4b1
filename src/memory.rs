//! Memory budgets and measurement: parsing sizes like `512M` or `4G`, the default budget
//! (512 MiB, less on a small machine or in a small cgroup), and the process's peak memory (a
//! background thread sampling `RssAnon` from `/proc/self/status`, plus `VmHWM` at the end).
//!
//! It only measures and parses; the stages size their buffers from the budget themselves.
//! It also reads one property of the machine that decides how memory maps behave under a
//! cap: the read-ahead of the device holding a job ([`readahead_bytes`]).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Parses a size: a number with an optional binary suffix `K`, `M`, `G`, `T` (case-insensitive,
/// an optional trailing `B` or `iB`), e.g. `512M`, `4G`, `1.5GiB`, `65536`.
///
/// # Errors
/// `Error::InvalidArgument` for anything else, or a size of zero.
pub fn parse_size(text: &str) -> Result<u64> {
    let bad = || Error::InvalidArgument(format!("memory size {text:?}: expected e.g. 512M or 4G"));
    let t = text.trim();
    let upper = t.to_ascii_uppercase();
    let stripped = upper
        .strip_suffix("IB")
        .or_else(|| upper.strip_suffix('B'))
        .unwrap_or(&upper);
    let (number, unit) = match stripped.chars().last() {
        Some(c @ ('K' | 'M' | 'G' | 'T')) => (&stripped[..stripped.len() - 1], c),
        _ => (stripped, ' '),
    };
    let shift = match unit {
        'K' => 10,
        'M' => 20,
        'G' => 30,
        'T' => 40,
        _ => 0,
    };
    let value: f64 = number.trim().parse().map_err(|_| bad())?;
    if value <= 0.0 {
        return Err(Error::InvalidArgument(format!(
            "memory size {text:?}: must be above 0, e.g. 512M or 4G"
        )));
    }
    if !value.is_finite() {
        return Err(bad());
    }
    let bytes = value * (1u64 << shift) as f64;
    if bytes < 1.0 || bytes > u64::MAX as f64 {
        return Err(bad());
    }
    Ok(bytes as u64)
}

/// Formats a byte count with a binary suffix (`16.0M`).
pub fn format_size(bytes: u64) -> String {
    let units = ["", "K", "M", "G", "T"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes}")
    } else {
        format!("{value:.1}{}", units[unit])
    }
}

/// The budget of a run that names none: 512 MiB. The stages stream out of core, so a larger
/// budget buys little time (the 1M-point torus at depth 10: 187 s at 512 MiB against 151 s
/// at 6 GiB, 444 MiB peak resident set against 1,017 MiB; PoissonRecon 692 s and 1,282 MiB in
/// the same run); `--memory` gives more.
pub const DEFAULT_BUDGET: u64 = 512 << 20;

/// [`DEFAULT_BUDGET`], and at most a quarter of `MemTotal` from `/proc/meminfo` and half of
/// the memory limit of the process's cgroup when it has one (a Slurm job's `--mem`, a
/// container's limit), so that a run inside a smaller allocation than the machine is not
/// killed for a budget the machine could hold.
pub fn default_budget() -> u64 {
    let machine = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| kib_field(&text, "MemTotal:"))
        .map_or(DEFAULT_BUDGET, |kib| kib * 1024 / 4);
    let budget = DEFAULT_BUDGET.min(machine);
    match cgroup_limit() {
        Some(limit) => budget.min(limit / 2),
        None => budget,
    }
}

/// The memory limit of the process's cgroup (v2 `memory.max`, v1 `memory.limit_in_bytes`),
/// when there is one below 2^60 bytes.
pub fn cgroup_limit() -> Option<u64> {
    let membership = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    membership.lines().find_map(|line| {
        let mut fields = line.splitn(3, ':');
        let (_, controllers, path) = (fields.next()?, fields.next()?, fields.next()?);
        let path = path.trim_start_matches('/');
        let file = if controllers.is_empty() {
            format!("/sys/fs/cgroup/{path}/memory.max")
        } else if controllers.split(',').any(|c| c == "memory") {
            format!("/sys/fs/cgroup/memory/{path}/memory.limit_in_bytes")
        } else {
            return None;
        };
        parse_limit(&std::fs::read_to_string(file).ok()?)
    })
}

/// A cgroup limit file's value: bytes, or `max` (no limit, as are values of 2^60 and above,
/// which v1 writes for none).
fn parse_limit(text: &str) -> Option<u64> {
    text.trim().parse::<u64>().ok().filter(|&v| v < 1 << 60)
}

/// A `kB` field of a `/proc` status-like text, in KiB.
fn kib_field(text: &str, name: &str) -> Option<u64> {
    text.lines()
        .find_map(|line| line.strip_prefix(name))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

/// The current process's memory figures, in bytes (0 where `/proc` is unavailable).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MemoryStatus {
    /// Resident anonymous memory now (heap, stacks): what the budget bounds.
    pub rss_anon: u64,
    /// Resident set now: anonymous plus the file-backed pages of memory maps the process
    /// has touched and the kernel has not taken back (what `top` and `time -f %M` count).
    #[serde(default)]
    pub vm_rss: u64,
    /// Peak resident set (anonymous + file-backed + shared) since start.
    pub vm_hwm: u64,
}

/// Reads `/proc/self/status`.
pub fn status() -> MemoryStatus {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    MemoryStatus {
        rss_anon: kib_field(&text, "RssAnon:").unwrap_or(0) * 1024,
        vm_rss: kib_field(&text, "VmRSS:").unwrap_or(0) * 1024,
        vm_hwm: kib_field(&text, "VmHWM:").unwrap_or(0) * 1024,
    }
}

/// Bytes the process has caused to be read from and written to storage (`/proc/self/io`'s
/// `read_bytes` and `write_bytes`: page faults of memory maps included, page-cache hits not),
/// since it started; zero where `/proc` is unavailable.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IoCounters {
    /// Bytes fetched from storage.
    pub read_bytes: u64,
    /// Bytes sent to storage (written back dirty pages included).
    pub write_bytes: u64,
}

impl IoCounters {
    /// The counters now.
    pub fn now() -> IoCounters {
        let text = std::fs::read_to_string("/proc/self/io").unwrap_or_default();
        let field = |name: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(name))
                .and_then(|rest| rest.trim().parse().ok())
                .unwrap_or(0)
        };
        IoCounters {
            read_bytes: field("read_bytes:"),
            write_bytes: field("write_bytes:"),
        }
    }

    /// What happened since `earlier`.
    pub fn since(self, earlier: IoCounters) -> IoCounters {
        IoCounters {
            read_bytes: self.read_bytes.saturating_sub(earlier.read_bytes),
            write_bytes: self.write_bytes.saturating_sub(earlier.write_bytes),
        }
    }
}

/// CPU seconds (user + system) the process has used, from `/proc/self/stat` (0 when
/// unavailable; assumes the usual 100 clock ticks per second).
pub fn cpu_seconds() -> f64 {
    let text = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let Some(after) = text.rfind(')').map(|i| &text[i + 1..]) else {
        return 0.0;
    };
    // Fields after the command name start at field 3 (state); utime and stime are 14 and 15.
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<u64>().ok())
            .unwrap_or(0)
    };
    (ticks(11) + ticks(12)) as f64 / 100.0
}

/// Samples `RssAnon` and `VmRSS` every few milliseconds in a background thread and keeps
/// their maxima.
pub struct PeakSampler {
    peak: Arc<AtomicU64>,
    resident: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The peaks a [`PeakSampler`] saw, in bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Peaks {
    /// Peak resident anonymous memory (`RssAnon`).
    pub anonymous: u64,
    /// Peak resident set (`VmRSS`: anonymous plus the touched pages of file maps).
    pub resident: u64,
}

impl PeakSampler {
    /// Starts sampling every `period`.
    pub fn start(period: Duration) -> PeakSampler {
        let now = status();
        let peak = Arc::new(AtomicU64::new(now.rss_anon));
        let resident = Arc::new(AtomicU64::new(now.vm_rss));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (peak, resident, stop) =
                (Arc::clone(&peak), Arc::clone(&resident), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("memory-sampler".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        let now = status();
                        peak.fetch_max(now.rss_anon, Ordering::Relaxed);
                        resident.fetch_max(now.vm_rss, Ordering::Relaxed);
                        std::thread::sleep(period);
                    }
                })
                .ok()
        };
        PeakSampler {
            peak,
            resident,
            stop,
            thread,
        }
    }

    /// The largest `RssAnon` seen so far.
    pub fn peak(&self) -> u64 {
        self.peak.load(Ordering::Relaxed).max(status().rss_anon)
    }

    /// Stops sampling; returns the peak `RssAnon` seen.
    pub fn finish(self) -> u64 {
        self.finish_peaks().anonymous
    }

    /// Stops sampling; returns both peaks.
    pub fn finish_peaks(mut self) -> Peaks {
        self.stop_thread();
        let now = status();
        Peaks {
            anonymous: self.peak.load(Ordering::Relaxed).max(now.rss_anon),
            resident: self.resident.load(Ordering::Relaxed).max(now.vm_rss),
        }
    }

    fn stop_thread(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PeakSampler {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

/// Read-ahead above which a capped run is warned (`readahead_warning`): Linux's default is
/// 128 KiB; a page fault in a memory map of a file reads this much around the page.
pub const READAHEAD_WARN_BYTES: u64 = 1 << 20;

/// The read-ahead of the device (or network filesystem) holding `path`, in bytes: what
/// the kernel reads around every page fault of a memory map of a file there that misses
/// the page cache (`/sys/class/bdi/MAJ:MIN/read_ahead_kb`, else the block device's
/// `queue/read_ahead_kb`, its own or its disk's for a partition). `None` when it cannot be
/// read (no such path, no sysfs).
///
/// Under a memory cap this decides how the stages' maps behave: at 8 MiB (set on some
/// disks, RAID and cluster filesystems) each miss of a pass that looks nodes up here and
/// there reads 8 MiB, evicting what the pass needs next; on the 1M torus at depth 10
/// under a 160 MiB cap the solve took 133 s and read 97 GB at 8 MiB, 41 s and 9 GB at
/// 128 KiB (`benches/results/2026-12-25-readahead.md`).
pub fn readahead_bytes(path: &std::path::Path) -> Option<u64> {
    use std::os::unix::fs::MetadataExt;
    let dev = std::fs::metadata(path).ok()?.dev();
    readahead_candidates(libc::major(dev), libc::minor(dev))
        .iter()
        .find_map(|file| std::fs::read_to_string(file).ok())
        .and_then(|text| parse_readahead_kb(&text))
}

/// Where a device's read-ahead is written down, most specific first: the backing device
/// info named by the filesystem's device (a whole disk, or a network or FUSE filesystem),
/// the block device's queue, and a partition's disk's queue.
fn readahead_candidates(major: u32, minor: u32) -> [std::path::PathBuf; 3] {
    let id = format!("{major}:{minor}");
    [
        format!("/sys/class/bdi/{id}/read_ahead_kb").into(),
        format!("/sys/dev/block/{id}/queue/read_ahead_kb").into(),
        format!("/sys/dev/block/{id}/../queue/read_ahead_kb").into(),
    ]
}

/// A `read_ahead_kb` file's value, in bytes.
fn parse_readahead_kb(text: &str) -> Option<u64> {
    text.trim().parse::<u64>().ok().map(|kib| kib * 1024)
}

/// Memory-mapped files read together by one pass, as many as a budget must hold a
/// read-ahead window of each for: above that, a map's read-around evicts the others'.
const READAHEAD_STREAMS: u64 = 16;

/// Whether a stage with `budget` bytes should tell the kernel that its memory maps of files
/// on a device reading ahead `readahead` bytes are read in no order (`MADV_RANDOM`: a
/// miss reads its page alone): when the read-ahead windows of the streams a pass reads
/// together would not fit in the budget. Else the kernel's read-ahead serves the
/// passes that read the maps in order far better than page-sized reads.
///
/// Measured on this project's machine (`benches/results/2026-12-25-readahead.md`): with 8
/// MiB of read-ahead the 32M torus's solve under a 160 MiB cap (`--memory 96M`) did not
/// finish in 10 minutes with the default advice and took 203 s with `MADV_RANDOM`; the
/// 1M torus's extraction took 76 s against 27 s under the same cap and budget, and 17 s
/// against 22 s under a 325 MiB cap with `--memory 162M`, where the default advice wins.
pub fn maps_read_at_random(readahead: Option<u64>, budget: u64) -> bool {
    readahead.is_some_and(|bytes| bytes.saturating_mul(READAHEAD_STREAMS) > budget)
}

/// [`maps_read_at_random`] for files under `path` (its device's [`readahead_bytes`]).
pub fn maps_under_read_at_random(path: &std::path::Path, budget: u64) -> bool {
    maps_read_at_random(readahead_bytes(path), budget)
}

/// The warning for a run under a cgroup memory limit (`cap`) whose job folder's device
/// reads ahead `readahead` bytes, when that is more than [`READAHEAD_WARN_BYTES`]: the
/// stages' memory maps would read that much around every miss. `None` otherwise.
pub fn readahead_warning(readahead: u64, cap: u64) -> Option<String> {
    (readahead > READAHEAD_WARN_BYTES).then(|| {
        format!(
            "the job folder's device reads ahead {} around every page the stages' memory \
             maps miss; under this process's memory limit of {} the solve and the \
             extraction then read their files many times over and run several times \
             slower. Linux's default of 128 KiB avoids that (the device's read_ahead_kb \
             under /sys/class/bdi, or `blockdev --setra`)",
            format_size(readahead),
            format_size(cap)
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readahead_is_read_from_sysfs_in_bytes_and_warned_of_above_a_mebibyte() {
        assert_eq!(parse_readahead_kb("8192\n"), Some(8 << 20));
        assert_eq!(parse_readahead_kb("garbage"), None);
        assert!(readahead_candidates(8, 1)[0].ends_with("8:1/read_ahead_kb"));
        assert_eq!(readahead_bytes(std::path::Path::new("/no/such/path")), None);
        let warned = readahead_warning(8 << 20, 160 << 20).expect("8 MiB is warned of");
        assert!(
            warned.contains("8.0M") && warned.contains("160.0M"),
            "{warned}"
        );
        assert_eq!(readahead_warning(128 << 10, 160 << 20), None);
        // 16 windows of 8 MiB fit in 162 MiB, not in 96 MiB; 128 KiB ones fit in both.
        assert!(!maps_read_at_random(Some(8 << 20), 162 << 20));
        assert!(maps_read_at_random(Some(8 << 20), 96 << 20));
        assert!(!maps_read_at_random(Some(128 << 10), 96 << 20));
        assert!(!maps_read_at_random(None, 1 << 20));
    }

    #[test]
    fn cgroup_limit_files_parse_bytes_and_no_limit() {
        assert_eq!(parse_limit("335544320\n"), Some(335544320));
        assert_eq!(parse_limit("max\n"), None);
        assert_eq!(parse_limit("9223372036854771712\n"), None);
        assert!(default_budget() > 0 && default_budget() <= DEFAULT_BUDGET);
        if let Some(limit) = cgroup_limit() {
            assert!(default_budget() <= limit / 2);
        }
    }

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_size("512M").expect("512M"), 512 << 20);
        assert_eq!(parse_size("4g").expect("4g"), 4 << 30);
        assert_eq!(parse_size("1.5GiB").expect("1.5GiB"), 3 << 29);
        assert_eq!(parse_size("64KB").expect("64KB"), 64 << 10);
        assert_eq!(parse_size("65536").expect("bytes"), 65536);
        for bad in ["", "M", "-1G", "0", "12Q", "nanM"] {
            assert!(parse_size(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn status_and_default_budget_read_proc() {
        let s = status();
        assert!(s.vm_hwm > 0 && s.rss_anon > 0, "{s:?}");
        assert!(default_budget() >= 1 << 20);
        let sampler = PeakSampler::start(Duration::from_millis(1));
        let block = vec![1u8; 8 << 20];
        // Wait for a sample (up to 5 s: a loaded machine may not run the sampler at once).
        let start = std::time::Instant::now();
        while sampler.peak() < 8 << 20 && start.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let peak = sampler.finish();
        assert!(peak >= 8 << 20, "peak {peak} below a live 8 MiB block");
        drop(block);
        assert_eq!(format_size(16 << 20), "16.0M");
    }
}
