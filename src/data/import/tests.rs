//! Importing OBJ and URDF models.

use super::*;
use crate::data::dataset::load_object;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-import-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const GRIPPER_LIKE: &str = r#"<?xml version="1.0"?>
<robot name="mug">
  <material name="blue"><color rgba="0.1 0.2 0.9 1"/></material>
  <link name="body">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <link name="handle">
    <visual>
      <geometry><mesh filename="package://mugs/meshes/handle.obj" scale="0.5 0.5 0.5"/></geometry>
    </visual>
  </link>
  <joint name="fixed" type="fixed">
    <parent link="body"/><child link="handle"/>
    <origin xyz="0.05 0 0.05" rpy="0 0 0"/>
  </joint>
</robot>"#;

#[test]
fn obj_and_urdf_models_import_centred_and_boxed() {
    let input = temp("models");
    std::fs::create_dir_all(input.join("mug/meshes")).unwrap();
    let cube = crate::mesh::cuboid(Vec3::new(0.02, 0.01, 0.03));
    crate::mesh::obj::save(input.join("mug/meshes/handle.obj"), &cube).unwrap();
    std::fs::write(input.join("mug/mug.urdf"), GRIPPER_LIKE).unwrap();
    let mut offset = crate::mesh::cuboid(Vec3::new(0.05, 0.05, 0.02));
    offset.translate(Vec3::new(3.0, 1.0, -2.0));
    crate::mesh::obj::save(input.join("block.obj"), &offset).unwrap();

    let files = find_models(&input).unwrap();
    // The handle OBJ belongs to the URDF and is not imported on its own.
    assert_eq!(files.len(), 2, "{files:?}");
    let mug = load_urdf(&input.join("mug/mug.urdf")).unwrap();
    let (lo, hi) = mug.bounds().unwrap();
    assert!(
        (hi.x - 0.06).abs() < 1e-4 && (lo.z - 0.0).abs() < 1e-4,
        "{lo} {hi}"
    );
    assert!(mug.materials.iter().any(|m| m.color == [0.1, 0.2, 0.9]));

    let out = temp("dataset");
    let job = MeshesJob {
        input: input.clone(),
        test: 1,
        seed: 1,
        views: ViewConfig {
            views: 2,
            width: 16,
            height: 16,
            spp: 1,
            ..ViewConfig::default()
        },
    };
    assert!(job.run(&out, &|_, _| true).unwrap());
    let manifest = DatasetManifest::load(&out).unwrap();
    assert_eq!(manifest.objects().len(), 2);
    for id in manifest.objects() {
        let (record, mesh) = load_object(&out, &id).unwrap();
        let (lo, hi) = mesh.bounds().unwrap();
        assert!(((lo + hi) / 2.0).length() < 1e-5, "{id} not centred");
        let half = record.volume.bounding_half_extents();
        assert!(
            hi.cmple(half).all()
                && (hi * crate::data::dataset::BOX_MARGIN - half)
                    .abs()
                    .max_element()
                    < 1e-5
        );
    }
    std::fs::remove_dir_all(&input).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bad_inputs_are_clear_errors() {
    let empty = temp("empty");
    let err = find_models(&empty).unwrap_err().to_string();
    assert!(err.contains("no .obj or .urdf"), "{err}");
    let err = find_models(&empty.join("missing")).unwrap_err().to_string();
    assert!(err.contains("missing"), "{err}");

    std::fs::write(empty.join("broken.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
    let err = load_model(&empty.join("broken.obj"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("broken.obj:3:"), "{err}");
    std::fs::write(empty.join("bad.urdf"), "<robot name='x'><link name='a'><visual><geometry><mesh filename='nope.obj'/></geometry></visual></link></robot>").unwrap();
    let err = load_model(&empty.join("bad.urdf")).unwrap_err().to_string();
    assert!(
        err.contains("bad.urdf") && err.contains("nope.obj"),
        "{err}"
    );
    std::fs::write(empty.join("garbage.urdf"), "<robot><link").unwrap();
    let err = load_model(&empty.join("garbage.urdf"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("garbage.urdf") && err.contains("URDF"),
        "{err}"
    );
    std::fs::remove_dir_all(&empty).unwrap();
}

fn urdf_error(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    load_model(&path).unwrap_err().to_string()
}

#[test]
fn urdf_numbers_and_joint_graphs_are_checked_before_use() {
    let dir = temp("urdf-checks");
    let err = urdf_error(
        &dir,
        "nan.urdf",
        "<robot name='r'><link name='a'><visual><geometry><box size='1 NaN 1'/></geometry>\
         </visual></link></robot>",
    );
    assert!(
        err.contains("nan.urdf: link[a].visual[0].geometry.box.size: must be a finite number"),
        "{err}"
    );
    let err = urdf_error(
        &dir,
        "negative.urdf",
        "<robot name='r'><link name='a'><visual><geometry><cylinder radius='0.1' length='-1'/>\
         </geometry></visual></link></robot>",
    );
    assert!(
        err.contains("negative.urdf: link[a].visual[0].geometry.cylinder.length: must be positive"),
        "{err}"
    );
    let err = urdf_error(
        &dir,
        "scale.urdf",
        "<robot name='r'><link name='a'><visual><geometry><mesh filename='m.obj' scale='NaN 1 1'/>\
         </geometry></visual></link></robot>",
    );
    assert!(
        err.contains("scale.urdf: link[a].visual[0].geometry.mesh.scale"),
        "{err}"
    );
    // A cycle is refused before any traversal (it used to grow memory without bound).
    let box_link = |name: &str| {
        format!(
            "<link name='{name}'><visual><geometry><box size='1 1 1'/></geometry></visual></link>"
        )
    };
    let joint = |name: &str, parent: &str, child: &str| {
        format!(
            "<joint name='{name}' type='fixed'><parent link='{parent}'/><child link='{child}'/></joint>"
        )
    };
    let err = urdf_error(
        &dir,
        "cycle.urdf",
        &format!(
            "<robot name='r'>{}{}{}{}</robot>",
            box_link("a"),
            box_link("b"),
            joint("ab", "a", "b"),
            joint("ba", "b", "a")
        ),
    );
    assert!(
        err.contains("cycle.urdf: joint[") && err.contains("form a cycle"),
        "{err}"
    );
    let err = urdf_error(
        &dir,
        "deep.urdf",
        &format!("<robot name='r'>{}", "<link>".repeat(100_000)),
    );
    assert!(
        err.contains("deep.urdf:1:") && err.contains("nested more than"),
        "{err}"
    );
    // Chains of joints multiply: placed geometry stays within the coordinate cap.
    let far = format!(
        "<robot name='r'>{}<link name='b'><visual><origin xyz='900000 0 0'/><geometry>\
         <box size='1 1 1'/></geometry></visual></link>\
         <joint name='ab' type='fixed'><parent link='a'/><child link='b'/>\
         <origin xyz='900000 0 0'/></joint></robot>",
        box_link("a")
    );
    let err = urdf_error(&dir, "far.urdf", &far);
    assert!(
        err.contains("far.urdf: link[b].visual[0]") && err.contains("beyond"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_urdf_visual_naming_a_urdf_is_refused_not_recursed() {
    let dir = temp("urdf-self");
    let err = urdf_error(
        &dir,
        "self.urdf",
        "<robot name='r'><link name='a'><visual><geometry><mesh filename='self.urdf'/>\
         </geometry></visual></link></robot>",
    );
    assert!(
        err.contains("self.urdf: link[a].visual[0].geometry.mesh.filename")
            && err.contains("unsupported mesh format"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[cfg(unix)]
#[test]
fn folder_walks_survive_symlink_loops_and_skip_fifos() {
    let input = temp("walk");
    std::fs::create_dir_all(input.join("sub")).unwrap();
    let cube = crate::mesh::cuboid(Vec3::splat(0.01));
    crate::mesh::obj::save(input.join("a.obj"), &cube).unwrap();
    crate::mesh::obj::save(input.join("sub/b.obj"), &cube).unwrap();
    std::os::unix::fs::symlink(&input, input.join("sub/up")).unwrap();
    std::os::unix::fs::symlink("sub", input.join("again")).unwrap();
    std::os::unix::fs::symlink("nowhere.obj", input.join("dangling.obj")).unwrap();
    std::os::unix::fs::symlink("self.obj", input.join("self.obj")).unwrap();
    let fifo = input.join("pipe.obj");
    let made_fifo = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());

    let files = find_models(&input).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.strip_prefix(&input).unwrap().display().to_string())
        .collect();
    // Each model once, by its real path rather than through `again` or `sub/up`.
    assert_eq!(names, ["a.obj", "sub/b.obj"]);
    if made_fifo {
        // Refused from its metadata: opening it would block.
        let err = load_model(&fifo).unwrap_err().to_string();
        assert!(
            err.contains("pipe.obj") && err.contains("not a regular file"),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&input).unwrap();
}

#[test]
fn ids_that_collide_after_sanitising_get_free_suffixes() {
    let files: Vec<PathBuf> = ["x/a b.obj", "y/a_b.obj", "z/a_b_2.obj", "w/a?b.obj"]
        .into_iter()
        .map(PathBuf::from)
        .collect();
    assert_eq!(model_ids(&files), ["a_b", "a_b_2", "a_b_2_2", "a_b_3"]);
}
