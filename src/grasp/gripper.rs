//! Parallel-jaw grippers from URDF. Any URDF whose palm link has two prismatic finger joints
//! sliding in opposite directions works, configured by link and joint names; the tool centre
//! comes from a (usually empty) frame link. The same parsed URDF feeds rapier3d-urdf for the
//! physics, the forward kinematics used for collision checks, and the meshes for rendering.
//! The URDF is read through [`crate::urdf::read`]: bounded, every number checked and the joint
//! graph a tree before anything here walks it or hands it to rapier (parry asserts on negative
//! sizes).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Mat3, Quat, Vec3};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh::obj::MAX_VERTICES;
use crate::mesh::{Material, TriMesh};
use crate::pose::Pose;

/// Names that say which parts of a URDF make the gripper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperSpec {
    /// The link everything else hangs from (the palm).
    pub palm_link: String,
    /// The two prismatic finger joints; the first one's opening direction is the grasp's
    /// closing axis b ("gripper left").
    pub finger_joints: [String; 2],
    /// A frame link at the tool centre point, fixed to the palm; the approach axis is the
    /// direction from the palm origin to it.
    pub tcp_link: String,
}

impl Default for GripperSpec {
    /// The names of the project's grippers in `assets/grippers/`.
    fn default() -> Self {
        GripperSpec {
            palm_link: "hand".into(),
            finger_joints: ["left_finger_joint".into(), "right_finger_joint".into()],
            tcp_link: "tcp".into(),
        }
    }
}

/// One finger: its joint, in the palm frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Finger {
    /// The URDF name of the finger's prismatic joint.
    pub joint: String,
    /// The finger link the joint moves.
    pub link: String,
    /// Joint frame in the palm frame.
    pub origin: Pose,
    /// Opening direction in the palm frame.
    pub axis: Vec3,
    /// Lower joint limit, metres.
    pub lower: f32,
    /// Upper joint limit, metres: fully open (the two fingers' sum is the widest opening).
    pub upper: f32,
    /// URDF effort limit, newtons.
    pub effort: f32,
}

impl Finger {
    /// Pose of the finger link in the palm frame at joint value `q`. The joint's numbers are
    /// checked finite at load; a non-finite `q` (a diverged simulation) leaves the finger at
    /// its joint origin rather than panicking.
    pub fn link_pose(&self, q: f32) -> Pose {
        let shifted = self.origin.translation() + self.axis * q;
        Pose::new(self.origin.rotation(), shifted).unwrap_or(self.origin)
    }
}

/// A collision shape of a link, in the link frame.
#[derive(Clone)]
pub struct LinkShape {
    /// The URDF link the shape belongs to.
    pub link: String,
    /// The shape's pose in the link frame.
    pub origin: Pose,
    /// Convex hull of the URDF collision geometry.
    pub shape: SharedShape,
    /// The URDF geometry the shape is the hull of (the grasp filter samples its surface).
    pub mesh: Arc<TriMesh>,
}

/// A loaded gripper.
#[derive(Clone)]
pub struct Gripper {
    /// The URDF file loaded.
    pub path: PathBuf,
    /// The URDF robot name.
    pub name: String,
    /// The parsed URDF.
    pub robot: urdf_rs::Robot,
    /// The names that pick out the palm, fingers and tool centre.
    pub spec: GripperSpec,
    /// The two fingers, in the order of `spec.finger_joints`.
    pub fingers: [Finger; 2],
    /// Tool-centre frame in the palm frame: x = closing axis, z = approach.
    pub tcp: Pose,
    /// Collision shapes of every link, one per URDF collision element.
    pub shapes: Vec<LinkShape>,
    /// The mesh files the URDF names, read once at load and unscaled, by the name it gives:
    /// nothing is read from disk after loading (a gripper may come from a Bevy asset reader).
    meshes: HashMap<String, Arc<TriMesh>>,
}

/// Segments around a sphere's or cylinder's axis in the gripper's shapes (collision queries and
/// pictures, which need less detail than rendered visuals).
const SHAPE_SEGMENTS: usize = 24;

impl std::fmt::Debug for Gripper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gripper")
            .field("path", &self.path)
            .field("name", &self.name)
            .field("fingers", &self.fingers)
            .field("tcp", &self.tcp)
            .finish_non_exhaustive()
    }
}

impl Gripper {
    /// A hash of what a trial sees of the gripper (its name, fingers, tool centre and
    /// collision shapes), in hex: cached evaluation results are keyed by it, so that a run
    /// with another hand in the same folder computes its own.
    pub fn fingerprint(&self) -> String {
        let mut h = crate::mesh::Fnv::default();
        h.write(format!("{}{:?}{:?}", self.name, self.fingers, self.tcp).as_bytes());
        for s in &self.shapes {
            h.write(format!("{}{:?}", s.link, s.origin).as_bytes());
            h.write(&s.mesh.content_hash().to_le_bytes());
        }
        format!("{:016x}", h.0)
    }

