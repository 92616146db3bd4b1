//! Progress of long steps as typed events for one observer: the command line draws its bars
//! from them, the Python package hands them to a callback, a library caller installs its
//! own [`Observer`] (or a closure). Library code never draws or prints.
//!
//! A stage of the pipeline is announced by [`stage`] (an [`Event::StageStarted`], and
//! [`Event::StageFinished`] when its guard drops); inside it, each pass over units of work is
//! a [`Task`] ([`task`]) that reports [`Event::TaskStarted`], then [`Event::TaskProgress`]
//! and [`Event::TaskMessage`] as it goes, and [`Event::TaskFinished`]. Tasks may advance from
//! many threads at once. Without an observer (the default) the events cost an atomic add.
//!
//! The observer is process-wide, like the `log` facade's logger ([`set_observer`]), or
//! scoped to one thread for a while ([`observe`], what `Job::with_observer` uses): the stages
//! and tasks started on that thread report to it, whichever threads then advance them.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, RwLock};

use serde::Serialize;

/// The pipeline's stages, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Estimating normals for inputs without them (a companion cloud per input).
    Normals,
    /// Streaming the points into the octree store.
    Ingest,
    /// The screened Poisson solve, level by level.
    Solve,
    /// Contouring the chunks.
    Extract,
    /// The component tasks of trimming and small-component removal, chunk by chunk.
    Components,
    /// Streaming the chunk files into the output mesh.
    Assembly,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; 6] = [
        Stage::Normals,
        Stage::Ingest,
        Stage::Solve,
        Stage::Extract,
        Stage::Components,
        Stage::Assembly,
    ];

    /// The stage's name (`normals`, `ingest`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Normals => "normals",
            Stage::Ingest => "ingest",
            Stage::Solve => "solve",
            Stage::Extract => "extract",
            Stage::Components => "components",
            Stage::Assembly => "assembly",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What an observer hears.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event<'a> {
    /// A stage of the pipeline began.
    StageStarted(Stage),
    /// A stage ended (its work done, or found done).
    StageFinished(Stage),
    /// A task began: `name` says what it does (`scan`, `merge`, `solve`, `contour`, ...),
    /// over `total` units when known.
    TaskStarted {
        /// The task's number, unique in the process.
        id: u64,
        /// What it does.
        name: &'a str,
        /// Units in all, when known.
        total: Option<u64>,
    },
    /// A task advanced.
    TaskProgress {
        /// The task.
        id: u64,
        /// Units done.
        done: u64,
        /// Units in all, when known (it may grow).
        total: Option<u64>,
    },
    /// A task says where it is, in words (`level 7 (1.2M nodes)`).
    TaskMessage {
        /// The task.
        id: u64,
        /// The words.
        message: &'a str,
    },
    /// A task ended.
    TaskFinished {
        /// The task.
        id: u64,
    },
}

