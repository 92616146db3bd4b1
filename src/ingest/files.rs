//! Small file helpers for the ingest passes: whole files and streamed files written under a
//! temporary name and renamed into place, record readers over sorted run files.
//!
//! These files are scratch or parts of a store still being assembled in `octree.partial/`;
//! they are not synced as they are written (a killed process leaves them in the page cache,
//! which is all a resumed run needs; a restart of the machine is recognised by the boot
//! marker of `work/`, and the ingest then starts over). When the finished store reaches the
//! disk is `octree::flush`'s business.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use bytemuck::Pod;

use crate::error::{Error, Result};
use crate::io::atomic::{create_temporary, rename_temporary, temp_path_for};

/// Asks the kernel to start writing `path`'s dirty pages to the disk now, without waiting
/// (`sync_file_range(SYNC_FILE_RANGE_WRITE)`), so that the disk works while later passes
/// compute and the final `flush::sync_folder` finds less to wait for. Only a hint: failures are
/// ignored, and nothing is promised until `flush::sync_folder`.
pub fn start_writeback(path: &Path) {
    use std::os::unix::io::AsRawFd;
    if let Ok(file) = File::open(path) {
        // SAFETY: `sync_file_range` reads no memory of ours; the descriptor is valid while
        // `file` lives.
        unsafe {
            libc::sync_file_range(file.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE);
        }
    }
}

/// Writes `bytes` to `path` through a temporary name.
///
/// # Errors
/// `Error::Io` on failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let temp = temp_path_for(path);
    create_temporary(&temp)
        .and_then(|mut file| file.write_all(bytes))
        .map_err(|e| Error::io(&temp, e))?;
    rename_temporary(&temp, path).map_err(|e| Error::io(path, e))
}

/// A file streamed under a temporary name and renamed on `finish`.
pub struct PartFile {
    target: PathBuf,
    temp: PathBuf,
    writer: BufWriter<File>,
}

impl PartFile {
    /// Starts `target`.
    ///
    /// # Errors
    /// `Error::Io` when the temporary file cannot be created.
    pub fn create(target: &Path) -> Result<PartFile> {
        let temp = temp_path_for(target);
        let file = create_temporary(&temp).map_err(|e| Error::io(&temp, e))?;
        Ok(PartFile {
            target: target.to_path_buf(),
            temp,
            writer: BufWriter::with_capacity(256 << 10, file),
        })
    }

    /// Appends records.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn write<T: Pod>(&mut self, records: &[T]) -> Result<()> {
        self.writer
            .write_all(bytemuck::cast_slice(records))
            .map_err(|e| Error::io(&self.temp, e))
    }

    /// Flushes and renames into place.
    ///
    /// # Errors
    /// `Error::Io` on failure.
    pub fn finish(mut self) -> Result<()> {
        self.writer.flush().map_err(|e| Error::io(&self.temp, e))?;
        rename_temporary(&self.temp, &self.target).map_err(|e| Error::io(&self.target, e))
    }
}

/// Allocates `len` bytes for `file` at once (`fallocate`), so that writing it later does not
/// allocate block by block: about a third less kernel time per byte on ext4. The file's
/// length becomes at least `len`. A file system without `fallocate` is left as it is.
///
/// # Errors
/// `Error::Io` naming `path` when the space cannot be allocated (a full disk).
pub fn preallocate(file: &File, path: &Path, len: u64) -> Result<()> {
    use std::os::unix::io::AsRawFd;
    let Ok(len) = libc::off_t::try_from(len) else {
        return Ok(());
    };
    if len == 0 {
        return Ok(());
    }
    // SAFETY: `fallocate` reads no memory of ours; the descriptor is valid while `file` is
    // borrowed.
    let result = unsafe { libc::fallocate(file.as_raw_fd(), 0, 0, len) };
    if result == 0 {
        return Ok(());
    }
    let error = std::io::Error::last_os_error();
    match error.raw_os_error() {
        Some(libc::EOPNOTSUPP | libc::ENOSYS | libc::EINVAL) => Ok(()),
        _ => Err(Error::io(path, error)),
    }
}

/// A file written at record offsets from several threads at once, under a temporary name,
/// and renamed on `finish`.
pub struct PositionedFile {
    target: PathBuf,
    temp: PathBuf,
    file: File,
}

impl PositionedFile {
    /// Starts `target`.
    ///
    /// # Errors
    /// `Error::Io` when the temporary file cannot be created.
    pub fn create(target: &Path) -> Result<PositionedFile> {
        let temp = temp_path_for(target);
        let file = create_temporary(&temp).map_err(|e| Error::io(&temp, e))?;
        Ok(PositionedFile {
            target: target.to_path_buf(),
            temp,
            file,
        })
    }

    /// Allocates the file's final `len` bytes up front (see `preallocate`).
    ///
    /// # Errors
    /// `Error::Io` when the space cannot be allocated.
    pub fn preallocate(&self, len: u64) -> Result<()> {
        preallocate(&self.file, &self.temp, len)
    }

    /// Writes `records` starting at byte `offset`.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn write_at<T: Pod>(&self, offset: u64, records: &[T]) -> Result<()> {
        use std::os::unix::fs::FileExt;
        self.file
            .write_all_at(bytemuck::cast_slice(records), offset)
            .map_err(|e| Error::io(&self.temp, e))
    }

    /// Renames the file into place (its length must be what was written).
    ///
    /// # Errors
    /// `Error::Io` on failure.
    pub fn finish(self) -> Result<()> {
        rename_temporary(&self.temp, &self.target).map_err(|e| Error::io(&self.target, e))
    }
}

