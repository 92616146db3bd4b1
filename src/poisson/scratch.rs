//! Where the solver's per-node arrays live: `MappedVec`, an array of plain records in a
//! memory map (anonymous memory, or a scratch file that is removed when the array is dropped),
//! and [`Scratch`], the policy that puts every array of at least a threshold of bytes into a
//! scratch file under the job's `solve/scratch/` folder.
//!
//! File-backed pages are page cache: the kernel writes them back and evicts them under memory
//! pressure, so the anonymous memory of a solve stays small however large the tree, and the
//! solver's Z-order walks (levels, blocks, rings) touch the files in long sequential runs.
//! Scratch names carry the process id and a counter, so several processes (cluster tasks)
//! can share one folder.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Counter that makes scratch names unique inside a process.
static SCRATCH_SEQ: AtomicU64 = AtomicU64::new(0);

/// Placement policy for the solver's big arrays.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    /// Folder for scratch files (`None`: everything in anonymous memory).
    dir: Option<PathBuf>,
    /// Arrays of at least this many bytes go to files.
    threshold: u64,
    /// The files' maps are read in no order (`memory::maps_read_at_random` for the
    /// folder's device and the budget, [`Scratch::window_bytes`]).
    random: bool,
}

impl Scratch {
    /// Everything in anonymous memory.
    pub fn in_memory() -> Scratch {
        Scratch::default()
    }

    /// Arrays of at least `threshold` bytes in scratch files under `dir` (created if needed).
    /// Scratch files of other processes (left by killed runs) are removed: a file is only
    /// opened when it is made and then used through its map, so removing one that a live
    /// process still maps is harmless to it.
    ///
    /// # Errors
    /// `Error::Io` when the folder cannot be made.
    pub fn files(dir: &Path, threshold: u64) -> Result<Scratch> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let own = format!("{}-", std::process::id());
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.ends_with(".scratch") && !name.starts_with(&own) {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
        let mut scratch = Scratch {
            dir: Some(dir.to_path_buf()),
            threshold,
            random: false,
        };
        scratch.random = crate::memory::maps_under_read_at_random(dir, scratch.window_bytes());
        Ok(scratch)
    }

    /// The scratch folder, if any.
    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// The most bytes a pass should hold in anonymous memory for one batch of work: two
    /// arrays' worth below the file threshold (no limit when everything is in memory).
    pub(crate) fn batch_bytes(&self) -> u64 {
        match self.dir {
            Some(_) => 2 * self.threshold,
            None => u64::MAX,
        }
    }

    /// The scratch folder when an array of `bytes` bytes belongs in a file.
    pub(crate) fn dir_for(&self, bytes: u64) -> Option<&Path> {
        self.dir.as_deref().filter(|_| bytes >= self.threshold)
    }

    /// The most bytes of a level's arrays a pass that walks the level (the relaxation's
    /// fused sweeps) should keep in flight: the budget with scratch files (64 file
    /// thresholds; the pass's other memory is small), no limit when everything is in memory.
    pub(crate) fn window_bytes(&self) -> u64 {
        match self.dir {
            Some(_) => 64 * self.threshold,
            None => u64::MAX,
        }
    }

    /// The most bytes of 3×3×3 rings one level may store (a quarter of the budget with
    /// scratch files, no limit in memory); the rings of a bigger level are derived from its
    /// parent level's whenever a pass needs them (`Hierarchy::ring`), which costs a few
    /// lookups in arrays an eighth of the size instead of reading 108 bytes per node.
    pub(crate) fn kept_ring_bytes(&self) -> u64 {
        match self.dir {
            Some(_) => 16 * self.threshold,
            None => u64::MAX,
        }
    }

    /// Advises a new array's map as the folder's device and the budget want.
    fn advise<T: bytemuck::Pod>(&self, v: &MappedVec<T>) {
        if self.random {
            v.advise_random();
        }
    }

    /// The file for an array of `bytes` bytes named `what`, or `None` for anonymous memory.
    fn file_for(&self, bytes: u64, what: &str) -> Option<PathBuf> {
        let dir = self.dir.as_ref()?;
        if bytes < self.threshold {
            return None;
        }
        let seq = SCRATCH_SEQ.fetch_add(1, Ordering::Relaxed);
        Some(dir.join(format!("{}-{seq}-{what}.scratch", std::process::id())))
    }

