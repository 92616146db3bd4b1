//! Write-then-rename outputs: a file is written under a temporary name in the target's folder
//! and renamed over the target only when complete, so a crash or an error never leaves a
//! half-written file under the real name and an existing file is replaced only on success.
//!
//! Also the spool files that writers use for bodies whose counts are known only at the end.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Buffer size for output streams.
pub const WRITE_BUFFER: usize = 1 << 20;

/// A file being written under a temporary name; `commit` renames it into place. Dropping it
/// without committing removes the temporary file.
pub struct AtomicFile {
    target: PathBuf,
    temp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `target` (through a temporary file beside it).
    ///
    /// # Errors
    /// `Error::Io` when the temporary file cannot be created (e.g. missing folder).
    pub fn create(target: &Path) -> Result<AtomicFile> {
        let temp = temp_path_for(target);
        let file = File::create(&temp).map_err(|e| Error::io(&temp, e))?;
        Ok(AtomicFile {
            target: target.to_path_buf(),
            temp,
            writer: Some(BufWriter::with_capacity(WRITE_BUFFER, file)),
        })
    }

    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary path being written.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The buffered writer.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer
            .as_mut()
            .expect("AtomicFile writer is present until commit")
    }

    /// Writes all of `bytes`, naming the target in any error.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        let temp = self.temp.clone();
        self.writer()
            .write_all(bytes)
            .map_err(|e| Error::io(&temp, e))
    }

    /// Flushes, syncs and renames the file into place.
    ///
    /// # Errors
    /// `Error::Io` when flushing, syncing or renaming fails; the target is then unchanged.
    pub fn commit(self) -> Result<()> {
        self.finish(true)
    }

    /// Flushes and renames the file into place without syncing it to the disk: a killed
    /// process cannot leave it partial, but a power loss may. Only for files that are checked
    /// (e.g. by a checksum) whenever they are read and made again when damaged.
    ///
    /// # Errors
    /// `Error::Io` when flushing or renaming fails; the target is then unchanged.
    pub fn commit_unsynced(self) -> Result<()> {
        self.finish(false)
    }

    fn finish(mut self, sync: bool) -> Result<()> {
        let writer = self
            .writer
            .take()
            .expect("AtomicFile writer is present until commit");
        let file = writer
            .into_inner()
            .map_err(|e| Error::io(&self.temp, e.into_error()))?;
        if sync {
            file.sync_all().map_err(|e| Error::io(&self.temp, e))?;
        }
        drop(file);
        fs::rename(&self.temp, &self.target).map_err(|e| Error::io(&self.target, e))?;
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// The temporary name used for `target`: a hidden file in the same folder, unique per process.
pub fn temp_path_for(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".to_string());
    let temp_name = format!(".{name}.tmp-{}", std::process::id());
    match target.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(temp_name),
        _ => PathBuf::from(temp_name),
    }
}

/// An anonymous temporary file for spooling a body whose size is known only at the end,
/// created in the target's folder (same file system, so no cross-device surprises).
///
/// # Errors
/// `Error::Io` when it cannot be created.
pub fn spool_beside(target: &Path) -> Result<BufWriter<File>> {
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let file = tempfile::tempfile_in(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok(BufWriter::with_capacity(WRITE_BUFFER, file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_appears_only_on_commit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("out.txt");
        let mut f = AtomicFile::create(&target).expect("create");
        f.write_all(b"hello").expect("write");
        assert!(!target.exists());
        f.commit().expect("commit");
        assert_eq!(fs::read(&target).expect("read"), b"hello");
    }

    #[test]
    fn dropped_file_leaves_existing_target_untouched() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("out.txt");
        fs::write(&target, b"old").expect("seed");
        {
            let mut f = AtomicFile::create(&target).expect("create");
            f.write_all(b"new").expect("write");
        }
        assert_eq!(fs::read(&target).expect("read"), b"old");
        assert_eq!(fs::read_dir(dir.path()).expect("ls").count(), 1);
    }
}