    /// One of the project's grippers (8, 6 or 14 cm opening) from its compiled-in URDF.
    pub fn shipped(opening_cm: u32) -> Result<Self> {
        let (name, urdf) = shipped_gripper(opening_cm)?;
        let none = HashMap::<String, Arc<TriMesh>>::new();
        let path = Path::new(SHIPPED_GRIPPER_DIR).join(name);
        Self::from_urdf(&path, urdf, GripperSpec::default(), &none)
    }

    /// The compiled-in copy of the project's gripper that `path` (checkout-relative, as
    /// [`project_gripper_path`] gives it) names, if it names one.
    fn compiled_in(path: &Path, spec: GripperSpec) -> Option<Result<Self>> {
        let (_, urdf) = SHIPPED_GRIPPERS
            .iter()
            .find(|(name, _)| Path::new(SHIPPED_GRIPPER_DIR).join(name) == path)?;
        let none = HashMap::<String, Arc<TriMesh>>::new();
        Some(Self::from_urdf(path, urdf, spec, &none))
    }

    /// Load one of the project's grippers (or any URDF using the same names).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::load_with(path, GripperSpec::default())
    }

    /// Load a gripper URDF; every way it can be unusable is a clear error naming the file.
    /// One of the project's grippers by its relative path ([`project_gripper_path`]) where no
    /// such file is here loads its compiled-in copy, as the shipped model does.
    pub fn load_with(path: impl AsRef<Path>, spec: GripperSpec) -> Result<Self> {
        let path = path.as_ref();
        if !path.exists()
            && let Some(gripper) = Self::compiled_in(path, spec.clone())
        {
            return gripper;
        }
        if !path.exists() {
            return Err(Error::io(
                path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "gripper URDF not found"),
            ));
        }
        let robot = crate::urdf::read(path)?;
        Self::from_robot(path, robot, spec, &crate::urdf::BesideUrdf(path))
            .map_err(|e| e.in_file(path))
    }

    /// A gripper from a URDF's bytes and the meshes it names, already read (by the name the
    /// URDF gives them): what a Bevy asset loader, which reads through its own sources, hands
    /// over. `path` names the URDF in errors and is where rapier looks for nothing.
    pub fn from_urdf(
        path: &Path,
        urdf: &[u8],
        spec: GripperSpec,
        meshes: &dyn crate::urdf::MeshSource,
    ) -> Result<Self> {
        let robot = crate::urdf::parse(path, urdf)?;
        Self::from_robot(path, robot, spec, meshes).map_err(|e| e.in_file(path))
    }

    /// The gripper from a URDF that [`crate::urdf::read`] or [`crate::urdf::parse`] has
    /// checked (its joints form one tree and every number is finite and in range), its meshes
    /// from `source`; errors are not yet tied to the file (`.in_file(path)`).
    pub fn from_robot(
        path: &Path,
        robot: urdf_rs::Robot,
        spec: GripperSpec,
        source: &dyn crate::urdf::MeshSource,
    ) -> Result<Self> {
        let meshes = read_meshes(&robot, source)?;
        let links: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
        if !links.contains(&spec.palm_link.as_str()) {
            return Err(Error::invalid(
                "palm_link",
                format!(
                    "no link {:?}; links are {}",
                    crate::error::clipped(&spec.palm_link, 64),
                    crate::error::listing(&links)
                ),
            ));
        }
        let prismatic: Vec<&str> = robot
            .joints
            .iter()
            .filter(|j| matches!(j.joint_type, urdf_rs::JointType::Prismatic))
            .map(|j| j.name.as_str())
            .collect();
        if prismatic.len() < 2 {
            return Err(Error::invalid(
                "joints",
                format!(
                    "a parallel-jaw gripper needs two prismatic finger joints, found {} ({prismatic:?})",
                    prismatic.len()
                ),
            ));
        }
        let finger = |name: &str| -> Result<Finger> {
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == name)
                .ok_or_else(|| {
                    Error::invalid(
                        "finger_joints",
                        format!(
                            "no joint {:?}; prismatic joints are {}",
                            crate::error::clipped(name, 64),
                            crate::error::listing(&prismatic)
                        ),
                    )
                })?;
            if !matches!(j.joint_type, urdf_rs::JointType::Prismatic) {
                return Err(Error::invalid(
                    format!("joint[{name}]"),
                    "must be prismatic",
                ));
            }
            if j.parent.link != spec.palm_link {
                return Err(Error::invalid(
                    format!("joint[{name}].parent.link"),
                    format!(
                        "must hang from the palm {:?}, not {:?}",
                        spec.palm_link, j.parent.link
                    ),
                ));
            }
            let (lower, upper) = (j.limit.lower as f32, j.limit.upper as f32);
            if upper.partial_cmp(&lower) != Some(std::cmp::Ordering::Greater) {
                return Err(Error::invalid(
                    format!("joint[{name}].limit"),
                    format!("needs lower < upper, got {lower}..{upper}"),
                ));
            }
            let origin = crate::urdf::pose(&j.origin)
                .map_err(|e| e.within(&format!("joint[{name}].origin")))?;
            let axis = Vec3::from_array(j.axis.xyz.0.map(|v| v as f32)).normalize_or_zero();
            if axis == Vec3::ZERO {
                return Err(Error::invalid(
                    format!("joint[{name}].axis.xyz"),
                    "must be non-zero",
                ));
            }
            Ok(Finger {
                joint: name.to_string(),
                link: j.child.link.clone(),
                axis: origin.transform_vector(axis),
                origin,
                lower,
                upper,
                effort: j.limit.effort as f32,
            })
        };
        let fingers = [
            finger(&spec.finger_joints[0])?,
            finger(&spec.finger_joints[1])?,
        ];
        if fingers[0].axis.dot(fingers[1].axis) > -0.99 {
            return Err(Error::invalid(
                "finger_joints",
                "the two fingers must slide in opposite directions",
            ));
        }
        let tcp_joint = robot
            .joints
            .iter()
            .find(|j| j.child.link == spec.tcp_link)
            .ok_or_else(|| {
                Error::invalid(
                    "tcp_link",
                    format!(
                        "no fixed joint leads to the tool-centre link {:?}",
                        spec.tcp_link
                    ),
                )
            })?;
        if tcp_joint.parent.link != spec.palm_link
            || !matches!(tcp_joint.joint_type, urdf_rs::JointType::Fixed)
        {
            return Err(Error::invalid(
                format!("joint[{}]", tcp_joint.name),
                format!(
                    "the tool-centre link {:?} must hang from the palm {:?} by a fixed joint",
                    spec.tcp_link, spec.palm_link
                ),
            ));
        }
        let tcp_origin = crate::urdf::pose(&tcp_joint.origin)
            .map_err(|e| e.within(&format!("joint[{}].origin", tcp_joint.name)))?;
        let approach = tcp_origin.translation().normalize_or_zero();
        let closing = fingers[0].axis;
        if approach == Vec3::ZERO || approach.dot(closing).abs() > 1e-3 {
            return Err(Error::invalid(
                "tcp_link",
                "the tool centre must lie off the palm origin, perpendicular to the finger axis",
            ));
        }
        let tcp = Pose::new(
            Quat::from_mat3(&Mat3::from_cols(closing, approach.cross(closing), approach))
                .normalize(),
            tcp_origin.translation(),
        )?;
        let mut shapes = Vec::new();
        let mut vertices = 0;
        for link in &robot.links {
            for (k, c) in link.collision.iter().enumerate() {
                let field = format!("link[{}].collision[{k}]", link.name);
                let mesh =
                    crate::urdf::geometry_mesh(&field, &c.geometry, SHAPE_SEGMENTS, &meshes)?;
                vertices = within_vertex_cap(&field, vertices, &mesh)?;
                let shape = SharedShape::convex_hull(&mesh.positions)
                    .ok_or_else(|| Error::invalid(field.clone(), "degenerate geometry"))?;
                shapes.push(LinkShape {
                    link: link.name.clone(),
                    origin: crate::urdf::pose(&c.origin)
                        .map_err(|e| e.within(&format!("{field}.origin")))?,
                    shape,
                    mesh: Arc::new(mesh),
                });
            }
        }
        Ok(Gripper {
            path: path.to_path_buf(),
            name: robot.name.clone(),
            robot,
            spec,
            fingers,
            tcp,
            shapes,
            meshes,
        })
    }

    /// Widest opening between the finger pads.
    pub fn max_opening(&self) -> f32 {
        self.fingers[0].upper + self.fingers[1].upper
    }

    /// The box around both fingers' collision geometry, fully open, in the tool-centre frame
    /// (x the closing axis, z the approach): where the pads sweep when they close.
    pub fn finger_bounds(&self) -> (Vec3, Vec3) {
        let palm = self.palm_pose(&Pose::IDENTITY);
        let open = [self.fingers[0].upper, self.fingers[1].upper];
        let poses = self.link_poses(&palm, open);
        let mut bounds = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for s in &self.shapes {
            if !self.fingers.iter().any(|f| f.link == s.link) {
                continue;
            }
            let Some(link) = poses.get(&s.link) else {
                continue;
            };
            let pose = link.compose(&s.origin);
            for &v in &s.mesh.positions {
                let p = pose.transform_point(v);
                bounds = (bounds.0.min(p), bounds.1.max(p));
            }
        }
        bounds
    }

    /// Palm pose (world) that puts the tool centre at `tcp_pose`.
    pub fn palm_pose(&self, tcp_pose: &Pose) -> Pose {
        tcp_pose.compose(&self.tcp.inverse())
    }

    /// World poses of every link with the palm at `palm` and finger values `q`.
    pub fn link_poses(&self, palm: &Pose, q: [f32; 2]) -> HashMap<String, Pose> {
        let mut poses = HashMap::new();
        poses.insert(self.spec.palm_link.clone(), *palm);
        // Links below the palm through fixed joints, or the fingers at their values. The graph
        // was checked to be a tree at load; a link already placed is not walked again anyway.
        let mut frontier = vec![(self.spec.palm_link.clone(), *palm)];
        while let Some((parent, parent_pose)) = frontier.pop() {
            for j in self.robot.joints.iter().filter(|j| j.parent.link == parent) {
                if poses.contains_key(&j.child.link) {
                    continue;
                }
                let local = match self.fingers.iter().position(|f| f.joint == j.name) {
                    Some(i) => self.fingers[i].link_pose(q[i]),
                    None => crate::urdf::pose(&j.origin).unwrap_or(Pose::IDENTITY),
                };
                let pose = parent_pose.compose(&local);
                poses.insert(j.child.link.clone(), pose);
                frontier.push((j.child.link.clone(), pose));
            }
        }
        poses
    }

    /// Collision shapes placed in the world for palm pose `palm` and finger values `q`.
    pub fn placed_shapes(&self, palm: &Pose, q: [f32; 2]) -> Vec<(Pose, SharedShape)> {
        let poses = self.link_poses(palm, q);
        self.shapes
            .iter()
            .filter_map(|s| {
                poses
                    .get(&s.link)
                    .map(|p| (p.compose(&s.origin), s.shape.clone()))
            })
            .collect()
    }

    /// The collision geometry as one mesh placed for palm pose `palm` and finger values `q`.
    pub fn collision_mesh(&self, palm: &Pose, q: [f32; 2]) -> TriMesh {
        let poses = self.link_poses(palm, q);
        let mut out = TriMesh::default();
        for s in &self.shapes {
            if let Some(p) = poses.get(&s.link) {
                let mut part = (*s.mesh).clone();
                // Normals out of every part, whatever winding its file used.
                if part.volume() < 0.0 {
                    part.flip_winding();
                }
                part.transform(&p.compose(&s.origin), Vec3::ONE);
                out.append(&part);
            }
        }
        out
    }

    /// Whether the gripper at (`palm`, `q`) intersects `shape` placed at `shape_pose`.
    pub fn intersects(
        &self,
        palm: &Pose,
        q: [f32; 2],
        shape: &dyn Shape,
        shape_pose: &Pose,
    ) -> bool {
        let other = crate::physics::to_rapier(shape_pose);
        self.placed_shapes(palm, q).iter().any(|(pose, s)| {
            rapier3d::parry::query::intersection_test(
                &crate::physics::to_rapier(pose),
                s.as_ref(),
                &other,
                shape,
            )
            .unwrap_or(true)
        })
    }

    /// Whether either finger's shapes, at finger values `q` with the palm at `palm`, intersect
    /// `shape` (placed at the origin).
    fn fingers_intersect(&self, palm: &Pose, q: [f32; 2], shape: &dyn Shape) -> bool {
        let poses = self.link_poses(palm, q);
        self.shapes
            .iter()
            .filter(|s| self.fingers.iter().any(|f| f.link == s.link))
            .filter_map(|s| poses.get(&s.link).map(|p| (p.compose(&s.origin), s)))
            .any(|(pose, s)| {
                rapier3d::parry::query::intersection_test(
                    &crate::physics::to_rapier(&pose),
                    s.shape.as_ref(),
                    &rapier3d::math::Pose::IDENTITY,
                    shape,
                )
                .unwrap_or(true)
            })
    }

    /// How far both fingers can close together from open, with the palm at `palm`, before the
    /// first of them comes within `margin` of `object` (placed at the origin): the free travel a
    /// grasp trial need not simulate. The closing is stepped a millimetre at a time and the first
    /// step that meets the object bisected to a micrometre or so. A gripper that closes on
    /// nothing may close all the way, less the margin.
    pub fn free_travel(&self, palm: &Pose, object: &dyn Shape, margin: f32) -> f32 {
        const STEP: f32 = 0.001;
        let open = [self.fingers[0].upper, self.fingers[1].upper];
        let range = (open[0] - self.fingers[0].lower)
            .min(open[1] - self.fingers[1].lower)
            .max(0.0);
        let meets = |s: f32| self.fingers_intersect(palm, [open[0] - s, open[1] - s], object);
        let (mut clear, mut hit) = (0.0f32, None);
        let steps = (range / STEP).ceil() as usize;
        for k in 1..=steps {
            let s = (k as f32 * STEP).min(range);
            if meets(s) {
                hit = Some(s);
                break;
            }
            clear = s;
        }
        let Some(mut hit) = hit else {
            return (range - margin).max(0.0);
        };
        for _ in 0..10 {
            let mid = 0.5 * (clear + hit);
            if meets(mid) {
                hit = mid;
            } else {
                clear = mid;
            }
        }
        (clear - margin).max(0.0)
    }

    /// Visual meshes per link (link frame), with the URDF's colours, for rendering.
    pub fn link_meshes(&self) -> Result<Vec<(String, Arc<TriMesh>)>> {
        let named: HashMap<&str, [f32; 3]> = self
            .robot
            .materials
            .iter()
            .filter_map(|m| {
                m.color.as_ref().map(|c| {
                    (
                        m.name.as_str(),
                        [c.rgba.0[0] as f32, c.rgba.0[1] as f32, c.rgba.0[2] as f32],
                    )
                })
            })
            .collect();
        let mut out = Vec::new();
        let mut vertices = 0;
        for link in &self.robot.links {
            let mut mesh = TriMesh::default();
            for (k, v) in link.visual.iter().enumerate() {
                let field = format!("link[{}].visual[{k}]", link.name);
                let mut part =
                    crate::urdf::geometry_mesh(&field, &v.geometry, SHAPE_SEGMENTS, &self.meshes)
                        .map_err(|e| e.in_file(&self.path))?;
                vertices = within_vertex_cap(&field, vertices, &part)
                    .map_err(|e| e.in_file(&self.path))?;
                let color = v.material.as_ref().and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| [c.rgba.0[0] as f32, c.rgba.0[1] as f32, c.rgba.0[2] as f32])
                        .or_else(|| named.get(m.name.as_str()).copied())
                });
                part.materials = vec![Material {
                    name: link.name.clone(),
                    color: color.unwrap_or([0.7; 3]),
                    texture: None,
                }];
                part.material = vec![0; part.triangles.len()];
                let origin = crate::urdf::pose(&v.origin)
                    .map_err(|e| e.within(&format!("{field}.origin")).in_file(&self.path))?;
                part.transform(&origin, Vec3::ONE);
                mesh.append(&part);
            }
            if !mesh.is_empty() {
                out.push((link.name.clone(), Arc::new(mesh)));
            }
        }
        Ok(out)
    }
}

