//! A plan as Slurm batch scripts in `JOB/slurm/`: one script per stage (`NN-NAME.sbatch`,
//! an array job for a stage of tasks), all `--requeue`, with the per-task memory asked, and
//! `submit.sbatch`, which submits them as one chain: each stage with
//! `--dependency=afterok` on every task of the stage before, named one by one (Slurm marks
//! a dependency on a whole array as never satisfied once one task was cancelled, even when
//! that task then succeeds after a requeue; a dependency on each task waits for the
//! requeued run). The job ids go to `JOB/slurm/jobs.txt`, the logs to `JOB/slurm/logs/`.
//!
//! A task that is cancelled (`scancel JOBID_K`) or killed by a signal (out of memory, a node
//! lost) requeues itself (`scontrol requeue`), at most `MAX_REQUEUES` times, unless
//! `JOB/slurm/stop` exists (touch it before cancelling the whole run); its rerun writes
//! the same bytes. A task that fails with an error is not run again: the error stays.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::plan::{shell_quote, Plan, PlanStage, TASK};

/// Times a cancelled or killed task requeues itself.
pub const MAX_REQUEUES: u32 = 3;

/// What every batch script asks of the scheduler.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SlurmOptions {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` (Slurm's formats: `MM`, `HH:MM:SS`, `D-HH`, …).
    pub time: Option<String>,
    /// `--mem` of every task, in bytes (rounded up to MiB).
    pub mem: u64,
    /// `--account`.
    pub account: Option<String>,
}

impl SlurmOptions {
    /// Refuses values that would not stay one word of an `#SBATCH` line.
    ///
    /// # Errors
    /// `Error::InvalidArgument` naming the option.
    pub fn check(&self) -> Result<()> {
        for (name, value) in [
            ("--partition", &self.partition),
            ("--time", &self.time),
            ("--account", &self.account),
        ] {
            if let Some(v) = value {
                let bad = v.is_empty()
                    || !v
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_.:,+@".contains(c));
                if bad {
                    return Err(Error::InvalidArgument(format!(
                        "{name} {v:?}: only letters, digits and - _ . : , + @ are allowed"
                    )));
                }
            }
        }
        if self.mem == 0 {
            return Err(Error::InvalidArgument("--mem must be above 0".into()));
        }
        Ok(())
    }

    fn directives(&self) -> String {
        let mut out = format!("#SBATCH --mem={}M\n", self.mem.div_ceil(1 << 20));
        for (name, value) in [
            ("partition", &self.partition),
            ("time", &self.time),
            ("account", &self.account),
        ] {
            if let Some(v) = value {
                out.push_str(&format!("#SBATCH --{name}={v}\n"));
            }
        }
        out
    }
}

/// The script file of stage `index` (from 0).
pub fn stage_file(index: usize, stage: &PlanStage) -> String {
    format!("{:02}-{}.sbatch", index + 1, stage.name)
}

/// The script that submits the chain.
pub const SUBMIT_FILE: &str = "submit.sbatch";

/// Every file of the plan's Slurm scripts: (file name in `JOB/slurm/`, contents).
pub fn scripts(plan: &Plan, options: &SlurmOptions) -> Vec<(String, String)> {
    let dir = plan.slurm_dir();
    let mut files: Vec<(String, String)> = plan
        .stages
        .iter()
        .enumerate()
        .map(|(i, stage)| (stage_file(i, stage), stage_script(&dir, i, stage, options)))
        .collect();
    files.push((SUBMIT_FILE.to_string(), submit_script(plan, options)));
    files
}

