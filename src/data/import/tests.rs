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
