//! Progress events to a Python callback: `progress(event)` with `event` a dict, from whichever
//! thread the library reports on (the GIL is taken for the call).
//!
//! `event["kind"]` is `stage_started` / `stage_finished` (with `stage`: `normals`, `ingest`,
//! `solve`, `extract`, ...), `task_started` (`task`, `name`, `total`), `task_progress`
//! (`task`, `name`, `done`, `total`), `task_message` (`task`, `name`, `message`) or
//! `task_finished` (`task`, `name`). A task's progress is passed on at most every
//! [`PROGRESS_INTERVAL`] and when it completes, so that a callback costs nothing measurable.
//! The first exception a callback raises stops the calls; the work goes on and the exception
//! is raised when it returns ([`Callback::raise`]).

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use octosurf::progress::{Event, Observer};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The shortest time between two progress calls of one task.
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);

/// What a running task looks like to the callback.
struct TaskState {
    name: String,
    last_call: Option<Instant>,
}

/// An event, owned, ready to become a dict once the GIL is held.
enum Record {
    Stage(&'static str, &'static str),
    Task(TaskRecord),
}

/// A task's event.
struct TaskRecord {
    kind: &'static str,
    id: u64,
    name: String,
    done: Option<u64>,
    total: Option<u64>,
    message: Option<String>,
}

/// A Python callable that hears the library's progress.
pub struct Callback {
    callback: Py<PyAny>,
    tasks: Mutex<HashMap<u64, TaskState>>,
    failed: AtomicBool,
    error: Mutex<Option<PyErr>>,
}

impl Callback {
    /// The observer for `callback` (`None`: no observer).
    pub fn new(callback: Option<Py<PyAny>>) -> Option<Arc<Callback>> {
        callback.map(|callback| {
            Arc::new(Callback {
                callback,
                tasks: Mutex::new(HashMap::new()),
                failed: AtomicBool::new(false),
                error: Mutex::new(None),
            })
        })
    }

    /// The exception the callback raised, if it did (`Ok` otherwise).
    pub fn raise(&self) -> PyResult<()> {
        match self.error.lock().unwrap_or_else(|e| e.into_inner()).take() {
            Some(error) => Err(error),
            None => Ok(()),
        }
    }

    /// The record to pass on for `event`, or `None` when it is throttled away.
    fn record(&self, event: &Event<'_>) -> Option<Record> {
        let mut tasks = self.tasks.lock().unwrap_or_else(|e| e.into_inner());
        let task = |kind, id, tasks: &HashMap<u64, TaskState>| TaskRecord {
            kind,
            id,
            name: tasks.get(&id).map(|t| t.name.clone()).unwrap_or_default(),
            done: None,
            total: None,
            message: None,
        };
        Some(match *event {
            Event::StageStarted(stage) => Record::Stage("stage_started", stage.name()),
            Event::StageFinished(stage) => Record::Stage("stage_finished", stage.name()),
            Event::TaskStarted { id, name, total } => {
                tasks.insert(
                    id,
                    TaskState {
                        name: name.to_string(),
                        last_call: None,
                    },
                );
                Record::Task(TaskRecord {
                    total,
                    ..task("task_started", id, &tasks)
                })
            }
            Event::TaskProgress { id, done, total } => {
                let state = tasks.get_mut(&id)?;
                let now = Instant::now();
                let complete = total == Some(done);
                if !complete
                    && state
                        .last_call
                        .is_some_and(|t| now.duration_since(t) < PROGRESS_INTERVAL)
                {
                    return None;
                }
                state.last_call = Some(now);
                Record::Task(TaskRecord {
                    done: Some(done),
                    total,
                    ..task("task_progress", id, &tasks)
                })
            }
            Event::TaskMessage { id, message } => Record::Task(TaskRecord {
                message: Some(message.to_string()),
                ..task("task_message", id, &tasks)
            }),
            Event::TaskFinished { id } => {
                let record = Record::Task(task("task_finished", id, &tasks));
                tasks.remove(&id);
                record
            }
        })
    }
}

impl Record {
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        match self {
            Record::Stage(kind, stage) => {
                dict.set_item("kind", kind)?;
                dict.set_item("stage", stage)?;
            }
            Record::Task(TaskRecord {
                kind,
                id,
                name,
                done,
                total,
                message,
            }) => {
                dict.set_item("kind", kind)?;
                dict.set_item("task", id)?;
                dict.set_item("name", name)?;
                if *kind == "task_started" || *kind == "task_progress" {
                    dict.set_item("total", total)?;
                }
                if let Some(done) = done {
                    dict.set_item("done", done)?;
                }
                if let Some(message) = message {
                    dict.set_item("message", message)?;
                }
            }
        }
        Ok(dict)
    }
}

impl Observer for Callback {
    fn event(&self, event: &Event<'_>) {
        if self.failed.load(Ordering::Relaxed) {
            return;
        }
        let Some(record) = self.record(event) else {
            return;
        };
        // No lock is held while Python runs: the callback may let other threads take the GIL.
        let outcome = Python::attach(|py| {
            let dict = record.to_dict(py)?;
            self.callback.call1(py, (dict,)).map(drop)
        });
        if let Err(error) = outcome {
            if !self.failed.swap(true, Ordering::Relaxed) {
                *self.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(error);
            }
        }
    }
}
