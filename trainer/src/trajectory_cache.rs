//! A directory of solved training trials, so that a second training run on the same problems
//! (another network size, other features, another α) skips the trajectory optimization.
//!
//! Each trial's result — its optimal trajectory and gains, or the error that made it fail — is
//! one JSON file (floats written and read back bit for bit), named by a hash of its **key**: the
//! trainer's version, the task's name and file hash, its model (every number of it), cost
//! weights, time step, horizon and posture reference, the solver's options, and the trial
//! itself. The whole key is stored in the file and compared on reading, so a hash collision or
//! a changed problem is a miss, never a wrong trajectory. The key is the problem, not the
//! optimizer's code: after changing the optimizer, use a fresh directory.
//!
//! A file that cannot be read or parsed is reported once (a warning naming it) and solved
//! again; writes go to a temporary file renamed into place, so an interrupted run leaves no
//! half-written entry. Decision 025 says why this exists and what it is keyed on.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::task::{Task, Trial};
use crate::trajopt::{Gains, Solution, SolverOptions};

/// Bumped when the entry layout changes (old entries then miss).
const FORMAT: u32 = 1;

/// A trial's result as the training pipeline keeps it.
pub type TrialResult = Result<(Solution, Gains), String>;

/// A directory of solved trials (of any tasks: the key names the task).
#[derive(Debug, Clone)]
pub struct TrajectoryCache {
    dir: PathBuf,
    counts: Arc<Counts>,
}

#[derive(Debug, Default)]
struct Counts {
    hits: AtomicUsize,
    misses: AtomicUsize,
}

/// How many lookups a cache answered and how many it had to solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CacheCounts {
    pub hits: usize,
    pub misses: usize,
}

#[derive(Serialize)]
struct Context<'a> {
    format: u32,
    trainer: &'static str,
    task: &'a str,
    file_hash: Option<&'a str>,
    /// Every number of the model (its `Debug` form, which prints floats exactly), hashed.
    model: String,
    weights: crate::task::CostWeights,
    h: f64,
    horizon: usize,
    posture: Option<Vec<f64>>,
    solver: String,
}

/// One file: the key (the task's part and the trial) and the result. Borrowed when written,
/// owned when read.
#[derive(Serialize, Deserialize)]
struct Entry<'a> {
    context: Cow<'a, str>,
    trial: Cow<'a, Trial>,
    result: Cow<'a, TrialResult>,
}

impl TrajectoryCache {
    /// The cache in `dir` (created if missing).
    pub fn open(dir: &Path) -> anyhow::Result<TrajectoryCache> {
        std::fs::create_dir_all(dir).map_err(|e| {
            anyhow::anyhow!("cannot create the trajectory cache {}: {e}", dir.display())
        })?;
        Ok(TrajectoryCache {
            dir: dir.to_path_buf(),
            counts: Arc::default(),
        })
    }

