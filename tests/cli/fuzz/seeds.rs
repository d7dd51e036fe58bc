//! Valid inputs written out here, for seeds and for the files beside them (the others are read
//! from `scenes/` and `assets/`): small, and between them the variants each format allows
//! (both styles of transforms, generated and imported objects, three kinds of PNG, ASCII and
//! binary STL...).

/// The decoder sizes of the weights seed: small, so that a case stays fast.
pub fn small_config() -> nerfgrasp::field::FieldConfig {
    nerfgrasp::field::FieldConfig {
        latent_dim: 8,
        position_frequencies: 2,
        direction_frequencies: 1,
        hidden: 16,
        color_hidden: 8,
        grasp_hidden: 8,
    }
}

pub const SPHERE_SCENE: &str = r#"{
  "background": [0.2, 0.3, 0.4],
  "objects": [
    {
      "name": "ball",
      "pose": {"translation": [0.0, 0.1, 0.05], "rotation": [0.0, 0.0, 0.0, 1.0]},
      "volume": {"sphere": {"radius": 0.05}},
      "latent": [0.5, -0.25, 0.125, 0.0]
    },
    {
      "pose": {"translation": [0.1, 0.0, 0.05], "rotation": [0.0, 0.0, 0.38268343, 0.9238795]},
      "volume": {"box": {"half_extents": [0.02, 0.03, 0.04]}},
      "latent": [1.0, 2.0, 3.0, 4.0]
    }
  ]
}
"#;

pub const FOV_CAMERA: &str = r#"{
  "w": 64,
  "h": 48,
  "camera_angle_x": 0.8,
  "cx": 31.5,
  "cy": 23.5,
  "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]]
}
"#;

/// NeRF-synthetic style: the first frame's size comes from its image's header.
pub const SYNTHETIC_TRANSFORMS: &str = r#"{
  "camera_angle_x": 0.6911112070083618,
  "aabb_scale": 4,
  "frames": [
    {
      "file_path": "./images/0",
      "rotation": 0.012566370614359171,
      "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]
    },
    {
      "file_path": "images/1.png",
      "fl_x": 20.5, "fl_y": 21.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
      "transform_matrix": [[0, 0, 1, 1], [1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 0, 1]]
    }
  ]
}
"#;

/// Nerfstudio style: shared pinhole intrinsics with zero distortion at the top.
pub const OPENCV_TRANSFORMS: &str = r#"{
  "camera_model": "OPENCV",
  "fl_x": 10.0, "fl_y": 10.5, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
  "k1": 0, "k2": 0, "p1": 0, "p2": 0,
  "frames": [
    {"file_path": "images/0.png", "transform_matrix": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]]},
    {"file_path": "images/1.png", "transform_matrix": [[0, 0, 1, 1], [1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 0, 1]]}
  ]
}
"#;

pub fn pretty(value: &serde_json::Value) -> Vec<u8> {
    let mut text = serde_json::to_vec_pretty(value).unwrap();
    text.push(b'\n');
    text
}

