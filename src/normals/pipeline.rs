//! Normals for the pipeline's inputs: before ingest, each input without normals (or every
//! input, when asked) gets a companion cloud with estimated (or reoriented) normals in
//! `JOB/normals/input-NNN.ply` (`input-NNN-reoriented.ply` for `reorient`), written by
//! write-then-rename, and ingest reads that instead. `JOB/normals/state.bin` (the job's one
//! state format, `job::state`) lists the inputs, which of them get a companion and which
//! companions are done, replaced after each: what `octosurf info` reports of this stage. Each input is estimated on its own, so
//! its companion keeps all its properties (the chunked estimator keeps positions only for
//! several inputs of different schemas, which this path never gives it). A companion's
//! `confidence` (the plane fit's) is what ingest's `--confidence auto` weighs its points by.
//!
//! Each input is oriented toward its sensor when one is known, in this order: the viewpoint
//! given for it (`PrepareOptions::viewpoints`), per-point sensor positions in the file (the
//! properties of `orient::SENSOR_PREFIXES`), a PCD header's `VIEWPOINT` other than the default
//! origin; otherwise by MST propagation. `sensor_for` says which applies.
//!
//! Beside each companion, `input-NNN.state` (`input-NNN-reoriented.state`) records what made it
//! (`CompanionRecord`): a format version, the input's identity (path, size, time, sampled
//! hashes), k, the radius, the orientation with its viewpoint, whether directions were kept,
//! and for MST orientation the memory budget (which sets the chunks whose flips are decided
//! together; estimated directions and sensor orientations do not depend on it). A companion is
//! reused only when its record equals what is asked now, so a rerun (or a resumed run) neither
//! estimates again nor changes what ingest sees; otherwise (other options, a changed input, no
//! record) it is estimated again and `Estimated::redone` says why. `--force` discards them
//! all. The record is written after the companion and removed before a companion is redone,
//! so a companion is never taken for one made with other options.

use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::core::PointSchema;
use crate::error::{Error, Result};
use crate::io::{self, pcd::PcdReader, Format};
use crate::job::layout::companion_record;
use crate::job::state::StateKind;
use crate::job::{InputIdentity, JobDir};
use crate::normals::{estimate_to_file, sensor_columns, ChunkedParams, NormalParams, Orientation};

/// What to do with the inputs' normals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalsMode {
    /// Keep normals where an input has them, estimate them where it has none.
    #[default]
    Auto,
    /// Estimate (and orient) normals for every input, ignoring any it carries.
    Estimate,
    /// Use the inputs' normals; an input without them is refused by ingest.
    Keep,
    /// Keep the directions of the inputs' normals but re-decide their signs (sensor when
    /// known, else MST); inputs without normals are estimated as in `Auto`.
    Reorient,
}

/// Options of `prepare_inputs`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PrepareOptions {
    /// Keep, estimate or reorient.
    pub mode: NormalsMode,
    /// The plane fits.
    pub normals: NormalParams,
    /// Sensor positions: none, one for every input, or one per input in order.
    pub viewpoints: Vec<DVec3>,
    /// Memory budget of the estimator.
    pub memory: u64,
    /// Discard existing companions.
    pub force: bool,
}

/// An input that was given estimated normals.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimated {
    /// The input as given.
    pub input: PathBuf,
    /// Its companion with estimated normals.
    pub companion: PathBuf,
    /// False when the companion was already there from an earlier run.
    pub computed_now: bool,
    /// True when the input's directions were kept and only their signs decided.
    pub reoriented: bool,
    /// How the normals were oriented.
    pub orientation: Orientation,
    /// Why an existing companion was estimated again (what differs from its record), if it was.
    pub redone: Option<String>,
}

/// Version of `CompanionRecord`; raised whenever what a companion holds for given options
/// changes (then every older companion is redone). 2: the record in the job's one state
/// format.
pub const COMPANION_FORMAT: u32 = 2;

/// A companion's record (`job::state`).
const COMPANION_KIND: StateKind = StateKind {
    magic: *b"OCTNORM\0",
    version: COMPANION_FORMAT,
    what: "normals companion record",
};