/// A read-only memory map of a file of `Pod` records written by an earlier pass.
pub struct MappedRecords<T> {
    /// The map's entry in the resident-set bound (a read-only shared map); declared first,
    /// so it is dropped before the map is unmapped.
    _registration: Option<crate::resident::Registration>,
    map: Option<memmap2::Mmap>,
    _record: std::marker::PhantomData<T>,
}

impl<T: Pod> MappedRecords<T> {
    /// Maps `path`.
    ///
    /// # Errors
    /// `Error::Io` on failure; `Error::Format` when the file is not whole records.
    pub fn open(path: &Path) -> Result<MappedRecords<T>> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let size = std::mem::size_of::<T>() as u64;
        if len % size != 0 {
            return Err(Error::format(
                path,
                format!("{len} bytes is not a whole number of {size}-byte records"),
            ));
        }
        let map = if len == 0 {
            None
        } else {
            // SAFETY: the ingest's scratch files are written completely by one pass, under
            // the job's lock, before a later pass maps them, and no one writes them while
            // the map lives.
            Some(unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?)
        };
        // Maps start on a page boundary, so records of any `Pod` type are aligned.
        if let Some(map) = &map {
            bytemuck::try_cast_slice::<u8, T>(map)
                .map_err(|e| Error::format(path, format!("cannot map its records: {e}")))?;
        }
        Ok(MappedRecords {
            _registration: map.as_deref().and_then(crate::resident::register),
            map,
            _record: std::marker::PhantomData,
        })
    }

    /// The records.
    pub fn records(&self) -> &[T] {
        match &self.map {
            Some(map) => bytemuck::cast_slice(map),
            None => &[],
        }
    }
}

/// An append-only output that can be reopened at a checkpointed length.
pub struct Appender {
    path: PathBuf,
    writer: BufWriter<File>,
}

impl Appender {
    /// Opens `path` truncated (or extended) to `len` bytes, positioned at its end.
    ///
    /// # Errors
    /// `Error::Io` on failure.
    pub fn open_at(path: &Path, len: u64, buffer: usize) -> Result<Appender> {
        let mut file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        file.set_len(len).map_err(|e| Error::io(path, e))?;
        file.seek(SeekFrom::Start(len))
            .map_err(|e| Error::io(path, e))?;
        Ok(Appender {
            path: path.to_path_buf(),
            writer: BufWriter::with_capacity(buffer, file),
        })
    }

    /// Allocates the file's final `len` bytes up front (see `preallocate`); only for a file
    /// that will be written to exactly that length.
    ///
    /// # Errors
    /// `Error::Io` when the space cannot be allocated.
    pub fn preallocate(&mut self, len: u64) -> Result<()> {
        preallocate(self.writer.get_ref(), &self.path, len)
    }

    /// Appends bytes.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.writer
            .write_all(bytes)
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Writes buffered bytes to the file.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().map_err(|e| Error::io(&self.path, e))
    }
}

/// Reads a file of `Pod` records in blocks, from a record offset.
pub struct RecordReader<T> {
    path: PathBuf,
    file: File,
    block: Vec<T>,
    pos: usize,
    left: u64,
    read: u64,
}

impl<T: Pod> RecordReader<T> {
    /// Opens `path` at record `start`, reading `block` records at a time.
    ///
    /// # Errors
    /// `Error::Io` on failure; `Error::Format` when the file is not whole records.
    pub fn open(path: &Path, start: u64, block: usize) -> Result<RecordReader<T>> {
        let size = std::mem::size_of::<T>() as u64;
        let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        if len % size != 0 || start * size > len {
            return Err(Error::format(
                path,
                format!(
                    "{len} bytes is not a whole number of {size}-byte records past record {start}"
                ),
            ));
        }
        file.seek(SeekFrom::Start(start * size))
            .map_err(|e| Error::io(path, e))?;
        Ok(RecordReader {
            path: path.to_path_buf(),
            file,
            block: Vec::with_capacity(block.max(1)),
            pos: 0,
            left: len / size - start,
            read: start,
        })
    }

    /// Index of the next record to be returned.
    pub fn position(&self) -> u64 {
        self.read
    }

    /// The next record without consuming it.
    ///
    /// # Errors
    /// `Error::Io` on a failed read.
    pub fn peek(&mut self) -> Result<Option<&T>> {
        if self.pos == self.block.len() {
            self.refill()?;
        }
        Ok(self.block.get(self.pos))
    }

    /// The next record.
    ///
    /// # Errors
    /// `Error::Io` on a failed read.
    pub fn next_record(&mut self) -> Result<Option<T>> {
        let r = self.peek()?.copied();
        if r.is_some() {
            self.pos += 1;
            self.read += 1;
        }
        Ok(r)
    }

    fn refill(&mut self) -> Result<()> {
        let n = (self.block.capacity() as u64).min(self.left) as usize;
        self.block.clear();
        self.block.resize(n, T::zeroed());
        self.file
            .read_exact(bytemuck::cast_slice_mut(&mut self.block))
            .map_err(|e| Error::io(&self.path, e))?;
        self.left -= n as u64;
        self.pos = 0;
        Ok(())
    }
}
