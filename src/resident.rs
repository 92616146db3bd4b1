//! The resident-set bound: what keeps the memory a user sees (`/usr/bin/time -f %M`, `top`'s
//! RES: anonymous memory *plus* the touched pages of memory-mapped files) within `--memory`,
//! not only the anonymous part.
//!
//! The stages keep their large arrays in files they map (the octree store's columns, the
//! solver's scratch arrays, the ingest's runs). A page of such a map that a pass touched
//! stays in the process's resident set until the kernel needs the memory, so without
//! pressure a solve's resident set grows to every array it ever touched. This module holds
//! a registry of those file-backed maps and, once a bound is set ([`bound`]), a watcher
//! thread that reads the resident set every few milliseconds and, when it is above the
//! bound, releases the registered maps' pages (`madvise(MADV_DONTNEED)`). For a shared file
//! mapping that only drops the page-table entries: the data stays in the page cache (dirty
//! pages are written back as usual) and the next touch is a minor fault, not a read from
//! disk unless the kernel has reclaimed the page meanwhile. Anonymous memory is never
//! released here (its contents would be lost): the budget bounds it where it is allocated.
//!
//! Only maps whose pages can be dropped without changing what they read are registered:
//! shared file mappings (read-only, or writable and `MAP_SHARED`). Private copy-on-write maps
//! are not. A map is unregistered before it is unmapped (the registry's lock is held while
//! releasing), so the watcher never touches memory that is no longer that map.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::Duration;

/// How often the watcher reads the resident set.
const PERIOD: Duration = Duration::from_millis(10);

/// File-backed resident bytes below which the watcher does not release (the program's own
/// text and libraries are file-backed too, and cannot be released).
const MIN_RELEASE: u64 = 32 << 20;

/// File-backed resident bytes above which the watcher releases whatever the bound: without
/// memory pressure the kernel leaves every touched page of a map in the resident set, so a
/// solve would show every array it ever touched. Above this the pages are released; a later
/// touch is a minor fault from the page cache (no I/O unless the kernel reclaimed the page),
/// which costs a few per cent of the solve's time (1M torus, depth 10).
pub const FILE_PAGES_KEPT: u64 = 256 << 20;

/// The registered maps: (id, address, length).
#[derive(Default)]
struct Registry {
    next: u64,
    maps: Vec<(u64, usize, usize)>,
}

fn registry() -> MutexGuard<'static, Registry> {
    static REGISTRY: OnceLock<Mutex<Registry>> = OnceLock::new();
    // Every update is one step, so a panic elsewhere cannot leave the list inconsistent.
    REGISTRY
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// The bound in bytes (`u64::MAX`: none), the number of releases and the bytes they freed.
static BOUND: AtomicU64 = AtomicU64::new(u64::MAX);
static RELEASES: AtomicU64 = AtomicU64::new(0);
static RELEASED_BYTES: AtomicU64 = AtomicU64::new(0);

/// A registered map; dropping it unregisters the map (drop it before unmapping).
#[derive(Debug)]
pub(crate) struct Registration(u64);

impl Drop for Registration {
    fn drop(&mut self) {
        registry().maps.retain(|m| m.0 != self.0);
    }
}

/// Registers the shared file mapping `bytes` (see the module docs for which maps qualify).
/// Empty slices are not registered.
pub(crate) fn register(bytes: &[u8]) -> Option<Registration> {
    if bytes.is_empty() {
        return None;
    }
    let mut r = registry();
    r.next += 1;
    let id = r.next;
    r.maps.push((id, bytes.as_ptr() as usize, bytes.len()));
    Some(Registration(id))
}

/// Keeps the process's resident set within `bytes` from now on, by releasing the pages of
/// the registered maps whenever it grows above it, or whenever their file-backed part grows
/// above [`FILE_PAGES_KEPT`] (the smallest bound asked for wins, with [`bounded`]'s too; the
/// watcher thread starts at the first call).
pub fn bound(bytes: u64) {
    BOUND.fetch_min(bytes.max(1), Ordering::Relaxed);
    start_watcher();
}

/// The budgets of the [`Bounded`] scopes alive now: (scope id, bytes).
fn scopes() -> MutexGuard<'static, Vec<(u64, u64)>> {
    static SCOPES: OnceLock<Mutex<Vec<(u64, u64)>>> = OnceLock::new();
    // Every update is one push or one removal: a panic elsewhere leaves the list whole.
    SCOPES
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// The smallest budget of the live [`Bounded`] scopes (`u64::MAX`: none), kept beside the
/// list so that the watcher reads it without a lock.
static SCOPED: AtomicU64 = AtomicU64::new(u64::MAX);

/// While alive, the resident set is kept within a budget as [`bound`] keeps it; when it
/// drops the bound is what it was before (the smallest of [`bound`]'s and of the other
/// live scopes'). A [`crate::Job`]'s stages run in one, with the job's memory budget, so
/// a library caller's `with_memory` bounds what `top` shows as the command line's
/// `--memory` does.
#[derive(Debug)]
pub struct Bounded(u64);

/// Bounds the resident set to `bytes` until the returned guard drops.
pub fn bounded(bytes: u64) -> Bounded {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let id = NEXT.fetch_add(1, Ordering::Relaxed);
    let mut live = scopes();
    live.push((id, bytes.max(1)));
    SCOPED.fetch_min(bytes.max(1), Ordering::Relaxed);
    drop(live);
    start_watcher();
    Bounded(id)
}