/// The normals stage's record (`job::state`).
pub const NORMALS_KIND: StateKind = StateKind {
    magic: *b"OCTNRMST",
    version: 1,
    what: "normals state",
};

/// What `JOB/normals/state.bin` records: the stage's units, one per input.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NormalsState {
    /// The inputs, in order.
    pub inputs: Vec<NormalsUnit>,
}

/// One input of the normals stage.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NormalsUnit {
    /// The input as given.
    pub input: String,
    /// Its companion, when it gets one (`None`: ingest reads the input itself).
    pub companion: Option<String>,
    /// The companion is written and recorded.
    pub done: bool,
}

impl NormalsState {
    /// The state saved in `job`, if there is a readable one.
    pub fn load(job: &Path) -> Option<NormalsState> {
        NORMALS_KIND.read_ok(&JobDir::new(job).normals_state())
    }

    fn save(&self, job: &Path) -> Result<()> {
        NORMALS_KIND.write(&JobDir::new(job).normals_state(), self, false)
    }
}

/// What made a companion: everything its bytes depend on. Numbers that must compare exactly
/// (radius, viewpoint) are kept as Rust's shortest round-trip text of the `f64`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompanionRecord {
    /// The record's version (`COMPANION_FORMAT`).
    pub format: u32,
    /// The input the companion was made from.
    pub input: InputIdentity,
    /// Neighbours per plane fit.
    pub k: usize,
    /// The neighbour radius, as the shortest round-trip text of the `f64`.
    pub radius: Option<String>,
    /// `mst`, `none`, `sensors`, `viewpoint X,Y,Z` or `direction X,Y,Z`.
    pub orientation: String,
    /// The input's directions were kept and only their signs decided.
    pub reoriented: bool,
    /// The memory budget, for MST orientation only.
    pub memory: Option<u64>,
}

impl CompanionRecord {
    /// The record of a companion of `input` made now with these options.
    ///
    /// # Errors
    /// An input whose identity cannot be read.
    pub fn new(
        input: &Path,
        options: &PrepareOptions,
        orientation: &Orientation,
        reoriented: bool,
    ) -> Result<CompanionRecord> {
        let point = |v: DVec3| format!("{:?},{:?},{:?}", v.x, v.y, v.z);
        Ok(CompanionRecord {
            format: COMPANION_FORMAT,
            input: InputIdentity::of_file(input)?,
            k: options.normals.k,
            radius: options.normals.radius.map(|r| format!("{r:?}")),
            orientation: match orientation {
                Orientation::Mst => "mst".into(),
                Orientation::None => "none".into(),
                Orientation::Sensors => "sensors".into(),
                Orientation::Viewpoint(v) => format!("viewpoint {}", point(*v)),
                Orientation::Direction(d) => format!("direction {}", point(*d)),
            },
            reoriented,
            memory: (*orientation == Orientation::Mst).then_some(options.memory),
        })
    }

    /// The record beside `companion`, `None` when there is none or it cannot be read as one
    /// (a record from another version is read, and then differs by `format`).
    pub fn load(companion: &Path) -> Option<CompanionRecord> {
        COMPANION_KIND.read_ok(&companion_record(companion))
    }

    /// Writes the record beside `companion` (write-then-rename).
    ///
    /// # Errors
    /// I/O errors, naming the record's path.
    pub fn save(&self, companion: &Path) -> Result<()> {
        COMPANION_KIND.write(&companion_record(companion), self, true)
    }

    /// What differs between `self` (recorded) and `now`, in words, or `None` when equal.
    pub fn difference(&self, now: &CompanionRecord) -> Option<String> {
        if self.format != now.format {
            return Some(format!("record format {} -> {}", self.format, now.format));
        }
        if let Some(change) = self.input.difference(&now.input) {
            return Some(change);
        }
        let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "none".into());
        if self.k != now.k {
            return Some(format!("k {} -> {}", self.k, now.k));
        }
        if self.radius != now.radius {
            return Some(format!(
                "radius {} -> {}",
                show(&self.radius),
                show(&now.radius)
            ));
        }
        if self.orientation != now.orientation {
            return Some(format!(
                "orientation {} -> {}",
                self.orientation, now.orientation
            ));
        }
        if self.reoriented != now.reoriented {
            return Some(format!(
                "kept directions {} -> {}",
                self.reoriented, now.reoriented
            ));
        }
        if self.memory != now.memory {
            let show = |m: Option<u64>| m.map_or("none".into(), crate::memory::format_size);
            return Some(format!(
                "memory budget {} -> {}",
                show(self.memory),
                show(now.memory)
            ));
        }
        None
    }
}

