//! Dataset jobs: layout, loading back through the foundation's readers, resuming.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::*;
use crate::camera::Transforms;
use crate::mesh::bvh::Bvh;
use crate::render::image::depth_from_mm;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-ds-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small_job() -> ShoesJob {
    ShoesJob {
        objects: 3,
        test: 1,
        seed: 5,
        views: ViewConfig {
            views: 4,
            width: 32,
            height: 32,
            spp: 2,
            ..ViewConfig::default()
        },
        cell: 0.006,
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".nerfgrasp"))
            {
                // Whoever last held the folder (or a shard of it), not the dataset.
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn written_dataset_loads_back_and_depth_lands_on_the_mesh() {
    let dir = temp("layout");
    let job = small_job();
    assert!(job.run(&dir, &|_, _| true).unwrap());
    let manifest = DatasetManifest::load(&dir).unwrap();
    assert_eq!(manifest.split.test.len(), 1);
    assert_eq!(manifest.objects().len(), 3);
    let id = &manifest.split.train[0];
    let (record, mesh) = load_object(&dir, id).unwrap();
    assert!(mesh.is_watertight());
    // A record whose mesh is not there is refused at its field, naming object.json.
    let other = temp("missing-mesh");
    std::fs::create_dir_all(&other).unwrap();
    let json = std::fs::read_to_string(object_dir(&dir, id).join("object.json")).unwrap();
    let json = json.replace(&format!("\"{}\"", record.mesh), "\"gone.obj\"");
    std::fs::write(other.join("object.json"), json).unwrap();
    let err = load_object_dir(&other).unwrap_err().to_string();
    assert!(
        err.contains("object.json: mesh: ") && err.contains("gone.obj"),
        "{err}"
    );
    // Nor may it lie outside the folder.
    for outside in ["../mesh.obj", "/etc/hostname", ""] {
        let json = std::fs::read_to_string(object_dir(&dir, id).join("object.json")).unwrap();
        let json = json.replace(&format!("\"{}\"", record.mesh), &format!("{outside:?}"));
        std::fs::write(other.join("object.json"), json).unwrap();
        let err = load_object_dir(&other).unwrap_err().to_string();
        assert!(
            err.contains("object.json: mesh: ") && err.contains("not a file of the object"),
            "{outside}: {err}"
        );
    }
    std::fs::remove_dir_all(&other).unwrap();
    // The mesh sits inside its box.
    let (lo, hi) = mesh.bounds().unwrap();
    let half = record.volume.bounding_half_extents();
    assert!(lo.cmpge(-half).all() && hi.cmple(half).all());
    // transforms.json through the foundation's reader; depth pixels back-project onto the mesh.
    let transforms = Transforms::load(object_dir(&dir, id).join("transforms.json")).unwrap();
    assert_eq!(transforms.frames.len(), 4);
    let bvh = Bvh::new(&mesh);
    let mut checked = 0;
    let mut covered = 0;
    for frame in &transforms.frames {
        let depth_path =
            object_dir(&dir, id).join(frame.extra["depth_file_path"].as_str().unwrap());
        let depth = image::open(&depth_path).unwrap().to_luma16();
        let rgba = image::open(object_dir(&dir, id).join(&frame.file_path))
            .unwrap()
            .to_rgba8();
        assert_eq!(rgba.dimensions(), (32, 32));
        for (x, y, d) in depth.enumerate_pixels() {
            if d.0[0] == 0 {
                continue;
            }
            let (o, dir_ray) = frame.camera.pixel_ray(x, y);
            let p = o + dir_ray * depth_from_mm(d.0[0]);
            // Distance from p to the surface along the same ray: the first hit.
            let hit = bvh
                .intersect(o, dir_ray, f32::INFINITY)
                .expect("depth pixel ray hits the mesh");
            assert!(
                (o + dir_ray * hit.t - p).length() < 0.002,
                "back-projection off by more than 2 mm"
            );
            covered += usize::from(rgba.get_pixel(x, y).0[3] > 0);
            checked += 1;
        }
    }
    assert!(checked > 50);
    // Depth comes from the pixel centre, coverage from the antialiasing samples: they agree
    // away from silhouettes.
    assert!(
        covered * 10 >= checked * 9,
        "{covered} of {checked} depth pixels covered"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_interrupted_job_resumes_to_the_same_files() {
    let whole = temp("whole");
    let job = small_job();
    assert!(job.run(&whole, &|_, _| true).unwrap());

    let resumed = temp("resumed");
    // Stop after 6 views (mid-way through the second object), then run again to the end.
    let count = AtomicUsize::new(0);
    let stopped = job
        .run(&resumed, &|_, _| {
            count.fetch_add(1, Ordering::SeqCst) + 1 < 6
        })
        .unwrap();
    assert!(!stopped);
    assert!(!transforms_path(&object_dir(&resumed, &shoe_id(1))).exists());
    assert!(job.run(&resumed, &|_, _| true).unwrap());
    assert_eq!(snapshot(&whole), snapshot(&resumed));

    // Running with other settings into the same folder is refused.
    let other = ShoesJob {
        seed: 6,
        ..small_job()
    };
    let err = other.run(&resumed, &|_, _| true).unwrap_err().to_string();
    assert!(err.contains("other settings"), "{err}");
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&resumed).unwrap();
}

/// Shards of one job, run side by side on one folder (as a cluster's copies do), write the
/// files one machine would, each object once; a shard that is running refuses a second copy.
#[test]
fn shards_side_by_side_write_the_single_machine_dataset() {
    use crate::shard::Shard;
    let whole = temp("shard-whole");
    let job = small_job();
    assert!(job.run(&whole, &|_, _| true).unwrap());
    let sharded = temp("shard-parts");
    let written = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for index in 0..2 {
            let (job, sharded, written) = (&job, &sharded, &written);
            scope.spawn(move || {
                let shard = Shard { index, count: 2 };
                let done = job
                    .run_shard(sharded, shard, &|i, v| {
                        if v == 0 {
                            written.lock().unwrap().push(i);
                        }
                        true
                    })
                    .unwrap();
                assert!(done);
            });
        }
    });
    let mut written = written.into_inner().unwrap();
    written.sort_unstable();
    assert_eq!(written, vec![0, 1, 2], "every object once");
    assert_eq!(snapshot(&whole), snapshot(&sharded));
    let shard = Shard { index: 1, count: 2 };
    let _held = shard.lock(&sharded, "dataset shoes").unwrap();
    let err = job
        .run_shard(&sharded, shard, &|_, _| true)
        .unwrap_err()
        .to_string();
    assert!(err.contains("dataset shoes --shard 1/2"), "{err}");
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&sharded).unwrap();
}

/// Two jobs on one folder used to interleave: objects whose mesh, images and depth came from
/// different shoes. The second is now refused while the first holds the folder.
#[test]
fn a_second_job_on_the_same_dataset_folder_is_refused() {
    let dir = temp("two-jobs");
    let first = crate::job::JobLock::acquire(&dir, "dataset shoes --seed 1").unwrap();
    let err = small_job().run(&dir, &|_, _| true).unwrap_err().to_string();
    assert!(err.contains("in use by dataset shoes --seed 1"), "{err}");
    assert!(!dir.join("dataset.json").exists(), "nothing written");
    drop(first);
    assert!(small_job().run(&dir, &|_, _| true).unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}
