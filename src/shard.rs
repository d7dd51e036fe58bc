//! Splitting a job's objects over machines: shard `i/n` takes the objects whose index is `i`
//! modulo `n`. On a cluster the index comes from the scheduler that starts each copy of the
//! job, so one manifest (a Kubernetes Indexed Job, a Slurm array) runs every shard:
//! `--shard auto/n` reads Kubernetes' `JOB_COMPLETION_INDEX` or Slurm's
//! `SLURM_ARRAY_TASK_ID`; `--shard auto` also takes `n` from `SLURM_ARRAY_TASK_COUNT`.

use crate::job::JobLock;

/// A shard `i/n`: this machine takes the objects whose index is `i` modulo `n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard's index, 0 to `count` − 1.
    pub index: usize,
    /// Shards the job is split into.
    pub count: usize,
}

/// Most shards a job is split into (a shard per object of the largest dataset).
pub const MAX_SHARDS: usize = crate::data::dataset::MAX_OBJECTS;

/// Kubernetes Indexed Jobs: the pod's index, 0 to `completions` − 1.
pub const KUBERNETES_INDEX: &str = "JOB_COMPLETION_INDEX";
/// Slurm job arrays: the task's id, its array's first id and step, and how many tasks it has.
pub const SLURM_TASK_ID: &str = "SLURM_ARRAY_TASK_ID";
/// Slurm job arrays: the array's first task id.
pub const SLURM_TASK_MIN: &str = "SLURM_ARRAY_TASK_MIN";
/// Slurm job arrays: the step between task ids.
pub const SLURM_TASK_STEP: &str = "SLURM_ARRAY_TASK_STEP";
/// Slurm job arrays: the number of tasks.
pub const SLURM_TASK_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";

impl Shard {
    /// The whole job on one machine.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parse `i/n`, `auto/n` or `auto`, reading the scheduler's variables through `env` for
    /// `auto` (`std::env::var` in the command line; a map in tests).
    pub fn parse_with(text: &str, env: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let text = text.trim();
        let (index, count) = match text.split_once('/') {
            Some((i, n)) => (i.trim(), Some(n.trim())),
            None if text == "auto" => ("auto", None),
            None => return Err(format!("expected i/n, auto/n or auto, got {text:?}")),
        };
        let count = match count {
            Some(n) => parse_count(n, "n")?,
            None => {
                let n = env(SLURM_TASK_COUNT).ok_or_else(|| {
                    format!(
                        "`auto` takes the shard count from {SLURM_TASK_COUNT}, which is not set; \
                         give it as auto/n (a Kubernetes Job's completions)"
                    )
                })?;
                parse_count(&n, SLURM_TASK_COUNT)?
            }
        };
        let (index, source) = if index == "auto" {
            scheduler_index(&env)?
        } else {
            let i = index
                .parse::<usize>()
                .map_err(|_| format!("i must be a whole number, got {index:?}"))?;
            (i, "i")
        };
        if index >= count {
            return Err(format!(
                "need 0 ≤ i < n, got {index}/{count} (i from {source})"
            ));
        }
        Ok(Shard { index, count })
    }

    /// The lock of this shard of `job` (its command's name, e.g. `grasps annotate`) on
    /// `folder`: the whole folder's for an unsharded run; a shard's own for one of several, so
    /// that shards run side by side but never twice.
    pub fn lock(&self, folder: &std::path::Path, job: &str) -> crate::error::Result<JobLock> {
        if self.count == 1 {
            return JobLock::acquire(folder, job);
        }
        let short = job.rsplit(' ').next().unwrap_or(job);
        JobLock::acquire_named(
            folder,
            &format!(".nerfgrasp-{short}-{}of{}.lock", self.index, self.count),
            &format!("{job} --shard {}/{}", self.index, self.count),
            false,
        )
    }

    /// Whether object `i` of a job's list belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Shard::parse_with(s, |name| std::env::var(name).ok())
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

fn parse_count(text: &str, name: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_SHARDS).contains(&n) => Ok(n),
        _ => Err(format!(
            "{name} must be a whole number in 1..={MAX_SHARDS}, got {text:?}"
        )),
    }
}