/// Hears the events of every task started while it is installed.
pub trait Observer: Send + Sync {
    /// One event (from any thread).
    fn event(&self, event: &Event<'_>);
}

impl<F: Fn(&Event<'_>) + Send + Sync> Observer for F {
    fn event(&self, event: &Event<'_>) {
        self(event);
    }
}

static OBSERVER: RwLock<Option<Arc<dyn Observer>>> = RwLock::new(None);
static NEXT_TASK: AtomicU64 = AtomicU64::new(1);

thread_local! {
    /// The observer of the stages and tasks started on this thread ([`observe`]).
    static SCOPED: std::cell::RefCell<Option<Arc<dyn Observer>>> =
        const { std::cell::RefCell::new(None) };
}

/// Installs `observer` for the stages and tasks started from now on, on any thread without
/// a scoped one (`None`: none).
pub fn set_observer(observer: Option<Arc<dyn Observer>>) {
    // A panic while the lock was held cannot leave the option half-written.
    *OBSERVER.write().unwrap_or_else(|e| e.into_inner()) = observer;
}

/// Makes `observer` (when `Some`) hear the stages and tasks this thread starts until the
/// guard drops; the one before comes back then.
///
/// ```
/// use std::sync::{Arc, Mutex};
/// use octosurf::progress::{self, Event, Observer, Stage};
///
/// # fn main() -> octosurf::Result<()> {
/// let finished = Arc::new(Mutex::new(Vec::new()));
/// let heard = finished.clone();
/// let observer: Arc<dyn Observer> = Arc::new(move |event: &Event<'_>| {
///     if let Event::StageFinished(stage) = event {
///         heard.lock().expect("not poisoned").push(*stage);
///     }
/// });
/// let _observed = progress::observe(Some(observer));
/// let dir = tempfile::tempdir().expect("a temporary folder");
/// let job = octosurf::Job::create(&dir.path().join("job"))?;
/// job.ingest(&["synthetic:sphere:2000".into()], 4, &Default::default())?;
/// assert_eq!(*finished.lock().expect("not poisoned"), [Stage::Ingest]);
/// # Ok(())
/// # }
/// ```
pub fn observe(observer: Option<Arc<dyn Observer>>) -> ObserveGuard {
    let before = observer.map(|o| SCOPED.with(|s| s.borrow_mut().replace(o)));
    ObserveGuard { before }
}

/// Restores the thread's observer before [`observe`] when dropped.
pub struct ObserveGuard {
    /// `None`: nothing was changed; `Some(before)`: put `before` back.
    before: Option<Option<Arc<dyn Observer>>>,
}

impl Drop for ObserveGuard {
    fn drop(&mut self) {
        if let Some(before) = self.before.take() {
            SCOPED.with(|s| *s.borrow_mut() = before);
        }
    }
}

fn observer() -> Option<Arc<dyn Observer>> {
    SCOPED
        .with(|s| s.borrow().clone())
        .or_else(|| OBSERVER.read().unwrap_or_else(|e| e.into_inner()).clone())
}

/// Announces `stage`: [`Event::StageStarted`] now, [`Event::StageFinished`] when the guard
/// drops.
pub fn stage(stage: Stage) -> StageGuard {
    let observer = observer();
    if let Some(o) = &observer {
        o.event(&Event::StageStarted(stage));
    }
    StageGuard { stage, observer }
}

/// A stage being run (see [`stage`]).
pub struct StageGuard {
    stage: Stage,
    observer: Option<Arc<dyn Observer>>,
}

impl Drop for StageGuard {
    fn drop(&mut self) {
        if let Some(o) = &self.observer {
            o.event(&Event::StageFinished(self.stage));
        }
    }
}

/// Unknown total.
const UNKNOWN: u64 = u64::MAX;

/// A pass over units of work, reporting to the observer installed when it started.
pub struct Task {
    id: u64,
    observer: Option<Arc<dyn Observer>>,
    done: AtomicU64,
    total: AtomicU64,
    finished: AtomicBool,
}

impl std::fmt::Debug for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Task")
            .field("id", &self.id)
            .field("done", &self.position())
            .finish_non_exhaustive()
    }
}

/// Starts a task named `name` over `total` units (`None`: unknown).
pub fn task(name: &str, total: Option<u64>) -> Task {
    let id = NEXT_TASK.fetch_add(1, Ordering::Relaxed);
    let observer = observer();
    if let Some(o) = &observer {
        o.event(&Event::TaskStarted { id, name, total });
    }
    Task {
        id,
        observer,
        done: AtomicU64::new(0),
        total: AtomicU64::new(total.unwrap_or(UNKNOWN)),
        finished: AtomicBool::new(false),
    }
}

/// A task over `total` units named `what` (the bars' old name for [`task`]).
pub fn bar(total: u64, what: &str) -> Task {
    task(what, Some(total))
}

/// A task of unknown length named `what`.
pub fn spinner(what: &str) -> Task {
    task(what, None)
}

