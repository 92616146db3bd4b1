//! The hierarchy a solve keeps in its job (`octosurf solve --keep-hierarchy`): the tree's
//! per-level topology arrays, written once into `JOB/solve/hierarchy/`, so that every
//! extraction process (each task of a cluster array job) maps them instead of building
//! them again from the store (at 5M points and depth 11: 7 s and 6 GB of scratch pages per
//! task).
//!
//! # Layout
//! `level-DD.keys`, `.coords`, `.parent`, `.first-child`, `.child-mask` and `.ring`: the
//! `Level` arrays of depth `DD` as raw little-endian records (`.ring` empty for a level whose
//! rings are derived from its parent level's); `manifest.bin` (the job's one
//! state format, `job::state`): the format version and the identity of the store the tree was built from (point count, nodes per
//! level and a CRC-32 of every level's group file). The arrays depend on the store alone,
//! not on the solve's parameters.
//!
//! The folder is written as `hierarchy.partial/`, flushed to stable storage and renamed
//! into place, so a folder named `hierarchy` is complete. A kept tree whose manifest does
//! not match the job's store (the store was rebuilt) is not used; the next
//! `--keep-hierarchy` solve replaces it. Readers map the files copy-on-write from read-only
//! descriptors (`MappedVec::open_file`): processes on one host share the pages.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::job::state::StateKind;
use crate::job::JobDir;
use crate::octree::flush::{sync_dir, sync_folder};
use crate::octree::OctreeStore;
use crate::poisson::scratch::MappedVec;
use crate::poisson::tree::{Hierarchy, Level, Ring27};

/// Version of the layout above (2: the manifest in the job's one state format; 3: a
/// level that derives its rings has an empty `.ring` file).
const KEPT_VERSION: u32 = 3;
/// The manifest's name inside the folder.
const MANIFEST: &str = "manifest.bin";

/// The kept tree's manifest record (`job::state`).
const KEPT_KIND: StateKind = StateKind {
    magic: *b"OCTHIER\0",
    version: KEPT_VERSION,
    what: "kept hierarchy manifest",
};

/// What a kept tree was built from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct KeptManifest {
    version: u32,
    point_count: u64,
    level_counts: Vec<u64>,
    /// CRC-32 of the group files of levels `1 ..= D`, in order.
    groups_crc: u32,
}

impl KeptManifest {
    fn of_store(store: &OctreeStore) -> KeptManifest {
        let mut crc = crc32fast::Hasher::new();
        for d in 1..=store.depth() {
            if let Some(groups) = store.level_keys(d).groups() {
                crc.update(bytemuck::cast_slice(groups));
            }
        }
        KeptManifest {
            version: KEPT_VERSION,
            point_count: store.point_count(),
            level_counts: (0..=store.depth())
                .map(|d| store.level(d).len() as u64)
                .collect(),
            groups_crc: crc.finalize(),
        }
    }
}

/// `JOB/solve/hierarchy/`.
pub fn kept_dir(job: &Path) -> PathBuf {
    JobDir::new(job).hierarchy_dir()
}

/// The array files of one level, by the name of their field.
fn array_path(dir: &Path, depth: u8, field: &str) -> PathBuf {
    dir.join(format!("level-{depth:02}.{field}"))
}

/// True when job `job` keeps a tree built from `store`.
pub fn is_kept(job: &Path, store: &OctreeStore) -> bool {
    read_manifest(&kept_dir(job)).is_some_and(|m| m == KeptManifest::of_store(store))
}

fn read_manifest(dir: &Path) -> Option<KeptManifest> {
    KEPT_KIND.read_ok(&dir.join(MANIFEST))
}

/// Writes `tree`, built from `store`, into job `job` (replacing a kept tree of another
/// store); does nothing when the job already keeps this store's tree. Returns whether it
/// wrote.
///
/// # Errors
/// `Error::Io` when a file cannot be written, flushed or renamed.
pub fn keep(job: &Path, store: &OctreeStore, tree: &Hierarchy) -> Result<bool> {
    let identity = KeptManifest::of_store(store);
    if read_manifest(&kept_dir(job)).as_ref() == Some(&identity) {
        return Ok(false);
    }
    let target = kept_dir(job);
    let partial = JobDir::new(job).partial_hierarchy_dir();
    for dir in [&partial, &target] {
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
    }
    std::fs::create_dir_all(&partial).map_err(|e| Error::io(&partial, e))?;
    for d in 0..=tree.depth() {
        let level = tree.level(d);
        let arrays: [(&str, &[u8]); 6] = [
            ("keys", level.keys.as_bytes()),
            ("coords", level.coords.as_bytes()),
            ("parent", level.parent.as_bytes()),
            ("first-child", level.first_child.as_bytes()),
            ("child-mask", level.child_mask.as_bytes()),
            ("ring", level.ring.as_bytes()),
        ];
        for (field, bytes) in arrays {
            let path = array_path(&partial, d, field);
            std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
        }
    }
    KEPT_KIND.write(&partial.join(MANIFEST), &identity, false)?;
    sync_folder(&partial)?;
    std::fs::rename(&partial, &target).map_err(|e| Error::io(&target, e))?;
    sync_dir(&JobDir::new(job).solve_dir())?;
    Ok(true)
}