impl Drop for Bounded {
    fn drop(&mut self) {
        let mut live = scopes();
        live.retain(|&(id, _)| id != self.0);
        let smallest = live.iter().map(|&(_, b)| b).min().unwrap_or(u64::MAX);
        SCOPED.store(smallest, Ordering::Relaxed);
    }
}

/// The bound the watcher keeps: the smallest of [`bound`]'s and the live scopes'.
fn limit() -> u64 {
    BOUND
        .load(Ordering::Relaxed)
        .min(SCOPED.load(Ordering::Relaxed))
}

/// Starts the watcher thread once.
fn start_watcher() {
    static WATCHER: OnceLock<()> = OnceLock::new();
    WATCHER.get_or_init(|| {
        let _ = std::thread::Builder::new()
            .name("resident-bound".into())
            .spawn(|| loop {
                let limit = limit();
                let now = crate::memory::status();
                // Only the file-backed part can be released: when the anonymous memory alone
                // is over the bound, releasing would only make the maps fault again.
                let file = now.vm_rss.saturating_sub(now.rss_anon);
                if (now.vm_rss > limit && file > MIN_RELEASE) || file > FILE_PAGES_KEPT {
                    release_all();
                }
                std::thread::sleep(PERIOD);
            });
    });
}

/// The bound in force, if any (the smallest of [`bound`]'s and the live scopes').
pub fn current_bound() -> Option<u64> {
    let b = limit();
    (b != u64::MAX).then_some(b)
}

/// What the bound did: how many times it released the maps' pages and how many bytes of
/// resident set that freed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Releases {
    /// Times the registered maps' pages were released.
    pub releases: u64,
    /// Resident bytes freed by them.
    pub bytes: u64,
}

/// The releases so far in this process.
pub fn releases() -> Releases {
    Releases {
        releases: RELEASES.load(Ordering::Relaxed),
        bytes: RELEASED_BYTES.load(Ordering::Relaxed),
    }
}

/// Releases the pages of every registered map now.
pub fn release_all() {
    let before = crate::memory::status().vm_rss;
    {
        let r = registry();
        for &(_, address, len) in &r.maps {
            // SAFETY: `address..address + len` is a live shared file mapping: it was
            // registered by its owner, who unregisters it (taking this lock, held here)
            // before unmapping it. MADV_DONTNEED on a shared file mapping drops page-table
            // entries only; the contents stay in the page cache and the file (dirty pages
            // are marked dirty and written back), so every later read sees the same bytes.
            // The call is a hint as far as this process's results go: an error is ignored.
            unsafe {
                libc::madvise(address as *mut libc::c_void, len, libc::MADV_DONTNEED);
            }
        }
    }
    RELEASES.fetch_add(1, Ordering::Relaxed);
    RELEASED_BYTES.fetch_add(
        before.saturating_sub(crate::memory::status().vm_rss),
        Ordering::Relaxed,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scope bounds the resident set while it lives, the smallest live budget winning,
    /// and its budget is gone when it drops (budgets of odd sizes no other test uses).
    #[test]
    fn a_scope_bounds_while_it_lives_and_the_smallest_wins() {
        let outer = bounded(12_345_679);
        assert!(current_bound().is_some_and(|b| b <= 12_345_679));
        {
            let _inner = bounded(12_345);
            assert_eq!(current_bound(), Some(12_345));
        }
        assert_ne!(current_bound(), Some(12_345));
        assert!(current_bound().is_some_and(|b| b <= 12_345_679));
        drop(outer);
        assert_ne!(current_bound(), Some(12_345_679));
    }

    /// The resident bytes of the mapping that starts at `address` (`/proc/self/smaps`), so
    /// that other threads' memory does not enter the measure.
    fn map_resident(address: usize) -> u64 {
        let smaps = std::fs::read_to_string("/proc/self/smaps").expect("smaps");
        let mut lines = smaps.lines();
        while let Some(line) = lines.next() {
            let start = line.split('-').next().unwrap_or("");
            if usize::from_str_radix(start, 16).ok() != Some(address) {
                continue;
            }
            for field in lines.by_ref() {
                if let Some(kib) = field.strip_prefix("Rss:") {
                    let kib: u64 = kib
                        .trim()
                        .trim_end_matches("kB")
                        .trim()
                        .parse()
                        .expect("kB");
                    return kib * 1024;
                }
            }
        }
        panic!("no mapping at {address:#x}");
    }

    /// Releasing a shared file mapping's pages frees them from the resident set and changes
    /// none of its bytes, including ones written through the map and not yet written back.
    #[test]
    fn releasing_a_shared_file_map_keeps_its_bytes_and_frees_its_pages() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("array");
        let len = 16 << 20;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .expect("file");
        file.set_len(len as u64).expect("size");
        // SAFETY: a file of our own, mapped only here.
        let mut map = unsafe { memmap2::MmapMut::map_mut(&file) }.expect("map");
        for (i, b) in map.iter_mut().enumerate() {
            *b = (i % 251) as u8;
        }
        let address = map.as_ptr() as usize;
        let registration = register(&map);
        release_all();
        assert_eq!(map_resident(address), 0);
        assert!(map.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
        drop(registration);
        drop(map);
        let read = std::fs::read(&path).expect("read back");
        assert!(read.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
    }
}