    /// The task's part of every key: what defines its trajectory problems, at the time of the
    /// lookup (JSON).
    fn context(task: &Task) -> anyhow::Result<String> {
        let model = format!("{:?}", task.model);
        let context = Context {
            format: FORMAT,
            trainer: env!("CARGO_PKG_VERSION"),
            task: &task.name,
            file_hash: task.file_hash.as_deref(),
            model: msgs::task_file::fnv1a_hex(&[model.as_bytes()]),
            weights: task.weights,
            h: task.h,
            horizon: task.horizon,
            posture: (task.weights.posture > 0.0).then(|| task.posture_reference()),
            solver: format!("{:?}", SolverOptions::default()),
        };
        Ok(serde_json::to_string(&context)?)
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Lookups answered from the directory and lookups solved, since it was opened.
    pub fn counts(&self) -> CacheCounts {
        CacheCounts {
            hits: self.counts.hits.load(Ordering::Relaxed),
            misses: self.counts.misses.load(Ordering::Relaxed),
        }
    }

    /// The task's part of the key and the file of `trial`.
    fn key(&self, task: &Task, trial: &Trial) -> anyhow::Result<(String, PathBuf)> {
        let context = Self::context(task)?;
        let json = serde_json::to_string(trial)?;
        let name = msgs::task_file::fnv1a_hex(&[context.as_bytes(), b"\n", json.as_bytes()]);
        let path = self.dir.join(format!("{name}.json"));
        Ok((context, path))
    }

    /// The stored result of `task`'s `trial`, if the directory holds one for exactly this
    /// problem.
    pub fn get(&self, task: &Task, trial: &Trial) -> Option<TrialResult> {
        let (context, path) = self.key(task, trial).ok()?;
        Self::read(&context, &path, trial, task.horizon)
    }

    fn read(context: &str, path: &Path, trial: &Trial, horizon: usize) -> Option<TrialResult> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                tracing::warn!(
                    "trajectory cache: cannot read {}: {e}; solving again",
                    path.display()
                );
                return None;
            }
        };
        match serde_json::from_str::<Entry>(&text) {
            Ok(entry) if entry.context == context && *entry.trial == *trial => {
                match entry.result.into_owned() {
                    Ok((s, g)) if !consistent(&s, &g, trial, horizon) => {
                        tracing::warn!(
                            "trajectory cache: {} has a trajectory of the wrong size; solving again",
                            path.display()
                        );
                        None
                    }
                    result => Some(result),
                }
            }
            // Another problem under the same hash: not this trial's entry.
            Ok(_) => None,
            Err(e) => {
                tracing::warn!(
                    "trajectory cache: {} is not a cache entry ({e}); solving again",
                    path.display()
                );
                None
            }
        }
    }

    /// Stores `task`'s `trial`'s result (a failure to write is a warning: the run goes on).
    pub fn put(&self, task: &Task, trial: &Trial, result: &TrialResult) {
        match self.key(task, trial) {
            Ok((context, path)) => self.write(&context, &path, trial, result),
            Err(e) => self.warn_unstored(&e),
        }
    }

    fn write(&self, context: &str, path: &Path, trial: &Trial, result: &TrialResult) {
        let entry = Entry {
            context: Cow::Borrowed(context),
            trial: Cow::Borrowed(trial),
            result: Cow::Borrowed(result),
        };
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        let written = serde_json::to_string(&entry)
            .map_err(anyhow::Error::from)
            .and_then(|text| Ok(std::fs::write(&tmp, text)?))
            .and_then(|()| Ok(std::fs::rename(&tmp, path)?));
        if let Err(e) = written {
            self.warn_unstored(&e);
        }
    }

    fn warn_unstored(&self, e: &anyhow::Error) {
        tracing::warn!(
            "trajectory cache: cannot store a trial in {}: {e}",
            self.dir.display()
        );
    }

    /// `task`'s `trial`'s result from the directory, or from `solve` (then stored).
    pub fn get_or_solve(
        &self,
        task: &Task,
        trial: &Trial,
        solve: impl FnOnce() -> TrialResult,
    ) -> TrialResult {
        // JSON has no NaN: such a trial could be stored but never read back. The solver
        // refuses it anyway.
        let key = if trial.is_finite() {
            self.key(task, trial).ok()
        } else {
            None
        };
        let Some((context, path)) = key else {
            return solve();
        };
        if let Some(r) = Self::read(&context, &path, trial, task.horizon) {
            self.counts.hits.fetch_add(1, Ordering::Relaxed);
            return r;
        }
        self.counts.misses.fetch_add(1, Ordering::Relaxed);
        let r = solve();
        self.write(&context, &path, trial, &r);
        r
    }
}

/// Whether a stored solution has the shape of `trial`'s problem (the key already fixes the
/// horizon; this guards against an edited file).
fn consistent(s: &Solution, g: &Gains, trial: &Trial, horizon: usize) -> bool {
    let n = trial.q0.len();
    let t = horizon;
    s.controls.len() == t
        && s.states.len() == t + 1
        && s.q.len() == t + 1
        && s.q.iter().all(|q| q.len() == n)
        && s.states.iter().all(|x| x.len() == 2 * n)
        && s.controls.iter().all(|u| u.len() == n)
        && g.len() == t
        && g.iter()
            .all(|k| k.len() == n && k.iter().all(|r| r.len() == 2 * n))
}