impl Task {
    /// The task's number.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Units done so far.
    pub fn position(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }

    fn total(&self) -> Option<u64> {
        Some(self.total.load(Ordering::Relaxed)).filter(|&t| t != UNKNOWN)
    }

    fn report(&self, done: u64) {
        if let Some(o) = &self.observer {
            o.event(&Event::TaskProgress {
                id: self.id,
                done,
                total: self.total(),
            });
        }
    }

    /// Adds `n` units done.
    pub fn inc(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        self.report(done);
    }

    /// Sets the units done.
    pub fn set_position(&self, done: u64) {
        self.done.store(done, Ordering::Relaxed);
        self.report(done);
    }

    /// Sets the units in all.
    pub fn set_length(&self, total: u64) {
        self.total.store(total, Ordering::Relaxed);
        self.report(self.position());
    }

    /// Says where the task is, in words.
    pub fn set_message(&self, message: impl AsRef<str>) {
        if let Some(o) = &self.observer {
            o.event(&Event::TaskMessage {
                id: self.id,
                message: message.as_ref(),
            });
        }
    }

    /// Ends the task (also done when it drops).
    pub fn finish(&self) {
        if !self.finished.swap(true, Ordering::Relaxed) {
            if let Some(o) = &self.observer {
                o.event(&Event::TaskFinished { id: self.id });
            }
        }
    }

    /// Ends the task (the bars' old name for [`Task::finish`]).
    pub fn finish_and_clear(&self) {
        self.finish();
    }
}

impl Drop for Task {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// The words an observer heard (task progress left out).
    fn recorder() -> (Arc<Mutex<Vec<String>>>, Arc<dyn Observer>) {
        let heard: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = Arc::clone(&heard);
        let observer = Arc::new(move |e: &Event<'_>| {
            let line = match e {
                Event::StageStarted(s) => format!("start {s}"),
                Event::StageFinished(s) => format!("end {s}"),
                Event::TaskStarted { name, total, .. } => format!("task {name} {total:?}"),
                Event::TaskProgress { done, .. } => format!("at {done}"),
                Event::TaskMessage { message, .. } => format!("says {message}"),
                Event::TaskFinished { .. } => "task done".into(),
            };
            sink.lock().expect("lock").push(line);
        });
        (heard, observer)
    }

    #[test]
    fn a_scoped_observer_hears_its_thread_s_stages_and_tasks_advanced_anywhere() {
        let (heard, observer) = recorder();
        {
            let _guard = observe(Some(observer));
            let _stage = stage(Stage::Solve);
            let t = task("levels", Some(1000));
            std::thread::scope(|s| {
                for _ in 0..4 {
                    s.spawn(|| (0..250).for_each(|_| t.inc(1)));
                }
            });
            assert_eq!(t.position(), 1000);
            t.set_message("level 3");
        }
        let unheard = task("after the guard", None);
        unheard.inc(5);
        drop(unheard);
        let heard = heard.lock().expect("lock");
        let words: Vec<&str> = heard
            .iter()
            .map(String::as_str)
            .filter(|w| !w.starts_with("at "))
            .collect();
        assert_eq!(
            words,
            [
                "start solve",
                "task levels Some(1000)",
                "says level 3",
                "task done",
                "end solve"
            ]
        );
        assert_eq!(heard.iter().filter(|w| w.starts_with("at ")).count(), 1000);
        assert!(heard.contains(&"at 1000".to_string()));
    }

    #[test]
    fn the_process_wide_observer_hears_threads_without_a_scoped_one() {
        let (heard, observer) = recorder();
        set_observer(Some(observer));
        let name = "a task only this test starts";
        std::thread::spawn(move || task(name, Some(2)).inc(2))
            .join()
            .expect("thread");
        set_observer(None);
        let heard = heard.lock().expect("lock");
        assert!(heard.contains(&format!("task {name} Some(2)")), "{heard:?}");
    }
}