/// Each mesh file the URDF names, read once from `source` and counted against
/// [`MAX_VERTICES`]; an error names the first element that names the file.
fn read_meshes(
    robot: &urdf_rs::Robot,
    source: &dyn crate::urdf::MeshSource,
) -> Result<HashMap<String, Arc<TriMesh>>> {
    let mut meshes = HashMap::new();
    let mut vertices = 0;
    for link in &robot.links {
        let visual = link
            .visual
            .iter()
            .enumerate()
            .map(|(k, v)| ("visual", k, &v.geometry));
        let collision = link.collision.iter().enumerate();
        let elements = visual.chain(collision.map(|(k, c)| ("collision", k, &c.geometry)));
        for (kind, k, geometry) in elements {
            let urdf_rs::Geometry::Mesh { filename, .. } = geometry else {
                continue;
            };
            if meshes.contains_key(filename) {
                continue;
            }
            let field = format!("link[{}].{kind}[{k}].geometry.mesh.filename", link.name);
            let mesh = source.mesh(filename).map_err(|e| e.within(&field))?;
            vertices = within_vertex_cap(&field, vertices, &mesh)?;
            meshes.insert(filename.clone(), Arc::new(mesh));
        }
    }
    Ok(meshes)
}

/// The running vertex count with `mesh` added, refused past [`MAX_VERTICES`]: every element
/// may name the same large mesh file.
fn within_vertex_cap(field: &str, so_far: usize, mesh: &TriMesh) -> Result<usize> {
    let total = so_far + mesh.positions.len();
    if total > MAX_VERTICES {
        return Err(Error::invalid(
            field,
            format!("the gripper's geometry would exceed {MAX_VERTICES} vertices"),
        ));
    }
    Ok(total)
}