/// Returns the paths ingest should read, estimating companions under `job/normals/` as
/// `options.mode` says. Names that are not files (`synthetic:...`) pass through unchanged.
///
/// # Errors
/// `Error::InvalidArgument` when the number of viewpoints is neither 0, 1 nor the number of
/// inputs; unreadable inputs (naming the file) and the estimator's errors.
pub fn prepare_inputs(
    inputs: &[PathBuf],
    job: &Path,
    options: &PrepareOptions,
) -> Result<(Vec<PathBuf>, Vec<Estimated>)> {
    prepare(inputs, job, options, None)
}

/// The normals stage as a cluster task (an ingest scan task's, `ingest::tasks`): every
/// input's path as [`prepare_inputs`] gives it (the companion for an input that gets one),
/// with the companions of the inputs `I` with `I mod N = K` (`own = (K, N)`; `None`: no
/// input) made where they are missing or were made otherwise, each written then renamed.
/// Tasks of different inputs may run at once: this writes no `normals/state.bin` (the
/// stage's record, which the finish's [`prepare_inputs`] writes) and discards nothing.
///
/// # Errors
/// As [`prepare_inputs`]; `Error::InvalidArgument` with `options.force`.
pub fn prepare_inputs_task(
    inputs: &[PathBuf],
    job: &Path,
    options: &PrepareOptions,
    own: Option<(u64, u64)>,
) -> Result<(Vec<PathBuf>, Vec<Estimated>)> {
    if options.force {
        return Err(Error::InvalidArgument(
            "the normals of a task cannot discard the companions (force)".into(),
        ));
    }
    let own = own.unwrap_or((0, 0));
    prepare(
        inputs,
        job,
        options,
        Some(&|i| own.1 > 0 && i as u64 % own.1 == own.0),
    )
}

/// [`prepare_inputs`], or a task's part of it when `task` says which inputs it makes.
fn prepare(
    inputs: &[PathBuf],
    job: &Path,
    options: &PrepareOptions,
    task: Option<&dyn Fn(usize) -> bool>,
) -> Result<(Vec<PathBuf>, Vec<Estimated>)> {
    let viewpoints = &options.viewpoints;
    if viewpoints.len() > 1 && viewpoints.len() != inputs.len() {
        return Err(Error::InvalidArgument(format!(
            "{} viewpoints for {} inputs: give one for all inputs or one per input, in order",
            viewpoints.len(),
            inputs.len()
        )));
    }
    let job_dir = JobDir::new(job);
    let dir = job_dir.normals_dir();
    if options.force && dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }
    let plans = inputs
        .iter()
        .enumerate()
        .map(|(index, input)| plan_input(&job_dir, index, input, options))
        .collect::<Result<Vec<_>>>()?;
    let mut state = NormalsState {
        inputs: inputs
            .iter()
            .zip(&plans)
            .map(|(input, plan)| NormalsUnit {
                input: input.display().to_string(),
                companion: plan.as_ref().map(|p| p.companion.display().to_string()),
                done: plan.as_ref().map_or(true, |p| !p.computed_now()),
            })
            .collect(),
    };
    if plans.iter().any(Option::is_some) {
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        if task.is_none() {
            state.save(job)?;
        }
    }
    let mut paths = Vec::with_capacity(inputs.len());
    let mut estimated = Vec::new();
    for (index, (input, plan)) in inputs.iter().zip(plans).enumerate() {
        let Some(plan) = plan else {
            paths.push(input.clone());
            continue;
        };
        let mine = task.map_or(true, |own| own(index));
        let computed_now = plan.computed_now() && mine;
        if computed_now {
            let old_record = companion_record(&plan.companion);
            match std::fs::remove_file(&old_record) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(Error::io(&old_record, e)),
            }
            let params = ChunkedParams {
                normals: options.normals,
                orientation: plan.orientation.clone(),
                memory: options.memory,
                workdir: Some(dir.clone()),
                keep_directions: plan.reoriented,
            };
            estimate_to_file(
                std::slice::from_ref(input),
                &params,
                &plan.companion,
                &io::WriteOptions::default(),
            )?;
            plan.record.save(&plan.companion)?;
            state.inputs[index].done = true;
            if task.is_none() {
                state.save(job)?;
            }
        }
        if !mine {
            // Another task's input: its companion once made; before, the input itself (its
            // scan task records the companion; this task only needs a readable identity).
            paths.push(if plan.exists {
                plan.companion
            } else {
                input.clone()
            });
            continue;
        }
        paths.push(plan.companion.clone());
        estimated.push(Estimated {
            input: input.clone(),
            companion: plan.companion,
            computed_now,
            reoriented: plan.reoriented,
            orientation: plan.orientation,
            redone: plan.redone,
        });
    }
    Ok((paths, estimated))
}