    /// An array of `len` zero records.
    ///
    /// # Errors
    /// `Error::Io` when the map or its file cannot be made.
    pub(crate) fn zeroed<T: bytemuck::Pod>(&self, len: usize, what: &str) -> Result<MappedVec<T>> {
        let bytes = (len * std::mem::size_of::<T>()) as u64;
        let mut v = MappedVec::new(len, self.file_for(bytes, what))?;
        v.len = len;
        self.advise(&v);
        Ok(v)
    }

    /// An array of `len` copies of `value`.
    ///
    /// # Errors
    /// As [`Scratch::zeroed`].
    pub(crate) fn filled<T: bytemuck::Pod + Send + Sync>(
        &self,
        len: usize,
        value: T,
        what: &str,
    ) -> Result<MappedVec<T>> {
        let mut v = self.zeroed(len, what)?;
        if bytemuck::bytes_of(&value).iter().any(|&b| b != 0) {
            use rayon::prelude::*;
            v.par_iter_mut().for_each(|r| *r = value);
        }
        Ok(v)
    }

    /// An array holding the items of `values`, in order.
    ///
    /// # Errors
    /// As [`Scratch::zeroed`].
    pub(crate) fn collect<T: bytemuck::Pod>(
        &self,
        len: usize,
        values: impl IntoIterator<Item = T>,
        what: &str,
    ) -> Result<MappedVec<T>> {
        let mut v = MappedVec::new(
            len,
            self.file_for((len * std::mem::size_of::<T>()) as u64, what),
        )?;
        self.advise(&v);
        for value in values {
            v.push(value);
        }
        Ok(v)
    }
}

/// A growable array of plain records in a memory map of fixed capacity: anonymous memory,
/// or a (sparse) scratch file that is removed when the array is dropped. File-backed pages
/// are written back and evicted by the kernel, so an array need not fit in RAM.
pub(crate) struct MappedVec<T: bytemuck::Pod> {
    /// The map's entry in the resident-set bound's registry (scratch files only); declared
    /// first so that it is dropped, unregistering the map, before the map is unmapped.
    _registration: Option<crate::resident::Registration>,
    map: memmap2::MmapMut,
    len: usize,
    capacity: usize,
    file: Option<PathBuf>,
    /// The file is a scratch file of ours, removed on drop (not one opened to read).
    owned: bool,
    _records: std::marker::PhantomData<T>,
}

impl<T: bytemuck::Pod> MappedVec<T> {
    /// Room for `capacity` records, in `file` when given, else in anonymous memory.
    pub(crate) fn new(capacity: usize, file: Option<PathBuf>) -> Result<MappedVec<T>> {
        let bytes = (capacity.max(1)) * std::mem::size_of::<T>().max(1);
        let map = match &file {
            None => memmap2::MmapMut::map_anon(bytes)
                .map_err(|e| Error::io("anonymous memory map", e))?,
            Some(path) => {
                let f = std::fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .create(true)
                    .truncate(true)
                    .open(path)
                    .map_err(|e| Error::io(path, e))?;
                f.set_len(bytes as u64).map_err(|e| Error::io(path, e))?;
                // SAFETY: the file was just created by us with a name of our own (process id
                // and counter) inside the job's solve folder, and is mapped only here.
                unsafe { memmap2::MmapMut::map_mut(&f) }.map_err(|e| Error::io(path, e))?
            }
        };
        // A scratch file's pages can be released at any time: the map is shared, so they
        // stay in the page cache and the file.
        let registration = file.as_ref().and_then(|_| crate::resident::register(&map));
        Ok(MappedVec {
            _registration: registration,
            map,
            len: 0,
            capacity,
            file,
            owned: true,
            _records: std::marker::PhantomData,
        })
    }