/// The tree job `job` keeps for `store`, mapped read-only; `None` when it keeps none, or
/// one of another store.
///
/// # Errors
/// `Error::Io`/`Error::Format` when a kept file cannot be mapped or has the wrong size.
pub fn open_kept(job: &Path, store: &OctreeStore) -> Result<Option<Hierarchy>> {
    let dir = kept_dir(job);
    if !is_kept(job, store) {
        return Ok(None);
    }
    let levels = (0..=store.depth())
        .map(|d| {
            let n = store.level(d).len();
            Ok(Level {
                keys: MappedVec::open_file(&array_path(&dir, d, "keys"), n)?,
                coords: MappedVec::open_file(&array_path(&dir, d, "coords"), n)?,
                parent: MappedVec::open_file(&array_path(&dir, d, "parent"), n)?,
                first_child: MappedVec::open_file(&array_path(&dir, d, "first-child"), n)?,
                child_mask: MappedVec::open_file(&array_path(&dir, d, "child-mask"), n)?,
                ring: open_rings(&array_path(&dir, d, "ring"), n)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Some(Hierarchy::from_levels(levels)))
}

/// A level's kept rings: `nodes` of them, or none when the level derives its rings (an
/// empty file).
fn open_rings(path: &Path, nodes: usize) -> Result<MappedVec<Ring27>> {
    let bytes = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    MappedVec::open_file(path, if bytes == 0 { 0 } else { nodes })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::build::{write_store, Frame};
    use crate::poisson::{Scratch, TreeInput};
    use glam::DVec3;

    /// A job folder holding a store of one point at `p`, depth 4, and its built tree.
    fn job_with_point(p: DVec3) -> (tempfile::TempDir, OctreeStore, Hierarchy) {
        let dir = tempfile::tempdir().expect("tempdir");
        let store_dir = dir.path().join("octree");
        std::fs::create_dir_all(&store_dir).expect("folder");
        write_store(&store_dir, &[(p, DVec3::Z, 0)], 4, &Frame::identity()).expect("store");
        let store = OctreeStore::open(&store_dir).expect("open");
        let tree = Hierarchy::build_in(
            &TreeInput::from_store(&store).level_keys(),
            &Scratch::in_memory(),
        )
        .expect("tree");
        (dir, store, tree)
    }

    /// A kept tree maps back to the arrays it was written from, and is used only for the
    /// store it was built from: a mirrored store has the same node counts per level but
    /// other keys, and does not take it.
    #[test]
    fn a_kept_tree_reads_back_and_belongs_to_its_store_alone() {
        let (a, store_a, tree_a) = job_with_point(DVec3::splat(0.1));
        let (b, store_b, _) = job_with_point(DVec3::splat(0.9));
        let counts = |s: &OctreeStore| (0..=4).map(|d| s.level(d).len()).collect::<Vec<_>>();
        assert_eq!(
            counts(&store_a),
            counts(&store_b),
            "mirrored: the same counts"
        );
        assert!(keep(a.path(), &store_a, &tree_a).expect("keep"));
        assert!(
            !keep(a.path(), &store_a, &tree_a).expect("keep again"),
            "already kept"
        );
        let mapped = open_kept(a.path(), &store_a).expect("open").expect("kept");
        for d in 0..=4 {
            let (x, y) = (tree_a.level(d), mapped.level(d));
            assert_eq!(x.keys.as_bytes(), y.keys.as_bytes());
            assert_eq!(x.coords.as_bytes(), y.coords.as_bytes());
            assert_eq!(x.parent.as_bytes(), y.parent.as_bytes());
            assert_eq!(x.first_child.as_bytes(), y.first_child.as_bytes());
            assert_eq!(x.child_mask.as_bytes(), y.child_mask.as_bytes());
            assert_eq!(x.ring.as_bytes(), y.ring.as_bytes());
        }
        // The same files in the other job: not its tree.
        let copy = kept_dir(b.path());
        std::fs::create_dir_all(&copy).expect("folder");
        for entry in std::fs::read_dir(kept_dir(a.path())).expect("list") {
            let entry = entry.expect("entry");
            std::fs::copy(entry.path(), copy.join(entry.file_name())).expect("copy");
        }
        assert!(!is_kept(b.path(), &store_b));
        assert!(open_kept(b.path(), &store_b).expect("open").is_none());
        // A tree that derives its rings keeps empty ring files and reads back the same
        // rings.
        let files = tempfile::tempdir().expect("tempdir");
        let derived = Hierarchy::build_in(
            &TreeInput::from_store(&store_b).level_keys(),
            &Scratch::files(files.path(), 0).expect("scratch"),
        )
        .expect("tree");
        assert!(!derived.stores_rings(4));
        assert!(keep(b.path(), &store_b, &derived).expect("keep derived"));
        let reread = open_kept(b.path(), &store_b).expect("open").expect("kept");
        for d in 0..=4 {
            assert_eq!(reread.stores_rings(d), d == 0);
            for n in 0..derived.len(d) as u32 {
                assert_eq!(reread.ring(d, n), derived.ring(d, n));
            }
        }
        // Dropping the mapped tree leaves the kept files in place.
        drop(mapped);
        assert!(open_kept(a.path(), &store_a).expect("open").is_some());
    }
}
