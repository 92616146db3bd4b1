//! Every path inside a job directory, in one place: the stages ask [`JobDir`] where their
//! files go instead of joining names onto the folder themselves.
//!
//! ```text
//! DIR/manifest.bin                       the ingest's state (`manifest`)
//! DIR/lock                               held by the process driving the job
//! DIR/stats.json                         per-stage measurements
//! DIR/input/virtual-scan.ply             the built-in input of `reconstruct` without inputs
//! DIR/input/points.ply                   a cloud handed over in memory
//! DIR/normals/state.bin                  the normals stage's state (`status`)
//! DIR/normals/input-NNN[-reoriented].ply companions with estimated normals
//! DIR/normals/input-NNN[-reoriented].state    what made each companion
//! DIR/normals/scans.ply                  registered range scans merged into one cloud
//! DIR/work/  DIR/octree.partial/  DIR/octree/   the ingest's scratch and the store
//! DIR/work/run-RRRRRR.bin                the ingest's sorted runs, read by the merge
//! DIR/solve/state.bin                    the solve's state; level-DD.coef, refined-DD.coef
//! DIR/solve/setup.bin                    the set-up phase a solve is in (gone once set up)
//! DIR/solve/scratch/                     memory-mapped scratch arrays under a budget
//! DIR/solve/hierarchy/                   the kept tree (`poisson::kept`)
//! DIR/solve/slabs/                       slab tasks: coarse.bin (+ .lock), slab-K-of-N.bin, scratch-K/
//! DIR/extract/state.bin                  the extraction's state; chunk-KKKKKKK.part
//! DIR/extract/components/state.bin       the component tasks' state; chunk-KKKKKKK.comp
//! DIR/extract/assembly.bin               the last assembly: output, counts, finished or not
//! DIR/extract/pieces/piece-K-of-N.bin    assembly task K's part of the mesh (`dmc::pieces`)
//! DIR/tsdf/state.bin  DIR/tsdf/blocks.log `fuse --job`: the fusion's state and spill log
//! ```
//!
//! It only names paths; it creates nothing.

use std::path::{Path, PathBuf};

use crate::job::JobDir;

impl JobDir {
    /// `lock`.
    pub fn lock_path(&self) -> PathBuf {
        self.root().join("lock")
    }

    /// `input/`: inputs the job made itself.
    pub fn input_dir(&self) -> PathBuf {
        self.root().join("input")
    }

    /// `input/points.ply`: a cloud handed over in memory (`octosurf::reconstruct`).
    pub fn given_input(&self) -> PathBuf {
        self.input_dir().join("points.ply")
    }

    /// `input/virtual-scan.ply`: the built-in input of `reconstruct` without inputs.
    pub fn builtin_input(&self) -> PathBuf {
        self.input_dir().join("virtual-scan.ply")
    }

    /// `work/run-RRRRRR.bin`: the ingest's sorted run `index` (the spill's, or spill task
    /// piece `index`'s), read by the merge.
    pub fn ingest_run(&self, index: usize) -> PathBuf {
        self.work().join(format!("run-{index:06}.bin"))
    }

    /// `normals/`: companions with estimated normals.
    pub fn normals_dir(&self) -> PathBuf {
        self.root().join("normals")
    }

    /// `normals/state.bin`: which inputs the normals stage has done.
    pub fn normals_state(&self) -> PathBuf {
        self.normals_dir().join("state.bin")
    }

    /// The companion of input `index` (`-reoriented` when only its signs are decided).
    pub fn normals_companion(&self, index: usize, reoriented: bool) -> PathBuf {
        let suffix = if reoriented { "-reoriented" } else { "" };
        self.normals_dir()
            .join(format!("input-{index:03}{suffix}.ply"))
    }

    /// What made the companion of input `index` (its options and input's identity), beside
    /// it: `input-NNN[-reoriented].state`.
    pub fn normals_record(&self, index: usize, reoriented: bool) -> PathBuf {
        companion_record(&self.normals_companion(index, reoriented))
    }

    /// `normals/scans.ply`: registered range scans merged into one oriented cloud.
    pub fn scans_cloud(&self) -> PathBuf {
        self.normals_dir().join("scans.ply")
    }

    /// `solve/`.
    pub fn solve_dir(&self) -> PathBuf {
        self.root().join("solve")
    }

    /// `solve/state.bin`.
    pub fn solve_state(&self) -> PathBuf {
        self.solve_dir().join("state.bin")
    }

    /// `solve/setup.bin`: the phase of its set-up a solve is in, removed once it is set up
    /// (`poisson::storage`).
    pub fn solve_setup(&self) -> PathBuf {
        self.solve_dir().join("setup.bin")
    }

    /// `solve/state.json`: where builds before the one state format kept the solve's state.
    pub fn legacy_solve_state(&self) -> PathBuf {
        self.solve_dir().join("state.json")
    }

    /// The coefficients of level `depth`.
    pub fn solve_level(&self, depth: u8) -> PathBuf {
        self.solve_dir().join(format!("level-{depth:02}.coef"))
    }

    /// The coefficients of level `depth` after the refinement passes.
    pub fn solve_refined(&self, depth: u8) -> PathBuf {
        self.solve_dir().join(format!("refined-{depth:02}.coef"))
    }

    /// `solve/scratch/`.
    pub fn solve_scratch(&self) -> PathBuf {
        self.solve_dir().join("scratch")
    }

    /// `solve/slabs/`: the files of the slab tasks (`poisson::slab`).
    pub fn solve_slabs_dir(&self) -> PathBuf {
        self.solve_dir().join("slabs")
    }

    /// `solve/slabs/coarse.bin`: what every slab task starts from (the coarse levels and
    /// the levels the tasks share).
    pub fn solve_coarse(&self) -> PathBuf {
        self.solve_slabs_dir().join("coarse.bin")
    }