/// Writes the scripts into `JOB/slurm/` (each atomically; scripts of an earlier plan
/// removed) and returns the command that submits the chain.
///
/// # Errors
/// `Error::InvalidArgument` for options `SlurmOptions::check` refuses; `Error::Io` when the
/// folder or a file cannot be written.
pub fn write_scripts(plan: &Plan, options: &SlurmOptions) -> Result<String> {
    options.check()?;
    let dir = plan.slurm_dir();
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    remove_old_scripts(&dir)?;
    for (name, text) in scripts(plan, options) {
        let path = dir.join(&name);
        let mut file = AtomicFile::create(&path)?;
        file.write_all(text.as_bytes())?;
        file.commit()?;
        set_executable(&path)?;
    }
    Ok(format!(
        "sbatch {}",
        shell_quote(&dir.join(SUBMIT_FILE).display().to_string())
    ))
}

fn remove_old_scripts(dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(".sbatch") {
            let path = entry.path();
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

fn set_executable(path: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| Error::io(path, e))
}

/// The batch script of one stage.
fn stage_script(dir: &Path, index: usize, stage: &PlanStage, options: &SlurmOptions) -> String {
    let logs = dir.join("logs");
    let (array, log, self_id) = match stage.tasks {
        Some(n) => (
            format!("#SBATCH --array=0-{}\n", n.saturating_sub(1)),
            logs.join(format!("{}-%A_%a.out", stage.name)),
            "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}",
        ),
        None => (
            String::new(),
            logs.join(format!("{}-%j.out", stage.name)),
            "${SLURM_JOB_ID}",
        ),
    };
    let command: Vec<String> = stage
        .args
        .iter()
        .map(|a| {
            if a == TASK {
                "\"$task\"".to_string()
            } else {
                shell_quote(a)
            }
        })
        .collect();
    let stop = dir.join("stop");
    format!(
        "#!/bin/bash\n\
         # octosurf plan, stage {number}: {name}: {what}\n\
         #SBATCH --job-name=octosurf-{name}\n\
         {array}\
         #SBATCH --requeue\n\
         {directives}\
         #SBATCH --output={log}\n\
         #SBATCH --open-mode=append\n\
         set -u\n\
         task=${{SLURM_ARRAY_TASK_ID:-0}}\n\
         # Cancelled (scancel) or killed by a signal: run again, at most {max} times, unless\n\
         # {stop} exists (touch it before cancelling the whole run).\n\
         requeue() {{\n\
         \x20   if [ ! -e {stop_q} ] && [ \"${{SLURM_RESTART_COUNT:-0}}\" -lt {max} ]; then\n\
         \x20       echo \"octosurf plan: requeueing {self_id}\" >&2\n\
         \x20       scontrol requeue \"{self_id}\"\n\
         \x20   fi\n\
         }}\n\
         trap 'kill -TERM \"$child\" 2>/dev/null; wait \"$child\"; requeue; exit 143' TERM\n\
         echo \"octosurf plan: {name} task $task on $(hostname), restart ${{SLURM_RESTART_COUNT:-0}}\" >&2\n\
         {command} &\n\
         child=$!\n\
         wait \"$child\"\n\
         status=$?\n\
         if [ \"$status\" -gt 128 ]; then requeue; fi\n\
         exit \"$status\"\n",
        number = index + 1,
        name = stage.name,
        what = stage.what,
        directives = options.directives(),
        log = log.display(),
        max = MAX_REQUEUES,
        stop = stop.display(),
        stop_q = shell_quote(&stop.display().to_string()),
        command = command.join(" "),
    )
}

/// The script that submits every stage, each after all tasks of the one before.
fn submit_script(plan: &Plan, options: &SlurmOptions) -> String {
    let dir = plan.slurm_dir();
    let mut directives = String::from("#SBATCH --mem=64M\n#SBATCH --time=00:05:00\n");
    for (name, value) in [
        ("partition", &options.partition),
        ("account", &options.account),
    ] {
        if let Some(v) = value {
            directives.push_str(&format!("#SBATCH --{name}={v}\n"));
        }
    }
    let mut body = String::new();
    let mut previous: Option<(String, Option<u64>)> = None;
    for (i, stage) in plan.stages.iter().enumerate() {
        let var = format!("j{}", i + 1);
        let dependency = match &previous {
            None => String::new(),
            Some((prev, None)) => format!("--dependency=afterok:${prev} "),
            Some((prev, Some(n))) => format!(
                "--dependency=afterok:{} ",
                (0..*n)
                    .map(|k| format!("${{{prev}}}_{k}"))
                    .collect::<Vec<_>>()
                    .join(":")
            ),
        };
        body.push_str(&format!(
            "{var}=$(submit {dependency}{file})\n\
             echo \"{file} ${var} {tasks}\" >>\"$jobs.tmp\"\n",
            file = stage_file(i, stage),
            tasks = stage.tasks.unwrap_or(1),
        ));
        previous = Some((var, stage.tasks));
    }
    let last = format!("$j{}", plan.stages.len());
    format!(
        "#!/bin/bash\n\
         # octosurf plan: submits the {count} stages of job {job} as one chain, each after every\n\
         # task of the one before succeeded (run it with sbatch, or with bash on a login node).\n\
         #SBATCH --job-name=octosurf-submit\n\
         {directives}\
         #SBATCH --output={logs}/submit-%j.out\n\
         set -euo pipefail\n\
         cd {dir}\n\
         rm -f stop\n\
         jobs=jobs.txt\n\
         : >\"$jobs.tmp\"\n\
         submit() {{ local id; id=$(sbatch --parsable \"$@\"); echo \"${{id%%;*}}\"; }}\n\
         {body}\
         mv \"$jobs.tmp\" \"$jobs\"\n\
         echo \"octosurf plan: submitted {count} stages, the last is job {last}; ids in {dir_text}/jobs.txt\"\n",
        count = plan.stages.len(),
        job = plan.job.display(),
        logs = dir.join("logs").display(),
        dir = shell_quote(&dir.display().to_string()),
        dir_text = dir.display(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn plan() -> Plan {
        let stage = |name: &str, tasks| PlanStage {
            name: name.into(),
            what: "w".into(),
            tasks,
            args: vec!["octosurf".into(), "go".into(), TASK.into()],
        };
        Plan {
            job: PathBuf::from("/jobs/a b"),
            stages: vec![
                stage("one", Some(3)),
                stage("two", None),
                stage("three", Some(2)),
            ],
        }
    }

    #[test]
    fn the_chain_waits_for_every_task_of_the_stage_before() {
        let options = SlurmOptions {
            mem: 3 << 30,
            time: Some("01:00:00".into()),
            ..SlurmOptions::default()
        };
        let files = scripts(&plan(), &options);
        let names: Vec<&str> = files.iter().map(|f| f.0.as_str()).collect();
        assert_eq!(
            names,
            [
                "01-one.sbatch",
                "02-two.sbatch",
                "03-three.sbatch",
                "submit.sbatch"
            ]
        );
        let submit = &files[3].1;
        assert!(submit.contains("j1=$(submit 01-one.sbatch)"), "{submit}");
        assert!(
            submit.contains(
                "j2=$(submit --dependency=afterok:${j1}_0:${j1}_1:${j1}_2 02-two.sbatch)"
            ),
            "{submit}"
        );
        assert!(submit.contains("j3=$(submit --dependency=afterok:$j2 03-three.sbatch)"));
        assert!(submit.contains("cd '/jobs/a b/slurm'"));
        let first = &files[0].1;
        for line in [
            "#SBATCH --array=0-2",
            "#SBATCH --requeue",
            "#SBATCH --mem=3072M",
            "#SBATCH --time=01:00:00",
        ] {
            assert!(first.contains(line), "{line} in {first}");
        }
        assert!(first.contains("octosurf go \"$task\" &"));
        assert!(!files[1].1.contains("--array"));
    }

    #[test]
    fn options_that_would_break_a_directive_are_refused() {
        let options = SlurmOptions {
            mem: 1,
            partition: Some("a b".into()),
            ..SlurmOptions::default()
        };
        let err = options.check().expect_err("a space");
        assert!(err.to_string().contains("--partition"), "{err}");
    }
}