    /// The `len` records of the existing file `path` (exactly that many bytes), mapped
    /// copy-on-write from a read-only descriptor: several processes share its pages, and
    /// the file is never written or removed through this array.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be opened or mapped, `Error::Format` when its size
    /// is not `len` records.
    pub(crate) fn open_file(path: &Path, len: usize) -> Result<MappedVec<T>> {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let bytes = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let expected = (len * std::mem::size_of::<T>()) as u64;
        if bytes != expected {
            return Err(Error::format(
                path,
                format!("holds {bytes} bytes, {len} records need {expected}"),
            ));
        }
        if len == 0 {
            return MappedVec::new(0, None);
        }
        // SAFETY: the kept arrays are written once into a partial folder that is renamed
        // into place when complete, and replaced only as a whole folder (never modified in
        // place); a private map is not changed by our reads either way.
        let map = unsafe { memmap2::MmapOptions::new().map_copy(&file) }
            .map_err(|e| Error::io(path, e))?;
        // A private (copy-on-write) map is not registered: releasing written pages of it
        // would lose them.
        Ok(MappedVec {
            _registration: None,
            map,
            len,
            capacity: len,
            file: Some(path.to_path_buf()),
            owned: false,
            _records: std::marker::PhantomData,
        })
    }

    /// The records' bytes.
    pub(crate) fn as_bytes(&self) -> &[u8] {
        &self.map[..self.len * std::mem::size_of::<T>()]
    }

    /// Appends a record.
    ///
    /// # Panics
    /// When the capacity (an upper bound computed by the caller) is exceeded.
    pub(crate) fn push(&mut self, value: T) {
        assert!(self.len < self.capacity, "mapped array capacity exceeded");
        let size = std::mem::size_of::<T>();
        let slot = &mut self.map[self.len * size..(self.len + 1) * size];
        slot.copy_from_slice(bytemuck::bytes_of(&value));
        self.len += 1;
    }

    /// The records.
    pub(crate) fn as_slice(&self) -> &[T] {
        bytemuck::cast_slice(&self.map[..self.len * std::mem::size_of::<T>()])
    }

    /// The records, mutable.
    pub(crate) fn as_mut_slice(&mut self) -> &mut [T] {
        let bytes = self.len * std::mem::size_of::<T>();
        bytemuck::cast_slice_mut(&mut self.map[..bytes])
    }

    /// Tells the kernel that the array's file pages will be read in no order (`MADV_RANDOM`:
    /// a page fault reads the page, not a readahead window around it). For arrays a later
    /// pass looks up here and there: when the budget keeps only part of the file in memory,
    /// readahead would evict and re-read far more than the lookups need. Anonymous arrays
    /// are left alone; the advice is a hint, so an error is ignored.
    pub(crate) fn advise_random(&self) {
        if self.file.is_some() {
            let _ = self.map.advise(memmap2::Advice::Random);
        }
    }

    /// True when the records are in a scratch file.
    #[cfg(test)]
    pub(crate) fn on_disk(&self) -> bool {
        self.file.is_some()
    }
}

impl<T: bytemuck::Pod> std::ops::Deref for MappedVec<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.as_slice()
    }
}

impl<T: bytemuck::Pod> std::ops::DerefMut for MappedVec<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        self.as_mut_slice()
    }
}

impl<T: bytemuck::Pod> std::fmt::Debug for MappedVec<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MappedVec")
            .field("len", &self.len)
            .field("file", &self.file)
            .finish()
    }
}

impl<T: bytemuck::Pod> Drop for MappedVec<T> {
    fn drop(&mut self) {
        if let Some(path) = self.file.as_ref().filter(|_| self.owned) {
            let _ = std::fs::remove_file(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn big_arrays_go_to_files_that_vanish_and_small_ones_stay_in_memory() {
        let dir = tempfile::tempdir().expect("temp dir");
        let scratch = Scratch::files(dir.path(), 4096).expect("folder");
        let mut big: MappedVec<u64> = scratch.filled(1000, 7, "big").expect("big");
        let small: MappedVec<u32> = scratch.zeroed(10, "small").expect("small");
        assert!(big.on_disk() && !small.on_disk());
        assert!(big.iter().all(|&v| v == 7) && small.iter().all(|&v| v == 0));
        big[999] = 3;
        assert_eq!(big.iter().sum::<u64>(), 999 * 7 + 3);
        assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 1);
        // A stale file of another process is removed when a scratch is opened on the folder.
        std::fs::write(dir.path().join("0-0-stale.scratch"), b"old").expect("stale");
        let _again = Scratch::files(dir.path(), 4096).expect("folder");
        assert!(!dir.path().join("0-0-stale.scratch").exists());
        assert!(big.iter().all(|&v| v == 7 || v == 3));
        drop(big);
        assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 0);
        let collected = scratch
            .collect(600, (0..600u64).map(|i| i * i), "squares")
            .expect("collect");
        assert_eq!(collected[599], 599 * 599);
    }
}