    /// `solve/slabs/coarse.lock`: taken by the slab task solving the coarse levels, waited
    /// on by the others.
    pub fn solve_coarse_gate(&self) -> PathBuf {
        self.solve_slabs_dir().join("coarse.lock")
    }

    /// `solve/slabs/slab-K-of-N.bin`: slab task `task` of `tasks`'s fine coefficients.
    pub fn solve_slab(&self, task: u32, tasks: u32) -> PathBuf {
        self.solve_slabs_dir()
            .join(format!("slab-{task}-of-{tasks}.bin"))
    }

    /// `solve/slabs/scratch-K/`: slab task `task`'s scratch arrays (its own folder, so that
    /// tasks on several nodes never share a scratch name).
    pub fn solve_slab_scratch(&self, task: u32) -> PathBuf {
        self.solve_slabs_dir().join(format!("scratch-{task}"))
    }

    /// `solve/slabs/scratch-coarse/`: the scratch arrays of the coarse step
    /// (`solve --coarse-levels`) under a memory budget.
    pub fn solve_coarse_scratch(&self) -> PathBuf {
        self.solve_slabs_dir().join("scratch-coarse")
    }

    /// `solve/hierarchy/`: the tree a `--keep-hierarchy` solve kept.
    pub fn hierarchy_dir(&self) -> PathBuf {
        self.solve_dir().join("hierarchy")
    }

    /// `solve/hierarchy.partial/`: the kept tree being written.
    pub fn partial_hierarchy_dir(&self) -> PathBuf {
        self.solve_dir().join("hierarchy.partial")
    }

    /// `extract/`.
    pub fn extract_dir(&self) -> PathBuf {
        self.root().join("extract")
    }

    /// `extract/state.bin`.
    pub fn extract_state(&self) -> PathBuf {
        self.extract_dir().join("state.bin")
    }

    /// `extract/state.json`: where builds before the one state format kept it.
    pub fn legacy_extract_state(&self) -> PathBuf {
        self.extract_dir().join("state.json")
    }

    /// The part of chunk `k`.
    pub fn chunk_part(&self, k: u64) -> PathBuf {
        self.extract_dir().join(chunk_name(k, "part"))
    }

    /// `extract/components/`.
    pub fn components_dir(&self) -> PathBuf {
        self.extract_dir().join("components")
    }

    /// `extract/components/state.bin`.
    pub fn components_state(&self) -> PathBuf {
        self.components_dir().join("state.bin")
    }

    /// The components of chunk `k`.
    pub fn chunk_components(&self, k: u64) -> PathBuf {
        self.components_dir().join(chunk_name(k, "comp"))
    }

    /// `extract/assembly.bin`: the last assembly of the chunk files into an output.
    pub fn assembly_state(&self) -> PathBuf {
        self.extract_dir().join("assembly.bin")
    }

    /// `extract/pieces/`: the assembly tasks' files (`dmc::pieces`).
    pub fn assembly_pieces_dir(&self) -> PathBuf {
        self.extract_dir().join("pieces")
    }

    /// `extract/pieces/piece-K-of-N.bin`: assembly task `task` of `tasks`'s part of the mesh.
    pub fn assembly_piece(&self, task: u64, tasks: u64) -> PathBuf {
        self.assembly_pieces_dir()
            .join(format!("piece-{task}-of-{tasks}.bin"))
    }

    /// `tsdf/`: a depth-image fusion's job files (`fuse --job`).
    pub fn tsdf_dir(&self) -> PathBuf {
        self.root().join("tsdf")
    }

    /// `tsdf/state.bin`: what was fused with which options, and the spill log's length.
    pub fn tsdf_state(&self) -> PathBuf {
        self.tsdf_dir().join("state.bin")
    }

    /// `tsdf/blocks.log`: the fusion's spill log.
    pub fn tsdf_blocks(&self) -> PathBuf {
        self.tsdf_dir().join("blocks.log")
    }
}

/// Where the record of a normals companion is kept: beside it, `.state` for `.ply`.
pub fn companion_record(companion: &Path) -> PathBuf {
    companion.with_extension("state")
}

/// `chunk-KKKKKKK.EXT`.
fn chunk_name(k: u64, ext: &str) -> String {
    format!("chunk-{k:07}.{ext}")
}

/// The chunk index of a file name `chunk-KKKKKKK.EXT`, if it is one.
pub fn chunk_of_file_name(name: &str, ext: &str) -> Option<u64> {
    name.strip_prefix("chunk-")?
        .strip_suffix(ext)?
        .strip_suffix('.')?
        .parse()
        .ok()
}

/// The chunk indices of the `chunk-*.EXT` files in `dir`, increasing (none when `dir` is
/// missing).
pub fn chunk_files(dir: &Path, ext: &str) -> Vec<u64> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut chunks: Vec<u64> = entries
        .flatten()
        .filter_map(|e| chunk_of_file_name(&e.file_name().to_string_lossy(), ext))
        .collect();
    chunks.sort_unstable();
    chunks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_names_round_trip_and_others_are_not_chunks() {
        let job = JobDir::new(Path::new("/j"));
        let name = job.chunk_part(1234);
        let file = name.file_name().and_then(|n| n.to_str()).expect("name");
        assert_eq!(file, "chunk-0001234.part");
        assert_eq!(chunk_of_file_name(file, "part"), Some(1234));
        assert_eq!(chunk_of_file_name(file, "comp"), None);
        assert_eq!(
            chunk_of_file_name(".chunk-0001234.part.tmp-7", "part"),
            None
        );
        assert_eq!(chunk_of_file_name("state.bin", "part"), None);
    }
}
