//! One job per output folder. A long job (`dataset`, `grasps annotate`, `pretrain`, `eval`)
//! holds an advisory lock on `<folder>/.nerfgrasp.lock` for its whole life, so a second job on
//! the same folder is refused, naming the holder, instead of interleaving its files with the
//! first one's. The operating system drops the lock when its process dies, so a killed job's
//! lock never blocks the resume; the resume then removes the temporary files the killed job
//! left behind (no writer can still own them).

use std::fs;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The lock file's name inside the folder.
pub const LOCK_FILE: &str = ".nerfgrasp.lock";

/// Deepest folder level the leftover sweep descends to (datasets are `objects/<id>/images/`).
const SWEEP_DEPTH: usize = 4;

/// A held lock; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct JobLock {
    _file: fs::File,
    path: PathBuf,
}

impl JobLock {
    /// Lock `folder` (created if missing) for the job `job`, or fail naming who holds it; then
    /// remove what killed jobs left there.
    pub fn acquire(folder: &Path, job: &str) -> Result<JobLock> {
        Self::acquire_named(folder, LOCK_FILE, job, true)
    }

    /// The same with a lock file of its own, for jobs that may share a folder with others of
    /// their kind (annotation shards write disjoint objects of one dataset). `sweep`: remove
    /// leftover temporaries, which is only safe when no other job can be writing there.
    pub fn acquire_named(folder: &Path, name: &str, job: &str, sweep: bool) -> Result<JobLock> {
        let (file, path) = open_lock_file(folder, name)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = (&file).take(1024).read_to_string(&mut holder);
                let holder = holder.trim();
                let holder = if holder.is_empty() {
                    "another job"
                } else {
                    holder
                };
                return Err(Error::invalid(
                    "--out",
                    format!(
                        "{} is in use by {holder}; wait for it to finish or choose another folder",
                        folder.display()
                    ),
                ));
            }
            Err(fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        let lock = JobLock::held(file, path, job)?;
        if sweep {
            sweep_leftovers(folder, SWEEP_DEPTH);
        }
        Ok(lock)
    }

    /// Lock `folder`'s lock file `name`, waiting while another job holds it: for a short step
    /// that jobs sharing a folder take in turn (writing or checking a dataset's manifest).
    pub fn wait_named(folder: &Path, name: &str, job: &str) -> Result<JobLock> {
        let (file, path) = open_lock_file(folder, name)?;
        file.lock().map_err(|e| Error::io(&path, e))?;
        JobLock::held(file, path, job)
    }

    /// A lock just taken on `file`: write who holds it, for the message a refused job shows.
    fn held(mut file: fs::File, path: PathBuf, job: &str) -> Result<JobLock> {
        let holder = format!("{job} (pid {})", std::process::id());
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(holder.as_bytes()))
            .map_err(|e| Error::io(&path, e))?;
        Ok(JobLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// `folder/name`, created (with the folder) if missing, opened for locking.
fn open_lock_file(folder: &Path, name: &str) -> Result<(fs::File, PathBuf)> {
    fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let path = folder.join(name);
    let file = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| Error::io(&path, e))?;
    Ok((file, path))
}

/// Remove `*.tmp-<pid>` files that a killed job left (see [`crate::io::write_atomic`]); only
/// called with the folder's lock held, so no live writer owns them. Symlinks are not followed.
fn sweep_leftovers(folder: &Path, depth: usize) {
    let Ok(entries) = fs::read_dir(folder) else {
        return;
    };
    for entry in entries.flatten() {
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        let path = entry.path();
        if kind.is_dir() && depth > 0 {
            sweep_leftovers(&path, depth - 1);
        } else if kind.is_file() && crate::io::is_temporary(&path) {
            let _ = fs::remove_file(&path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_job_on_a_folder_is_refused_naming_the_first_and_a_dead_lock_is_free() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-lock-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let first = JobLock::acquire(&dir, "dataset shoes").unwrap();
        let err = JobLock::acquire(&dir, "dataset shoes")
            .unwrap_err()
            .to_string();
        assert!(err.contains("in use by dataset shoes (pid"), "{err}");
        assert!(err.contains(&dir.display().to_string()), "{err}");
        drop(first);
        // Released (as when a killed job's process ends): the next job takes it.
        let again = JobLock::acquire(&dir, "pretrain").unwrap();
        assert!(again.path().ends_with(LOCK_FILE));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_waiting_lock_takes_its_turn_after_the_holder_and_refuses_no_one() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-wait-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let first = JobLock::wait_named(&dir, "turn.lock", "shard 0").unwrap();
        let (sender, receiver) = std::sync::mpsc::channel();
        let waiter = {
            let dir = dir.clone();
            std::thread::spawn(move || {
                let lock = JobLock::wait_named(&dir, "turn.lock", "shard 1").unwrap();
                sender.send(()).unwrap();
                fs::read_to_string(lock.path()).unwrap()
            })
        };
        // The second waits while the first holds the file...
        let waited = std::time::Duration::from_millis(200);
        assert!(
            receiver.recv_timeout(waited).is_err(),
            "the lock did not wait"
        );
        drop(first);
        // ...and takes it once released, naming itself as the holder.
        receiver
            .recv_timeout(std::time::Duration::from_secs(10))
            .unwrap();
        assert!(waiter.join().unwrap().starts_with("shard 1 (pid"));
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_resumed_job_removes_the_temporary_files_a_killed_one_left() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-sweep-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let deep = dir.join("objects/shoe_0000/images");
        fs::create_dir_all(&deep).unwrap();
        for f in ["0001.png.tmp-4242", "0002.png", "notes.tmp-x", "0003.png"] {
            fs::write(deep.join(f), b"x").unwrap();
        }
        fs::write(dir.join("dataset.json.tmp-17"), b"{").unwrap();
        let _lock = JobLock::acquire(&dir, "dataset shoes").unwrap();
        let mut left: Vec<String> = fs::read_dir(&deep)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["0002.png", "0003.png", "notes.tmp-x"]);
        assert!(!dir.join("dataset.json.tmp-17").exists());
        fs::remove_dir_all(&dir).unwrap();
    }
}
