//! `nerfgrasp grasps ...` from the command line.

use super::common::*;

#[test]
fn annotate_verify_and_show_on_a_tiny_dataset() {
    let dir = Scratch::new("grasps");
    ok(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "shoes",
            "--out",
            "ds",
            "--objects",
            "2",
            "--test",
            "1",
            "--views",
            "1",
            "--size",
            "8",
            "--spp",
            "1",
            "--cell",
            "0.008",
        ],
    ));
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "annotate",
            "--dataset",
            "ds",
            "--candidates",
            "4",
            "--trials",
            "2",
        ],
    ));
    assert!(out.contains("score histogram"), "{out}");
    let table = ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "sensitivity",
            "--dataset",
            "ds",
            "--objects",
            "1",
            "--grasps",
            "2",
            "--trials",
            "1",
            "--out",
            "sensitivity.md",
        ],
    ));
    for row in [
        "| defaults |",
        "| finger force (N) | 10.0000 |",
        "| friction | 2.0000 |",
    ] {
        assert!(table.contains(row), "{row} missing from {table}");
    }
    assert_eq!(
        std::fs::read_to_string(dir.path("sensitivity.md")).unwrap(),
        table
    );
    let object = "ds/objects/shoe_0000";
    let grasps = format!("{object}/grasps.json");
    assert!(dir.path(&grasps).exists());
    ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "verify",
            "--object",
            object,
            "--grasps",
            &grasps,
            "--trials",
            "2",
            "--out",
            "scored.json",
        ],
    ));
    let scored: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(dir.path("scored.json")).unwrap()).unwrap();
    assert!(
        !scored.is_empty()
            && scored.iter().all(|g| g["score"]
                .as_f64()
                .is_some_and(|s| (0.0..=1.0).contains(&s)))
    );
    ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "show",
            "--object",
            object,
            "--grasps",
            &grasps,
            "--out",
            "grasp.png",
            "--size",
            "48",
        ],
    ));
    assert_eq!(read_rgb(&dir.path("grasp.png")).dimensions(), (96, 48));
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "grasps", "show", "--object", object, "--grasps", &grasps, "--index", "99", "--out",
            "x.png",
        ],
    ));
    assert!(err.contains("grasp 99"), "{err}");
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "annotate",
            "--dataset",
            "ds",
            "--gripper",
            "missing.urdf",
        ],
    ));
    assert!(err.contains("missing.urdf"), "{err}");
    let err = fails_usage(nerfgrasp(
        &dir.0,
        &["grasps", "annotate", "--dataset", "ds", "--shard", "3/2"],
    ));
    assert!(err.contains("--shard") && err.contains("3/2"), "{err}");
}

/// `--shard auto/n` and `auto` take the shard from the scheduler's variables, and the shipped
/// Kubernetes and Slurm files ask for as many shards as they start.
#[test]
fn annotation_shards_come_from_the_scheduler() {
    use std::process::Command;
    let deploy = repo().join("docs/deploy");
    let job = std::fs::read_to_string(deploy.join("annotate-job.yaml")).unwrap();
    let field = |name: &str| -> usize {
        let line = job.lines().find(|l| l.trim().starts_with(name)).unwrap();
        line.split(':').nth(1).unwrap().trim().parse().unwrap()
    };
    let shards = field("completions:");
    assert_eq!(field("parallelism:"), shards);
    assert!(
        job.contains(&format!("\"--shard\", \"auto/{shards}\"")),
        "{job}"
    );
    let slurm = std::fs::read_to_string(deploy.join("annotate.slurm")).unwrap();
    assert!(slurm.contains("#SBATCH --array=0-7") && slurm.contains("--shard auto\n"));

    let dir = Scratch::new("shards");
    ok(nerfgrasp(
        &dir.0,
        &words(
            "dataset shoes --out ds --objects 2 --test 1 --views 1 --size 8 --spp 1 --cell 0.008",
        ),
    ));
    let annotate = |shard: &str, vars: &[(&str, &str)]| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_nerfgrasp"));
        command
            .args(words(
                "grasps annotate --dataset ds --candidates 4 --trials 2",
            ))
            .args(["--shard", shard])
            .current_dir(&dir.0);
        for name in [
            "JOB_COMPLETION_INDEX",
            "SLURM_ARRAY_TASK_ID",
            "SLURM_ARRAY_TASK_MIN",
            "SLURM_ARRAY_TASK_STEP",
            "SLURM_ARRAY_TASK_COUNT",
        ] {
            command.env_remove(name);
        }
        command.envs(vars.iter().copied()).output().unwrap()
    };
    let labels = |id: &str| dir.path(&format!("ds/objects/{id}/grasps.json")).exists();
    // A Kubernetes pod with index 1 of 2 labels the second object only.
    ok(annotate("auto/2", &[("JOB_COMPLETION_INDEX", "1")]));
    assert!(!labels("shoe_0000") && labels("shoe_0001"));
    // Slurm task 4, the first of an array 4–5, labels the first object.
    ok(annotate(
        "auto",
        &[
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ],
    ));
    assert!(labels("shoe_0000"));
    let e = fails_usage(annotate("auto/2", &[("JOB_COMPLETION_INDEX", "2")]));
    assert!(e.contains("JOB_COMPLETION_INDEX"), "{e}");
    let e = fails_usage(annotate("auto/2", &[]));
    assert!(e.contains("neither is set"), "{e}");
}