/// What the normals stage does with one input that gets a companion.
struct Plan {
    companion: PathBuf,
    reoriented: bool,
    orientation: Orientation,
    record: CompanionRecord,
    /// Why an existing companion is made again, if it is.
    redone: Option<String>,
    exists: bool,
}

impl Plan {
    fn computed_now(&self) -> bool {
        self.redone.is_some() || !self.exists
    }
}

/// The plan for input `index` (`None`: ingest reads it as it is).
fn plan_input(
    job: &JobDir,
    index: usize,
    input: &Path,
    options: &PrepareOptions,
) -> Result<Option<Plan>> {
    if options.mode == NormalsMode::Keep || !input.is_file() {
        return Ok(None);
    }
    let schema = io::open_points(input)?.schema().clone();
    let has_normals = schema.has_normals();
    if options.mode == NormalsMode::Auto && has_normals {
        return Ok(None);
    }
    let reoriented = options.mode == NormalsMode::Reorient && has_normals;
    let companion = job.normals_companion(index, reoriented);
    let viewpoints = &options.viewpoints;
    let given = viewpoints.get(index).or(viewpoints.first()).copied();
    let orientation = sensor_for(input, &schema, given)?;
    let record = CompanionRecord::new(input, options, &orientation, reoriented)?;
    let exists = companion.is_file();
    let redone = if exists {
        match CompanionRecord::load(&companion) {
            Some(was) => was.difference(&record),
            None => Some("no record of the options it was made with".into()),
        }
    } else {
        None
    };
    Ok(Some(Plan {
        companion,
        reoriented,
        orientation,
        record,
        redone,
        exists,
    }))
}

/// How the cloud `input` (of `schema`) is best oriented: toward `given` when set, else toward
/// its per-point sensor positions, else toward its file's viewpoint, else by MST.
///
/// # Errors
/// A PCD header that cannot be read.
pub fn sensor_for(input: &Path, schema: &PointSchema, given: Option<DVec3>) -> Result<Orientation> {
    if let Some(v) = given {
        return Ok(Orientation::Viewpoint(v));
    }
    if sensor_columns(schema.extras.iter().map(|(name, _)| name.as_str())).is_some() {
        return Ok(Orientation::Sensors);
    }
    Ok(file_viewpoint(input)?
        .filter(|v| *v != DVec3::ZERO)
        .map_or(Orientation::Mst, Orientation::Viewpoint))
}

/// The sensor position a file's header records: a PCD file's `VIEWPOINT` translation (which
/// is the origin when the writer did not know it). `None` for other formats.
///
/// # Errors
/// A PCD header that cannot be read.
pub fn file_viewpoint(input: &Path) -> Result<Option<DVec3>> {
    if Format::from_path(input).ok() != Some(Format::Pcd) {
        return Ok(None);
    }
    let reader = PcdReader::open(input)?;
    Ok(reader.viewpoint().map(|(t, _)| DVec3::from_array(t)))
}
