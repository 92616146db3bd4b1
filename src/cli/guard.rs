//! Checks made before any work: every input exists and is not a folder (so that a mistyped
//! name stops the run before a job is made for it); the output's folder exists and takes new
//! files, the output is not a folder, and it is not one of the verb's inputs (the same file
//! after following links) unless `--force` says to replace it. A symbolic link as output is
//! written through (its target is replaced, the link kept), and said so.
//!
//! Writing itself stays with the library's writers (`octosurf::io::atomic`); this file only
//! refuses early what would fail late or silently destroy an input.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

/// `--force` for verbs that write a file.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct Overwrite {
    /// Write the output even when it is one of the inputs (the input is replaced, once the
    /// output is complete).
    #[arg(long)]
    pub force: bool,
}

/// Checks that `output` can be written and is none of `inputs` (unless `force`); says on
/// stderr when it is a symbolic link, whose target is what gets replaced.
///
/// # Errors
/// When the output is a folder, its folder is missing or does not take new files, or it is
/// the same file as an input and `force` is off.
pub fn check_output(output: &Path, inputs: &[&Path], force: bool) -> anyhow::Result<()> {
    let target = octosurf::io::resolve_link(output);
    if target != output {
        super::bars::note(&format!(
            "octosurf: {} is a symbolic link: writing to its target {}",
            output.display(),
            target.display()
        ));
    }
    if target.is_dir() {
        bail!(
            "the output {} is a folder; give a file name",
            output.display()
        );
    }
    check_folder(&target)?;
    if force {
        return Ok(());
    }
    for input in inputs {
        if same_file(&target, input) {
            bail!(
                "the output {} is the input {}: writing it would replace the input; \
                 give another output, or --force to replace the input",
                output.display(),
                input.display()
            );
        }
    }
    Ok(())
}

/// Checks that every input of a job (`ingest`, `reconstruct`) can be opened for reading:
/// it exists and is not a folder. `synthetic:` names (test clouds made on the fly) are no
/// files and pass.
///
/// # Errors
/// Naming the first input that is missing, unreadable or a folder.
pub fn check_inputs(inputs: &[&Path]) -> anyhow::Result<()> {
    for input in inputs {
        if input.to_string_lossy().starts_with("synthetic:") {
            continue;
        }
        if input.is_dir() {
            bail!(
                "the input {} is a folder; give a point file",
                input.display()
            );
        }
        std::fs::metadata(input)
            .with_context(|| format!("cannot read the input {}", input.display()))?;
    }
    Ok(())
}

/// The folder of `path` must exist and take a new file (checked by making one).
fn check_folder(path: &Path) -> anyhow::Result<()> {
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !folder.is_dir() {
        bail!(
            "cannot write {}: the folder {} does not exist",
            path.display(),
            folder.display()
        );
    }
    tempfile::Builder::new()
        .prefix(".octosurf-write-check")
        .tempfile_in(&folder)
        .with_context(|| {
            format!(
                "cannot write {}: the folder {} does not take new files",
                path.display(),
                folder.display()
            )
        })?;
    Ok(())
}

/// Reports an empty result (a mesh without triangles, a cloud without points) on stderr,
/// whatever `--quiet`, and gives its exit code (3, see `cli::exit`); the file is written.
pub fn empty_result(output: &Path, why: &str) -> std::process::ExitCode {
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "octosurf: the result written to {} is empty: {why}",
        output.display()
    );
    std::process::ExitCode::from(super::exit::EMPTY_RESULT)
}

/// Checks that every level lies within `values`' range (finite values only): a level
/// outside it has no contour or surface, and says so naming `source`.
///
/// # Errors
/// When a level is outside the range, or there are no finite values.
pub fn check_levels(
    levels: &[f64],
    values: impl Iterator<Item = f64>,
    source: &Path,
) -> anyhow::Result<()> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        bail!("{} holds no finite value to contour", source.display());
    }
    for &level in levels {
        if !(lo..=hi).contains(&level) {
            bail!(
                "--level {level} is outside the values of {} ({lo} to {hi}): there is nothing \
                 to contour at it",
                source.display()
            );
        }
    }
    Ok(())
}

/// True when `a` and `b` name one existing file (same device and inode, links followed).
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_a_link_to_it_a_missing_folder_and_a_folder_are_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("in.ply");
        std::fs::write(&input, "x").expect("write");
        let link = dir.path().join("link.ply");
        std::os::unix::fs::symlink(&input, &link).expect("symlink");
        let other = dir.path().join("out.ply");
        assert!(check_output(&other, &[&input], false).is_ok());
        for refused in [
            input.clone(),
            link.clone(),
            dir.path().join("missing/out.ply"),
            dir.path().to_path_buf(),
        ] {
            assert!(
                check_output(&refused, &[&input], false).is_err(),
                "{}",
                refused.display()
            );
        }
        assert!(check_output(&input, &[&input], true).is_ok());
        assert!(check_output(&link, &[&input], true).is_ok());
    }

    #[test]
    fn missing_inputs_and_folders_are_refused_naming_them() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("in.ply");
        std::fs::write(&input, "x").expect("write");
        let synthetic = Path::new("synthetic:sphere:10");
        assert!(check_inputs(&[&input, synthetic]).is_ok());
        let missing = dir.path().join("missing.ply");
        let said = format!("{:#}", check_inputs(&[&input, &missing]).unwrap_err());
        assert!(
            said.contains("cannot read the input") && said.contains("missing.ply"),
            "{said}"
        );
        let said = format!("{:#}", check_inputs(&[dir.path()]).unwrap_err());
        assert!(said.contains("is a folder"), "{said}");
    }
}