pub fn grasp_list() -> serde_json::Value {
    serde_json::json!([
        {"position": [0.01, -0.02, 0.03], "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "width": 0.04, "score": 0.8},
        {"position": [0.0, 0.05, 0.01], "rotation": [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "width": 0.025, "score": 0.1},
        {"position": [-0.03, 0.0, 0.06], "rotation": [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], "width": 0.06, "score": 1.0}
    ])
}

/// An object's `grasps.json`, as `grasps annotate` writes it.
pub fn grasp_file() -> Vec<u8> {
    let settings = nerfgrasp::grasp::annotate::AnnotateSettings {
        gripper: "parallel_jaw_8cm".into(),
        trials: 10,
        seed: 3,
        candidates: Default::default(),
        trial: Default::default(),
        physics: nerfgrasp::physics::PHYSICS_VERSION,
    };
    pretty(&serde_json::json!({
        "object": "shoe_0003",
        "settings": settings,
        "grasps": grasp_list(),
    }))
}

/// `object.json` of a generated shoe and of an imported model.
pub fn object_records() -> Vec<Vec<u8>> {
    use nerfgrasp::data::dataset::{MeshSource, ObjectRecord, shoe_params};
    let volume = |json: &str| serde_json::from_str::<nerfgrasp::scene::Volume>(json).unwrap();
    let records = [
        ObjectRecord {
            id: "shoe_0003".into(),
            volume: volume(r#"{"box": {"half_extents": [0.15, 0.06, 0.05]}}"#),
            mesh: "mesh.obj".into(),
            mesh_hash: "0123456789abcdef".into(),
            triangles: 12,
            source: MeshSource::Procedural {
                params: shoe_params(0, 3),
            },
            centring_offset: [0.01, -0.02, 0.0],
            views: nerfgrasp::data::views::ViewConfig::default(),
            view_seed: 42,
        },
        ObjectRecord {
            id: "chair".into(),
            volume: volume(r#"{"sphere": {"radius": 0.09}}"#),
            mesh: "mesh.obj".into(),
            mesh_hash: "fedcba9876543210".into(),
            triangles: 12,
            source: MeshSource::Imported {
                path: "models/chair.obj".into(),
            },
            centring_offset: [0.0, 0.0, 0.0],
            views: nerfgrasp::data::views::ViewConfig {
                views: 3,
                width: 32,
                height: 24,
                hemisphere: true,
                min_elevation: 0.2,
                ..Default::default()
            },
            view_seed: 7,
        },
    ];
    records
        .iter()
        .map(|r| pretty(&serde_json::to_value(r).unwrap()))
        .collect()
}

fn encode_png(
    write: impl FnOnce(&mut std::io::Cursor<&mut Vec<u8>>) -> image::ImageResult<()>,
) -> Vec<u8> {
    let mut bytes = Vec::new();
    write(&mut std::io::Cursor::new(&mut bytes)).unwrap();
    bytes
}

pub fn png_rgb(width: u32, height: u32) -> Vec<u8> {
    encode_png(|w| {
        image::RgbImage::from_fn(width, height, |x, y| {
            image::Rgb([(x * 15) as u8, (y * 20) as u8, ((x + y) * 7) as u8])
        })
        .write_to(w, image::ImageFormat::Png)
    })
}

pub fn png_rgba_1x1() -> Vec<u8> {
    encode_png(|w| {
        image::RgbaImage::from_pixel(1, 1, image::Rgba([10, 20, 30, 255]))
            .write_to(w, image::ImageFormat::Png)
    })
}

pub fn png_gray16(width: u32, height: u32) -> Vec<u8> {
    encode_png(|w| {
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(width, height, |x, y| {
            image::Luma([(x * 9000 + y * 3000) as u16])
        })
        .write_to(w, image::ImageFormat::Png)
    })
}

pub const CUBE_OBJ: &str = "# a 10 cm cube
v -0.05 -0.05 -0.05
v 0.05 -0.05 -0.05
v 0.05 0.05 -0.05
v -0.05 0.05 -0.05
v -0.05 -0.05 0.05
v 0.05 -0.05 0.05
v 0.05 0.05 0.05
v -0.05 0.05 0.05
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
";

/// A textured quad and a triangle with vertex colours, through an MTL and a texture.
pub const MODEL_OBJ: &str = "# a textured quad and a coloured triangle
mtllib model.mtl
o quad
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 0.5 1 0.9 0.1 0.1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl textured
f 1/1/1 2/2/1 3/3/1 4/4/1
g tip
usemtl red
f 1 2 5
f -4 -3 -1
s off
";

pub const MODEL_MTL: &str = "# two materials, one textured
newmtl textured
Kd 0.8 0.8 0.8
map_Kd tex.png
newmtl red
Kd 0.9 0.1 0.1
";

pub const PLAIN_MTL: &str = "newmtl grey
Ka 0.1 0.1 0.1
Kd 0.5 0.5 0.5
Ks 0 0 0
Ns 10
d 1
illum 2
map_Kd -s 1 1 1 tex.png
";

pub const TETRA_OBJ: &str = "v 0 0 0
v 0.1 0 0
v 0 0.1 0
v 0 0 0.1
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
";

/// A closed tetrahedron, faces wound outwards.
pub const TETRA: [[[f32; 3]; 3]; 4] = [
    [[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.1, 0.0, 0.0]],
    [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.1]],
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.1, 0.0]],
    [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
];

pub fn ascii_stl() -> String {
    let mut text = String::from("solid tetrahedron\n");
    for triangle in TETRA {
        text.push_str("  facet normal 0 0 0\n    outer loop\n");
        for [x, y, z] in triangle {
            text.push_str(&format!("      vertex {x} {y} {z}\n"));
        }
        text.push_str("    endloop\n  endfacet\n");
    }
    text.push_str("endsolid tetrahedron\n");
    text
}

pub fn binary_stl(triangles: &[[[f32; 3]; 3]]) -> Vec<u8> {
    // The header must not start with "solid", or the file could pass for ASCII.
    let mut bytes = b"nerfgrasp fuzz seed: a binary tetrahedron".to_vec();
    bytes.resize(80, b' ');
    bytes.extend((triangles.len() as u32).to_le_bytes());
    for triangle in triangles {
        bytes.extend([0u8; 12]);
        for corner in triangle {
            for c in corner {
                bytes.extend(c.to_le_bytes());
            }
        }
        bytes.extend([0u8; 2]);
    }
    bytes
}

/// A small arm: primitives, a mesh of each format, materials and three joint types.
pub const ARM_URDF: &str = r#"<?xml version="1.0"?>
<robot name="arm">
  <material name="blue"><color rgba="0.1 0.2 0.8 1"/></material>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
    </collision>
  </link>
  <link name="upper">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 1.5708 0"/>
      <geometry><mesh filename="part.obj" scale="0.5 0.5 0.5"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="part.stl"/></geometry>
    </collision>
  </link>
  <link name="tool">
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="red"><color rgba="1 0 0 1"/></material>
    </visual>
  </link>
  <link name="flange"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57" upper="1.57" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist" type="continuous">
    <parent link="upper"/>
    <child link="tool"/>
    <origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="mount" type="fixed">
    <parent link="tool"/>
    <child link="flange"/>
    <origin xyz="0 0 0.02" rpy="0 0 3.14159"/>
  </joint>
</robot>
"#;
