//! Watching the policy file: a change (modification time or size) triggers a reload; the new
//! file is read and fully validated before the controller sees it. Replace the file atomically
//! (write a temporary file, then rename it over the old one): a half-written file fails its
//! checksum, is refused, and is retried when it changes again.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use msgs::policy::{Policy, PolicyError};

use crate::controller::Controller;

/// What identifies one version of the file on disk.
type Stamp = (Option<SystemTime>, u64);

/// Polls a policy file for changes.
#[derive(Debug)]
pub struct PolicyWatcher {
    path: PathBuf,
    seen: Option<Stamp>,
}

fn stamp(path: &Path) -> Option<Stamp> {
    let meta = std::fs::metadata(path).ok()?;
    Some((meta.modified().ok(), meta.len()))
}

impl PolicyWatcher {
    /// Watches `path`, taking its current version as the one already loaded.
    pub fn new(path: &Path) -> PolicyWatcher {
        PolicyWatcher {
            path: path.to_path_buf(),
            seen: stamp(path),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads and validates the file now, whether or not it changed.
    pub fn load(&mut self) -> Result<Policy, PolicyError> {
        self.seen = stamp(&self.path);
        Policy::read(&self.path)
    }

    /// Takes the file's current version as the loaded one (before it is read elsewhere, e.g.
    /// off the control path).
    pub fn mark_loaded(&mut self) {
        self.seen = stamp(&self.path);
    }

    /// `Some` with the new file's policy (or why it was refused) when the file changed since
    /// the last look; `None` when it did not, or when it is missing (a rename in progress).
    pub fn poll(&mut self) -> Option<Result<Policy, PolicyError>> {
        let now = stamp(&self.path)?;
        if Some(now) == self.seen {
            return None;
        }
        self.seen = Some(now);
        Some(Policy::read(&self.path))
    }

    /// [`PolicyWatcher::poll`] on a blocking thread, off the control path.
    pub async fn poll_off_thread(
        mut self,
    ) -> anyhow::Result<(PolicyWatcher, Option<Result<Policy, PolicyError>>)> {
        tokio::task::spawn_blocking(move || {
            let read = self.poll();
            (self, read)
        })
        .await
        .map_err(|e| anyhow::anyhow!("the policy file watch failed: {e}"))
    }
}

/// Swaps a freshly read policy into `controller`, counting a refusal whichever check failed
/// (reading and validating the file, or [`Controller::swap_policy`]'s).
pub fn swap(controller: &mut Controller, read: Result<Policy, PolicyError>) -> Result<(), String> {
    match read {
        Ok(policy) => controller.swap_policy(policy).map_err(|e| e.to_string()),
        Err(e) => {
            controller.refuse_reload();
            Err(e.to_string())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::small_policy;

    #[test]
    fn changes_are_seen_once_and_bad_files_refused() {
        let dir = std::env::temp_dir().join(format!("policy-watch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.safetensors");
        small_policy(&["a", "b"], 1).write(&path).unwrap();
        let mut w = PolicyWatcher::new(&path);
        assert!(w.poll().is_none(), "the starting file is not a change");
        // A new version (different size: another network would do; here a corrupt file).
        std::fs::write(&path, b"not a policy at all").unwrap();
        let refused = w.poll().expect("a change");
        assert!(refused.is_err());
        assert!(w.poll().is_none(), "the same bad file is not retried");
        let tmp = dir.join("p.tmp");
        small_policy(&["a", "b"], 2).write(&tmp).unwrap();
        std::fs::rename(&tmp, &path).unwrap();
        let ok = w.poll().expect("a change").unwrap();
        assert_eq!(ok.meta().training.seed, 2);
        assert!(w.load().is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