/// The project's grippers' URDFs (8, 6 and 14 cm opening), compiled in, by file name: they
/// name no mesh files, so the bytes are the whole gripper ([`Gripper::from_urdf`]).
pub const SHIPPED_GRIPPERS: [(&str, &[u8]); 3] = [
    (
        "parallel_jaw_8cm.urdf",
        include_bytes!("../../assets/grippers/parallel_jaw_8cm.urdf"),
    ),
    (
        "parallel_jaw_6cm.urdf",
        include_bytes!("../../assets/grippers/parallel_jaw_6cm.urdf"),
    ),
    (
        "parallel_jaw_14cm.urdf",
        include_bytes!("../../assets/grippers/parallel_jaw_14cm.urdf"),
    ),
];

/// The entry of [`SHIPPED_GRIPPERS`] (file name, URDF) of the project's gripper of this opening;
/// an opening none has is refused.
pub fn shipped_gripper(opening_cm: u32) -> Result<(&'static str, &'static [u8])> {
    let wanted = format!("parallel_jaw_{opening_cm}cm.urdf");
    SHIPPED_GRIPPERS
        .iter()
        .find(|(name, _)| *name == wanted)
        .copied()
        .ok_or_else(|| {
            Error::invalid(
                "opening",
                format!("no shipped {opening_cm} cm gripper (8, 6 or 14)"),
            )
        })
}