/// The scheduler's index of this copy of the job, and the variable it came from.
fn scheduler_index(env: &impl Fn(&str) -> Option<String>) -> Result<(usize, &'static str), String> {
    let number = |name: &'static str, value: String| {
        value
            .trim()
            .parse::<usize>()
            .map_err(|_| format!("{name} must be a whole number ≥ 0, got {value:?}"))
    };
    if let Some(value) = env(KUBERNETES_INDEX) {
        return Ok((number(KUBERNETES_INDEX, value)?, KUBERNETES_INDEX));
    }
    if let Some(value) = env(SLURM_TASK_ID) {
        let id = number(SLURM_TASK_ID, value)?;
        let min = env(SLURM_TASK_MIN).map_or(Ok(0), |v| number(SLURM_TASK_MIN, v))?;
        let step = env(SLURM_TASK_STEP).map_or(Ok(1), |v| number(SLURM_TASK_STEP, v))?;
        if step == 0 || id < min || (id - min) % step != 0 {
            return Err(format!(
                "{SLURM_TASK_ID} {id} is not in the array {min}, {min}+{step}, …"
            ));
        }
        return Ok(((id - min) / step, SLURM_TASK_ID));
    }
    Err(format!(
        "`auto` reads the shard's index from {KUBERNETES_INDEX} (Kubernetes Indexed Job) or \
         {SLURM_TASK_ID} (Slurm array); neither is set"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn explicit_shards_parse_and_are_checked() {
        let none = env(&[]);
        assert_eq!(
            Shard::parse_with("1/2", &none),
            Ok(Shard { index: 1, count: 2 })
        );
        assert_eq!(Shard::parse_with(" 0 / 1 ", &none), Ok(Shard::WHOLE));
        for bad in [
            "2/2",
            "x",
            "1/0",
            "-1/2",
            "1/",
            "/3",
            "auto",
            "auto/2",
            "0/999999999999",
        ] {
            assert!(Shard::parse_with(bad, &none).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_index_comes_from_the_scheduler() {
        let k8s = env(&[(KUBERNETES_INDEX, "3")]);
        assert_eq!(
            Shard::parse_with("auto/4", &k8s),
            Ok(Shard { index: 3, count: 4 })
        );
        let e = Shard::parse_with("auto/3", &k8s).unwrap_err();
        assert!(e.contains(KUBERNETES_INDEX), "{e}");
        // `auto` alone needs a count, which Kubernetes does not give.
        assert!(
            Shard::parse_with("auto", &k8s)
                .unwrap_err()
                .contains("auto/n")
        );

        // A Slurm array `--array=10-16:2` has tasks 10, 12, 14, 16.
        let slurm = |id: &str| {
            env(&[
                (SLURM_TASK_ID, id),
                (SLURM_TASK_MIN, "10"),
                (SLURM_TASK_STEP, "2"),
                (SLURM_TASK_COUNT, "4"),
            ])
        };
        let shards: Vec<Shard> = ["10", "12", "14", "16"]
            .iter()
            .map(|id| Shard::parse_with("auto", slurm(id)).unwrap())
            .collect();
        assert_eq!(
            shards
                .iter()
                .map(|s| (s.index, s.count))
                .collect::<Vec<_>>(),
            [(0, 4), (1, 4), (2, 4), (3, 4)]
        );
        assert!(Shard::parse_with("auto", slurm("11")).is_err());
        assert!(Shard::parse_with("auto", slurm("8")).is_err());
        assert!(Shard::parse_with("auto", env(&[(KUBERNETES_INDEX, "x")])).is_err());
        assert!(
            Shard::parse_with("auto/2", env(&[]))
                .unwrap_err()
                .contains("neither is set")
        );
    }

    /// Shards chosen through either scheduler's variables take every object exactly once.
    #[test]
    fn scheduler_shards_cover_every_object_once() {
        for count in 1..=7 {
            let mut taken = vec![0usize; 50];
            for index in 0..count {
                let k8s = env(&[(KUBERNETES_INDEX, &index.to_string())]);
                let slurm = env(&[
                    (SLURM_TASK_ID, &(index + 1).to_string()),
                    (SLURM_TASK_MIN, "1"),
                    (SLURM_TASK_COUNT, &count.to_string()),
                ]);
                let a = Shard::parse_with(&format!("auto/{count}"), k8s).unwrap();
                let b = Shard::parse_with("auto", slurm).unwrap();
                assert_eq!(a, b);
                for (i, t) in taken.iter_mut().enumerate() {
                    *t += usize::from(a.contains(i));
                }
            }
            assert!(taken.iter().all(|&t| t == 1), "{count}: {taken:?}");
        }
    }
}