/// The file name of the compiled-in gripper that `path` names, when no such file is on disk:
/// where a Bevy app finds it in its embedded source, as [`Gripper::load`] does.
pub fn compiled_in_name(path: &Path) -> Option<&'static str> {
    if path.exists() {
        return None;
    }
    SHIPPED_GRIPPERS
        .iter()
        .map(|(name, _)| *name)
        .find(|name| Path::new(SHIPPED_GRIPPER_DIR).join(name) == path)
}

/// Where a checkout keeps the project's grippers, from its root.
pub const SHIPPED_GRIPPER_DIR: &str = "assets/grippers";

/// One of the project's grippers by opening, as a path relative to a checkout's root: the file
/// where it is there, else [`Gripper::load`] uses the compiled-in copy (nothing is looked for
/// where the crate was built).
pub fn project_gripper_path(opening_cm: u32) -> PathBuf {
    Path::new(SHIPPED_GRIPPER_DIR).join(format!("parallel_jaw_{opening_cm}cm.urdf"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("nerfgrasp-gripper-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_gripper_fingerprint_tells_hands_apart_and_not_loads() {
        let eight = Gripper::shipped(8).unwrap().fingerprint();
        assert_eq!(
            eight,
            Gripper::load(project_gripper_path(8))
                .unwrap()
                .fingerprint()
        );
        assert_ne!(eight, Gripper::shipped(6).unwrap().fingerprint());
        assert_eq!(eight.len(), 16);
    }

    #[test]
    fn the_project_grippers_load() {
        for (cm, opening) in [(8, 0.08), (6, 0.06), (14, 0.14)] {
            let g = Gripper::load(project_gripper_path(cm)).unwrap();
            assert!((g.max_opening() - opening).abs() < 1e-6);
            assert!((g.tcp.translation() - Vec3::new(0.0, 0.0, 0.105)).length() < 1e-6);
            assert!((g.tcp.transform_vector(Vec3::Z) - Vec3::Z).length() < 1e-6);
            assert!((g.tcp.transform_vector(Vec3::X) - Vec3::X).length() < 1e-6);
            // Open, the pads sit `q` either side of the centre line.
            let poses = g.link_poses(&Pose::IDENTITY, [0.03, 0.03]);
            assert!((poses["left_finger"].translation().x - 0.03).abs() < 1e-6);
            assert!((poses["right_finger"].translation().x + 0.03).abs() < 1e-6);
            assert!((poses["tcp"].translation().z - 0.105).abs() < 1e-6);
            assert_eq!(g.link_meshes().unwrap().len(), 3);
            // The compiled-in copy is the same gripper, read from bytes alone.
            let file = format!("parallel_jaw_{cm}cm.urdf");
            let shipped = Gripper::shipped(cm).unwrap();
            assert_eq!((shipped.fingers, shipped.tcp), (g.fingers.clone(), g.tcp));
            assert_eq!(shipped.shapes.len(), g.shapes.len());
            assert!(shipped.path.ends_with(&file));
        }
        assert!(
            Gripper::shipped(7)
                .unwrap_err()
                .to_string()
                .contains("8, 6 or 14")
        );
    }

    /// A URDF's meshes handed over as bytes (as a Bevy asset loader does) make the same
    /// gripper as the files beside it; one missing is an error naming the element.
    #[test]
    fn meshes_from_a_source_other_than_the_disk() {
        let dir = temp("source");
        let text = std::fs::read_to_string(project_gripper_path(8))
            .unwrap()
            .replacen(
                "<box size=\"0.012 0.02 0.052\"/>",
                "<mesh filename=\"package://hand/meshes/pad.stl\"/>",
                2,
            );
        assert!(
            text.contains("pad.stl"),
            "the URDF changed: update this test"
        );
        let pad = crate::mesh::cuboid(Vec3::new(0.006, 0.01, 0.026));
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        let stl = crate::mesh::stl::to_ascii(&pad, "pad");
        std::fs::write(dir.join("meshes/pad.stl"), &stl).unwrap();
        std::fs::write(dir.join("hand.urdf"), &text).unwrap();
        let from_disk = Gripper::load(dir.join("hand.urdf")).unwrap();
        let parsed = crate::mesh::parse_file(Path::new("pad.stl"), stl.as_bytes()).unwrap();
        let meshes = HashMap::from([(
            "package://hand/meshes/pad.stl".to_string(),
            Arc::new(parsed),
        )]);
        let path = Path::new("hand.urdf");
        let given =
            Gripper::from_urdf(path, text.as_bytes(), GripperSpec::default(), &meshes).unwrap();
        assert_eq!(given.fingers, from_disk.fingers);
        let volume = |g: &Gripper| g.shapes.iter().map(|s| s.mesh.volume()).sum::<f32>();
        assert!((volume(&given) - volume(&from_disk)).abs() < 1e-9);
        let none = HashMap::<String, Arc<TriMesh>>::new();
        let err = Gripper::from_urdf(path, text.as_bytes(), GripperSpec::default(), &none)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("hand.urdf: link[")
                && err.contains("geometry.mesh.filename")
                && err.contains("pad.stl"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unusable_urdfs_are_clear_errors() {
        let dir = temp("bad");
        let err = Gripper::load(dir.join("missing.urdf"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.urdf"), "{err}");
        std::fs::write(
            dir.join("broken.urdf"),
            "<robot name='g'><link name='hand'></robot>",
        )
        .unwrap();
        let err = Gripper::load(dir.join("broken.urdf"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("broken.urdf") && err.contains("URDF"), "{err}");
        let one_finger = std::fs::read_to_string(project_gripper_path(8))
            .unwrap()
            .replace(
                "<joint name=\"right_finger_joint\" type=\"prismatic\">",
                "<joint name=\"right_finger_joint\" type=\"fixed\">",
            );
        std::fs::write(dir.join("one.urdf"), one_finger).unwrap();
        let err = Gripper::load(dir.join("one.urdf")).unwrap_err().to_string();
        assert!(
            err.contains("one.urdf") && err.contains("two prismatic"),
            "{err}"
        );
        let dangling = std::fs::read_to_string(project_gripper_path(8))
            .unwrap()
            .replace("<child link=\"tcp\"/>", "<child link=\"nowhere\"/>");
        std::fs::write(dir.join("dangling.urdf"), dangling).unwrap();
        let err = Gripper::load(dir.join("dangling.urdf"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("nowhere"), "{err}");
        let renamed = GripperSpec {
            finger_joints: ["left_finger_joint".into(), "thumb".into()],
            ..GripperSpec::default()
        };
        let err = Gripper::load_with(project_gripper_path(8), renamed)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("thumb") && err.contains("prismatic joints are"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The 8 cm gripper with `from` replaced by `to` (every occurrence), written to `dir/name`.
    fn variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
        let text = std::fs::read_to_string(project_gripper_path(8)).unwrap();
        assert!(text.contains(from), "{from:?} is not in the gripper");
        let path = dir.join(name);
        std::fs::write(&path, text.replace(from, to)).unwrap();
        path
    }

    fn load_error(path: &Path) -> String {
        Gripper::load(path).unwrap_err().to_string()
    }

    #[test]
    fn bad_numbers_are_errors_naming_file_and_field_not_panics() {
        let dir = temp("numbers");
        for (name, from, to, expected) in [
            (
                "inf.urdf",
                "upper=\"0.04\"",
                "upper=\"inf\"",
                "inf.urdf: joint[left_finger_joint].limit.upper: must be a finite number",
            ),
            (
                "nan_lower.urdf",
                "lower=\"0.0\"",
                "lower=\"NaN\"",
                "nan_lower.urdf: joint[left_finger_joint].limit.lower: must be a finite number",
            ),
            (
                "effort.urdf",
                "effort=\"20\"",
                "effort=\"-20\"",
                "effort.urdf: joint[left_finger_joint].limit.effort: must not be negative",
            ),
            (
                "mass.urdf",
                "<mass value=\"0.73\"/>",
                "<mass value=\"NaN\"/>",
                "mass.urdf: link[hand].inertial.mass: must be a finite number",
            ),
            (
                "inertia.urdf",
                "ixx=\"0.0025\"",
                "ixx=\"-0.0025\"",
                "inertia.urdf: link[hand].inertial.inertia.ixx: must not be negative",
            ),
            (
                // A negative cylinder used to reach an assertion inside parry.
                "cylinder.urdf",
                "<box size=\"0.012 0.02 0.052\"/>",
                "<cylinder radius=\"0.01\" length=\"-0.05\"/>",
                "cylinder.urdf: link[left_finger].visual[0].geometry.cylinder.length: must be positive",
            ),
            (
                "box.urdf",
                "<box size=\"0.2 0.06 0.06\"/>",
                "<box size=\"0.2 NaN 0.06\"/>",
                "box.urdf: link[hand].visual[0].geometry.box.size: must be a finite number",
            ),
            (
                "tcp.urdf",
                "<origin xyz=\"0 0 0.105\" rpy=\"0 0 0\"/>",
                "<origin xyz=\"0 0 1e39\" rpy=\"0 0 0\"/>",
                "tcp.urdf: joint[tcp_joint].origin.xyz: must be a finite number",
            ),
        ] {
            let err = load_error(&variant(&dir, name, from, to));
            assert!(err.contains(expected), "{err} (expected {expected})");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn joint_graphs_are_checked_before_any_traversal() {
        let dir = temp("graphs");
        let cycle = variant(
            &dir,
            "cycle.urdf",
            "</robot>",
            "<joint name=\"loop\" type=\"fixed\"><parent link=\"tcp\"/><child link=\"hand\"/></joint></robot>",
        );
        let err = load_error(&cycle);
        assert!(
            err.contains("cycle.urdf: joint[") && err.contains("form a cycle"),
            "{err}"
        );
        let two_parents = variant(
            &dir,
            "two.urdf",
            "</robot>",
            "<joint name=\"again\" type=\"fixed\"><parent link=\"left_finger\"/><child link=\"tcp\"/></joint></robot>",
        );
        let err = load_error(&two_parents);
        assert!(
            err.contains("joint[again]") && err.contains("already hangs from joint \"tcp_joint\""),
            "{err}"
        );
        let own = variant(
            &dir,
            "own.urdf",
            "<child link=\"tcp\"/>",
            "<child link=\"hand\"/>",
        );
        let err = load_error(&own);
        assert!(
            err.contains("joint[tcp_joint]") && err.contains("itself"),
            "{err}"
        );
        let loose = variant(
            &dir,
            "loose.urdf",
            "<link name=\"tcp\"/>",
            "<link name=\"tcp\"/><link name=\"spare\"/>",
        );
        let err = load_error(&loose);
        assert!(
            err.contains("link[spare]") && err.contains("not connected"),
            "{err}"
        );
        let off_palm = variant(
            &dir,
            "off_palm.urdf",
            "<parent link=\"hand\"/>\n    <child link=\"tcp\"/>",
            "<parent link=\"left_finger\"/>\n    <child link=\"tcp\"/>",
        );
        let err = load_error(&off_palm);
        assert!(err.contains("must hang from the palm"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_diverged_finger_value_does_not_panic() {
        let g = Gripper::load(project_gripper_path(8)).unwrap();
        assert_eq!(g.fingers[0].link_pose(f32::NAN), g.fingers[0].origin);
        let poses = g.link_poses(&Pose::IDENTITY, [f32::NAN, f32::INFINITY]);
        assert_eq!(poses.len(), g.robot.links.len());
    }

    /// A gripper whose palm is a mesh named by a ROS `package://` path loads, as the dataset
    /// importer's URDFs do: both resolve meshes through `urdf::resolve_mesh`.
    #[test]
    fn a_package_mesh_in_a_gripper_urdf_loads() {
        let dir = temp("package");
        std::fs::create_dir_all(dir.join("hand/urdf")).unwrap();
        std::fs::create_dir_all(dir.join("hand/meshes")).unwrap();
        let mesh = crate::mesh::cuboid(glam::Vec3::new(0.1, 0.03, 0.03));
        std::fs::write(
            dir.join("hand/meshes/palm.stl"),
            crate::mesh::stl::to_ascii(&mesh, "palm"),
        )
        .unwrap();
        let text = std::fs::read_to_string(project_gripper_path(8)).unwrap();
        let from = r#"<collision>
      <origin xyz="0 0 0.03"/>
      <geometry><box size="0.2 0.06 0.06"/></geometry>"#;
        assert!(text.contains(from));
        let to = r#"<collision>
      <origin xyz="0 0 0.03"/>
      <geometry><mesh filename="package://hand/meshes/palm.stl"/></geometry>"#;
        let path = dir.join("hand/urdf/gripper.urdf");
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
        let g = Gripper::load(&path).unwrap();
        let boxed = Gripper::load(project_gripper_path(8)).unwrap();
        assert_eq!(g.shapes.len(), boxed.shapes.len());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
