//! URDFs from outside, made safe to use before anything else sees them. urdf-rs parses XML
//! recursively (a deep file overflows the stack) and takes any float (`inf`, `NaN`, negative
//! sizes that parry later asserts on), and a joint graph with a cycle makes every traversal run
//! forever. [`read`] bounds the file and its nesting, then checks every number and the joint
//! graph; both the gripper loader and the dataset importer read URDFs through it.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use urdf_rs::{Geometry, Joint, JointType, Robot};

use crate::error::{Error, Result, clipped};

/// Longest name taken from the file that an error message quotes.
const NAME_CHARS: usize = 64;

/// Largest URDF read, bytes: robot descriptions are kilobytes to a few megabytes; the parser
/// holds several copies of the tree, so the file is refused before it is read.
pub const MAX_URDF_BYTES: u64 = 16 << 20;

/// Deepest XML element nesting accepted in a URDF. A URDF needs five levels (robot, link,
/// visual, geometry, mesh); the parser recurses once per level.
pub const MAX_XML_DEPTH: usize = 64;

/// Most XML elements in a URDF: about 64 per link at [`MAX_LINKS`] links.
pub const MAX_XML_ELEMENTS: usize = 1 << 18;

/// Most links (and joints) in a URDF; the largest robots have a few hundred.
pub const MAX_LINKS: usize = 4096;

/// Most `<visual>` and `<collision>` elements in a URDF, together: each becomes a mesh.
pub const MAX_GEOMETRIES: usize = 16384;

/// Largest length, position, size or scale a URDF may give (metres, or a factor): far beyond
/// any robot, and small enough that products of a few stay finite in `f32`.
pub const MAX_LENGTH: f64 = 1.0e6;

/// Read a URDF: bounded in size and nesting, parsed, and checked by [`check`]. Errors name the
/// file, and the line and column or the field.
pub fn read(path: &Path) -> Result<Robot> {
    let bytes = crate::io::read_limited(path, MAX_URDF_BYTES)?;
    parse(path, &bytes)
}

/// [`read`] for a URDF already in memory (at most [`MAX_URDF_BYTES`]); errors name `path`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Robot> {
    if bytes.len() as u64 > MAX_URDF_BYTES {
        return Err(Error::invalid(
            "",
            format!("more than {MAX_URDF_BYTES} bytes, the most a URDF may have"),
        )
        .in_file(path));
    }
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let (line, column) = line_column(bytes, e.valid_up_to());
        Error::Parse {
            path: path.to_path_buf(),
            line,
            column,
            field: String::new(),
            message: "not UTF-8 text".into(),
        }
    })?;
    check_nesting(path, text)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        column: 0,
        field: String::new(),
        message: format!("not a readable URDF: {e}"),
    })?;
    check(&robot).map_err(|e| e.in_file(path))?;
    Ok(robot)
}

/// 1-based line and column of byte `offset`.
fn line_column(bytes: &[u8], offset: usize) -> (usize, usize) {
    let before = &bytes[..offset.min(bytes.len())];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
    let column = 1 + String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count();
    (line, column)
}

/// Where the nesting scan is, mirroring the states of the XML parser urdf-rs uses (RustyXML),
/// so that what it skips (comments, CDATA, processing instructions, attribute values) is
/// skipped here too and nothing it nests is missed.
#[derive(Clone, Copy)]
enum Scan {
    Text,
    TagOpened,
    Name,
    InTag,
    AttrName,
    ExpectValue,
    Value(u8),
    ExpectClose,
    CloseName,
    AfterCloseName,
    Pi { question: bool },
    Bang,
    CommentOpening,
    Comment { dashes: u8 },
    CommentEnd,
    CdataOpening(u8),
    Cdata { brackets: u8 },
    Doctype(u8),
}

/// Refuse XML nested deeper than [`MAX_XML_DEPTH`] or with more than [`MAX_XML_ELEMENTS`]
/// elements, in one pass without recursion, before a recursive parser sees the text.
/// Self-closing tags, comments, CDATA, processing instructions and declarations add no depth.
pub fn check_nesting(path: &Path, text: &str) -> Result<()> {
    let bytes = text.as_bytes();
    let (mut depth, mut elements) = (0usize, 0usize);
    let mut state = Scan::Text;
    for (i, &b) in bytes.iter().enumerate() {
        let space = matches!(b, b' ' | b'\t' | b'\r' | b'\n');
        state = match state {
            Scan::Text if b == b'<' => Scan::TagOpened,
            Scan::Text => Scan::Text,
            Scan::TagOpened => match b {
                b'?' => Scan::Pi { question: false },
                b'!' => Scan::Bang,
                b'/' => Scan::CloseName,
                _ => {
                    elements += 1;
                    if depth + 1 > MAX_XML_DEPTH || elements > MAX_XML_ELEMENTS {
                        let (line, column) = line_column(bytes, i.saturating_sub(1));
                        let message = if elements > MAX_XML_ELEMENTS {
                            format!(
                                "more than {MAX_XML_ELEMENTS} XML elements (the limit for a URDF)"
                            )
                        } else {
                            format!(
                                "XML elements nested more than {MAX_XML_DEPTH} deep (the limit for a URDF)"
                            )
                        };
                        return Err(Error::Parse {
                            path: path.to_path_buf(),
                            line,
                            column,
                            field: String::new(),
                            message,
                        });
                    }
                    Scan::Name
                }
            },
            Scan::Name | Scan::InTag if b == b'/' => Scan::ExpectClose,
            Scan::Name | Scan::InTag if b == b'>' => {
                depth += 1;
                Scan::Text
            }
            Scan::Name if space => Scan::InTag,
            Scan::Name => Scan::Name,
            Scan::InTag if space => Scan::InTag,
            Scan::InTag => Scan::AttrName,
            // The parser keeps `>` and `/` inside an attribute name; only `=` ends it.
            Scan::AttrName if b == b'=' => Scan::ExpectValue,
            Scan::AttrName => Scan::AttrName,
            Scan::ExpectValue if b == b'"' || b == b'\'' => Scan::Value(b),
            Scan::ExpectValue => Scan::ExpectValue,
            Scan::Value(quote) if b == quote => Scan::InTag,
            Scan::Value(quote) => Scan::Value(quote),
            // `>` in a well-formed file; anything else stops the parser there.
            Scan::ExpectClose => Scan::Text,
            Scan::CloseName if b == b'>' || space => {
                depth = depth.saturating_sub(1);
                if space {
                    Scan::AfterCloseName
                } else {
                    Scan::Text
                }
            }
            Scan::CloseName => Scan::CloseName,
            Scan::AfterCloseName if b == b'>' => Scan::Text,
            Scan::AfterCloseName => Scan::AfterCloseName,
            // The parser ends a processing instruction at the first `>` after any `?`.
            Scan::Pi { question: true } if b == b'>' => Scan::Text,
            Scan::Pi { question } => Scan::Pi {
                question: question || b == b'?',
            },
            Scan::Bang => match b {
                b'-' => Scan::CommentOpening,
                b'[' => Scan::CdataOpening(0),
                _ => Scan::Doctype(0),
            },
            Scan::CommentOpening => Scan::Comment { dashes: 0 },
            Scan::Comment { dashes } => {
                let dashes = if b == b'-' { dashes + 1 } else { 0 };
                if dashes == 2 {
                    Scan::CommentEnd
                } else {
                    Scan::Comment { dashes }
                }
            }
            Scan::CommentEnd => Scan::Text,
            // `CDATA[`: six characters.
            Scan::CdataOpening(n) if n >= 5 => Scan::Cdata { brackets: 0 },
            Scan::CdataOpening(n) => Scan::CdataOpening(n + 1),
            Scan::Cdata { brackets } if b == b']' => Scan::Cdata {
                brackets: brackets.saturating_add(1),
            },
            Scan::Cdata { brackets } if b == b'>' && brackets >= 2 => Scan::Text,
            Scan::Cdata { .. } => Scan::Cdata { brackets: 0 },
            // `OCTYPE` and a space, then anything up to the first `>`.
            Scan::Doctype(n) if n >= 7 && b == b'>' => Scan::Text,
            Scan::Doctype(n) => Scan::Doctype(n.saturating_add(1).min(7)),
        };
    }
    Ok(())
}

/// Check a parsed URDF: its sizes against the caps, every number ([`check_numbers`]) and the
/// joint graph ([`joint_order`]).
pub fn check(robot: &Robot) -> Result<()> {
    check_numbers(robot)?;
    joint_order(robot).map(|_| ())
}

/// The joints in an order where each comes after the joint its parent link hangs from, once
/// the graph is checked to be one tree: every joint's links exist, no joint joins a link to
/// itself, no link has two parents, there is no cycle and every link hangs from one root.
/// Link and joint names must be unique. Nothing here recurses or follows a cycle.
pub fn joint_order(robot: &Robot) -> Result<Vec<&Joint>> {
    if robot.links.is_empty() {
        return Err(Error::invalid("link", "the URDF defines no links"));
    }
    for (field, count) in [("link", robot.links.len()), ("joint", robot.joints.len())] {
        if count > MAX_LINKS {
            return Err(Error::invalid(
                field,
                format!("{count} {field}s; a URDF may have at most {MAX_LINKS}"),
            ));
        }
    }
    let mut link_index: HashMap<&str, usize> = HashMap::with_capacity(robot.links.len());
    for (i, link) in robot.links.iter().enumerate() {
        if link_index.insert(link.name.as_str(), i).is_some() {
            return Err(Error::invalid(
                format!("link[{}]", link.name),
                "is defined twice; link names must be unique",
            ));
        }
    }
    let mut joint_names = HashSet::with_capacity(robot.joints.len());
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut below: Vec<Vec<(usize, usize)>> = vec![Vec::new(); robot.links.len()];
    let mut parent_of_joint = Vec::with_capacity(robot.joints.len());
    for (j, joint) in robot.joints.iter().enumerate() {
        let field = format!("joint[{}]", joint.name);
        if !joint_names.insert(joint.name.as_str()) {
            return Err(Error::invalid(
                field,
                "is defined twice; joint names must be unique",
            ));
        }
        let end = |which: &str, name: &str| {
            link_index.get(name).copied().ok_or_else(|| {
                Error::invalid(
                    format!("{field}.{which}.link"),
                    format!(
                        "refers to link {:?}, which the URDF does not define",
                        clipped(name, NAME_CHARS)
                    ),
                )
            })
        };
        let parent = end("parent", &joint.parent.link)?;
        let child = end("child", &joint.child.link)?;
        if parent == child {
            return Err(Error::invalid(
                field,
                format!(
                    "joins link {:?} to itself",
                    clipped(&joint.child.link, NAME_CHARS)
                ),
            ));
        }
        if let Some(other) = parent_joint[child] {
            return Err(Error::invalid(
                field,
                format!(
                    "link {:?} already hangs from joint {:?}; a link has one parent",
                    clipped(&joint.child.link, NAME_CHARS),
                    clipped(&robot.joints[other].name, NAME_CHARS)
                ),
            ));
        }
        parent_joint[child] = Some(j);
        below[parent].push((j, child));
        parent_of_joint.push(parent);
    }
    // Walk down from the roots; a link not reached hangs in a cycle.
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&l| parent_joint[l].is_none())
        .collect();
    let mut reached = vec![false; robot.links.len()];
    let mut order = Vec::with_capacity(robot.joints.len());
    let mut stack = roots.clone();
    for &root in &roots {
        reached[root] = true;
    }
    while let Some(link) = stack.pop() {
        for &(j, child) in &below[link] {
            reached[child] = true;
            order.push(&robot.joints[j]);
            stack.push(child);
        }
    }
    if let Some(start) = reached.iter().position(|&r| !r) {
        return Err(cycle_error(robot, start, &parent_joint, &parent_of_joint));
    }
    if let [root, other, ..] = roots.as_slice() {
        return Err(Error::invalid(
            format!("link[{}]", robot.links[*other].name),
            format!(
                "is not connected to the root link {:?} by any joint; a URDF is one tree",
                clipped(&robot.links[*root].name, NAME_CHARS)
            ),
        ));
    }
    Ok(order)
}

/// The cycle above `start`, a link no root reaches: every link above it has a parent, so
/// walking up (at most once per link) returns to a link already seen.
fn cycle_error(
    robot: &Robot,
    start: usize,
    parent_joint: &[Option<usize>],
    parent_of_joint: &[usize],
) -> Error {
    let mut seen_at = vec![usize::MAX; robot.links.len()];
    let mut path = Vec::new();
    let mut link = start;
    while seen_at[link] == usize::MAX {
        let Some(j) = parent_joint[link] else {
            break;
        };
        seen_at[link] = path.len();
        path.push(j);
        link = parent_of_joint[j];
    }
    let cycle = path.get(seen_at[link]..).unwrap_or(&path[..]);
    // Parents first, as a reader follows the URDF.
    let names: Vec<String> = cycle
        .iter()
        .rev()
        .map(|&j| clipped(&robot.joints[j].name, NAME_CHARS).into_owned())
        .collect();
    let shown = if names.len() > 8 {
        format!("{} → … ({} joints)", names[..8].join(" → "), names.len())
    } else {
        names.join(" → ")
    };
    Error::invalid(
        format!("joint[{}]", names.first().map_or("", String::as_str)),
        format!(
            "the joints {shown} form a cycle: link {:?} is its own ancestor",
            clipped(&robot.links[link].name, NAME_CHARS)
        ),
    )
}

/// Every number of a URDF, where it enters: finite (also once narrowed to `f32`), signs and
/// ranges as URDF defines them. Fields are named like `joint[finger].limit.upper`.
pub fn check_numbers(robot: &Robot) -> Result<()> {
    let geometries: usize = robot
        .links
        .iter()
        .map(|l| l.visual.len() + l.collision.len())
        .sum();
    if geometries > MAX_GEOMETRIES {
        return Err(Error::invalid(
            "link",
            format!(
                "{geometries} visual and collision elements; a URDF may have at most {MAX_GEOMETRIES}"
            ),
        ));
    }
    for material in &robot.materials {
        check_material(&format!("material[{}]", material.name), material)?;
    }
    for link in &robot.links {
        let field = format!("link[{}]", link.name);
        let inertial = &link.inertial;
        check_origin(&format!("{field}.inertial.origin"), &inertial.origin)?;
        non_negative(&format!("{field}.inertial.mass"), inertial.mass.value)?;
        let i = &inertial.inertia;
        for (name, value) in [("ixx", i.ixx), ("iyy", i.iyy), ("izz", i.izz)] {
            non_negative(&format!("{field}.inertial.inertia.{name}"), value)?;
        }
        for (name, value) in [("ixy", i.ixy), ("ixz", i.ixz), ("iyz", i.iyz)] {
            finite(&format!("{field}.inertial.inertia.{name}"), value)?;
        }
        for (k, visual) in link.visual.iter().enumerate() {
            let field = format!("{field}.visual[{k}]");
            check_origin(&format!("{field}.origin"), &visual.origin)?;
            check_geometry(&format!("{field}.geometry"), &visual.geometry)?;
            if let Some(material) = &visual.material {
                check_material(&format!("{field}.material"), material)?;
            }
        }
        for (k, collision) in link.collision.iter().enumerate() {
            let field = format!("{field}.collision[{k}]");
            check_origin(&format!("{field}.origin"), &collision.origin)?;
            check_geometry(&format!("{field}.geometry"), &collision.geometry)?;
        }
    }
    for joint in &robot.joints {
        check_joint(joint)?;
    }
    Ok(())
}

fn check_joint(joint: &Joint) -> Result<()> {
    let field = format!("joint[{}]", joint.name);
    check_origin(&format!("{field}.origin"), &joint.origin)?;
    let axis = joint.axis.xyz.0;
    for value in axis {
        finite(&format!("{field}.axis.xyz"), value)?;
    }
    let moves_along_axis = matches!(
        joint.joint_type,
        JointType::Revolute | JointType::Continuous | JointType::Prismatic | JointType::Planar
    );
    if moves_along_axis && axis.iter().all(|&v| v as f32 == 0.0) {
        return Err(Error::invalid(
            format!("{field}.axis.xyz"),
            "must be non-zero for a joint that moves",
        ));
    }
    let limit = &joint.limit;
    length(&format!("{field}.limit.lower"), limit.lower)?;
    length(&format!("{field}.limit.upper"), limit.upper)?;
    non_negative(&format!("{field}.limit.effort"), limit.effort)?;
    non_negative(&format!("{field}.limit.velocity"), limit.velocity)?;
    let limited = matches!(joint.joint_type, JointType::Revolute | JointType::Prismatic);
    if limited && limit.lower > limit.upper {
        return Err(Error::invalid(
            format!("{field}.limit"),
            format!(
                "lower must not exceed upper, got {}..{}",
                limit.lower, limit.upper
            ),
        ));
    }
    if let Some(dynamics) = &joint.dynamics {
        non_negative(&format!("{field}.dynamics.damping"), dynamics.damping)?;
        non_negative(&format!("{field}.dynamics.friction"), dynamics.friction)?;
    }
    if let Some(mimic) = &joint.mimic {
        for (name, value) in [("multiplier", mimic.multiplier), ("offset", mimic.offset)] {
            if let Some(value) = value {
                finite(&format!("{field}.mimic.{name}"), value)?;
            }
        }
    }
    if let Some(calibration) = &joint.calibration {
        for (name, value) in [
            ("rising", calibration.rising),
            ("falling", calibration.falling),
        ] {
            if let Some(value) = value {
                finite(&format!("{field}.calibration.{name}"), value)?;
            }
        }
    }
    if let Some(safety) = &joint.safety_controller {
        let field = format!("{field}.safety_controller");
        finite(
            &format!("{field}.soft_lower_limit"),
            safety.soft_lower_limit,
        )?;
        finite(
            &format!("{field}.soft_upper_limit"),
            safety.soft_upper_limit,
        )?;
        non_negative(&format!("{field}.k_position"), safety.k_position)?;
        non_negative(&format!("{field}.k_velocity"), safety.k_velocity)?;
    }
    Ok(())
}

fn check_origin(field: &str, origin: &urdf_rs::Pose) -> Result<()> {
    for value in origin.xyz.0 {
        length(&format!("{field}.xyz"), value)?;
    }
    for value in origin.rpy.0 {
        finite(&format!("{field}.rpy"), value)?;
    }
    Ok(())
}

/// Sizes are positive (a zero or negative cylinder trips an assertion in parry); a mesh scale
/// may be negative (a mirror) but not zero.
fn check_geometry(field: &str, geometry: &Geometry) -> Result<()> {
    match geometry {
        Geometry::Box { size } => {
            for value in size.0 {
                positive(&format!("{field}.box.size"), value)?;
            }
        }
        Geometry::Cylinder { radius, length } => {
            positive(&format!("{field}.cylinder.radius"), *radius)?;
            positive(&format!("{field}.cylinder.length"), *length)?;
        }
        Geometry::Capsule { radius, length } => {
            positive(&format!("{field}.capsule.radius"), *radius)?;
            positive(&format!("{field}.capsule.length"), *length)?;
        }
        Geometry::Sphere { radius } => {
            positive(&format!("{field}.sphere.radius"), *radius)?;
        }
        Geometry::Mesh { filename, scale } => {
            if filename.trim().is_empty() {
                return Err(Error::invalid(
                    format!("{field}.mesh.filename"),
                    "must name a mesh file",
                ));
            }
            for value in scale.iter().flat_map(|s| s.0) {
                let field = format!("{field}.mesh.scale");
                length(&field, value)?;
                if value as f32 == 0.0 {
                    return Err(Error::invalid(field, "must be non-zero"));
                }
            }
        }
    }
    Ok(())
}

fn check_material(field: &str, material: &urdf_rs::Material) -> Result<()> {
    if let Some(color) = &material.color {
        for value in color.rgba.0 {
            let v = finite(&format!("{field}.color.rgba"), value)?;
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid(
                    format!("{field}.color.rgba"),
                    format!("components must lie in 0..=1, got {value}"),
                ));
            }
        }
    }
    Ok(())
}

/// `value` narrowed to `f32`, refused if it is not finite there (1e300 is finite only in f64).
fn finite(field: &str, value: f64) -> Result<f32> {
    let narrow = value as f32;
    if narrow.is_finite() {
        Ok(narrow)
    } else {
        Err(Error::invalid(
            field,
            format!("must be a finite number, got {value}"),
        ))
    }
}

/// A position or length: finite and within ±[`MAX_LENGTH`].
fn length(field: &str, value: f64) -> Result<f32> {
    let v = finite(field, value)?;
    if value.abs() > MAX_LENGTH {
        return Err(Error::invalid(
            field,
            format!("must lie within ±{MAX_LENGTH}, got {value}"),
        ));
    }
    Ok(v)
}

fn positive(field: &str, value: f64) -> Result<f32> {
    let v = length(field, value)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(
            field,
            format!("must be positive, got {value}"),
        ))
    }
}

fn non_negative(field: &str, value: f64) -> Result<f32> {
    let v = finite(field, value)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(
            field,
            format!("must not be negative, got {value}"),
        ))
    }
}

/// A URDF `origin` as a pose: translation and fixed-axis roll, pitch, yaw.
pub fn pose(origin: &urdf_rs::Pose) -> Result<crate::pose::Pose> {
    let [x, y, z] = origin.xyz.0.map(|v| v as f32);
    let [r, p, yaw] = origin.rpy.0.map(|v| v as f32);
    crate::pose::Pose::new(
        glam::Quat::from_euler(glam::EulerRot::ZYX, yaw, p, r),
        glam::Vec3::new(x, y, z),
    )
}

/// Where a URDF mesh reference (`package://pkg/path`, `file://path`, or relative to the URDF)
/// may be, most likely first: a `package://` path beside the URDF and up to three folders
/// above it, with and without its package name, as ROS workspaces lay them out. Lexical only,
/// so that the file system and a Bevy asset reader can both try them.
pub fn mesh_candidates(urdf: &Path, filename: &str) -> Vec<std::path::PathBuf> {
    let dir = urdf.parent().unwrap_or(Path::new(""));
    let mut candidates = Vec::new();
    if let Some(rest) = filename.strip_prefix("package://") {
        let after_package = rest.split_once('/').map_or(rest, |(_, r)| r);
        for base in dir.ancestors().take(4) {
            candidates.push(base.join(after_package));
            candidates.push(base.join(rest));
        }
    } else if let Some(rest) = filename.strip_prefix("file://") {
        candidates.push(std::path::PathBuf::from(rest));
    } else {
        candidates.push(dir.join(filename));
    }
    candidates
}

/// The first of [`mesh_candidates`] that is a regular file.
pub fn resolve_mesh(urdf: &Path, filename: &str) -> Option<std::path::PathBuf> {
    mesh_candidates(urdf, filename)
        .into_iter()
        .find(|c| c.is_file())
}

/// Every mesh file a URDF names (visual and collision), once each, as written.
pub fn mesh_filenames(robot: &Robot) -> std::collections::BTreeSet<String> {
    robot
        .links
        .iter()
        .flat_map(|l| {
            let visual = l.visual.iter().map(|v| &v.geometry);
            visual.chain(l.collision.iter().map(|c| &c.geometry))
        })
        .filter_map(|g| match g {
            Geometry::Mesh { filename, .. } => Some(filename.clone()),
            _ => None,
        })
        .collect()
}

/// Where a URDF's mesh files come from: the file system beside it ([`BesideUrdf`]), or meshes
/// read beforehand by whoever had the bytes (a Bevy asset loader), by the name the URDF gives.
pub trait MeshSource {
    /// The mesh `filename` (as the URDF writes it) names, unscaled, in its own frame.
    fn mesh(&self, filename: &str) -> Result<crate::mesh::TriMesh>;
}

/// Mesh files on disk, resolved against the URDF at this path ([`resolve_mesh`]).
pub struct BesideUrdf<'a>(pub &'a Path);

impl MeshSource for BesideUrdf<'_> {
    fn mesh(&self, filename: &str) -> Result<crate::mesh::TriMesh> {
        let file = resolve_mesh(self.0, filename).ok_or_else(|| {
            Error::invalid("", format!("mesh {filename:?} not found next to the URDF"))
        })?;
        crate::mesh::load_file(&file)
    }
}

impl MeshSource for HashMap<String, std::sync::Arc<crate::mesh::TriMesh>> {
    fn mesh(&self, filename: &str) -> Result<crate::mesh::TriMesh> {
        self.get(filename)
            .map(|m| m.as_ref().clone())
            .ok_or_else(|| Error::invalid("", format!("mesh {filename:?} was not loaded")))
    }
}

/// A visual or collision element's geometry as a mesh in its own frame (the caller applies the
/// element's origin and names the file), with `segments` around round shapes' axes. Sizes were
/// checked by [`read`]; a mesh file must be OBJ or STL ([`crate::mesh::load_file`]), so a URDF
/// naming a URDF cannot recurse. The gripper and the dataset importer both build their meshes
/// here.
pub fn geometry_mesh(
    field: &str,
    geometry: &Geometry,
    segments: usize,
    meshes: &dyn MeshSource,
) -> Result<crate::mesh::TriMesh> {
    use crate::mesh::primitives::{cylinder, uv_sphere};
    use glam::Vec3;
    Ok(match geometry {
        Geometry::Box { size } => {
            crate::mesh::cuboid(Vec3::from_array(size.0.map(|v| v as f32)) / 2.0)
        }
        Geometry::Sphere { radius } => uv_sphere(*radius as f32, segments / 2),
        Geometry::Cylinder { radius, length } | Geometry::Capsule { radius, length } => {
            cylinder(*radius as f32, *length as f32, segments)
        }
        Geometry::Mesh { filename, scale } => {
            let field = format!("{field}.geometry.mesh.filename");
            let mut mesh = meshes.mesh(filename).map_err(|e| e.within(&field))?;
            let s = scale
                .as_ref()
                .map_or(Vec3::ONE, |s| Vec3::from_array(s.0.map(|v| v as f32)));
            mesh.transform(&crate::pose::Pose::IDENTITY, s);
            mesh
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-urdf-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn robot(body: &str) -> String {
        format!("<robot name='r'>{body}</robot>")
    }

    fn nesting(text: &str) -> Result<()> {
        check_nesting(Path::new("deep.urdf"), text)
    }

    #[test]
    fn deep_nesting_is_refused_before_parsing() {
        let deep = format!("<robot>\n{}", "<a>".repeat(100_000));
        let err = nesting(&deep).unwrap_err().to_string();
        assert!(
            err.starts_with("deep.urdf:2:") && err.contains("nested more than 64"),
            "{err}"
        );
        // The same through `read`: a clean error, not a stack overflow in the parser.
        let dir = temp("deep");
        std::fs::write(dir.join("deep.urdf"), &deep).unwrap();
        let err = read(&dir.join("deep.urdf")).unwrap_err().to_string();
        assert!(err.contains("deep.urdf:2:"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn nesting_ignores_what_adds_no_depth() {
        let at_cap = format!(
            "<?xml version='1.0'?><!DOCTYPE robot>{}{}",
            "<a>".repeat(MAX_XML_DEPTH),
            "</a>".repeat(MAX_XML_DEPTH)
        );
        nesting(&at_cap).unwrap();
        let hidden = "<b/><c x='<d>'/><!-- <e><e> --><![CDATA[<f><f>]]><?pi <g> ?>";
        let wide = format!("<robot>{}</robot>", hidden.repeat(MAX_XML_DEPTH));
        nesting(&wide).unwrap();
        // Siblings do not add up: closing tags bring the depth back.
        let siblings = format!("<robot>{}</robot>", "<a></a >".repeat(10 * MAX_XML_DEPTH));
        nesting(&siblings).unwrap();
        // One more level than the cap is refused.
        let over = "<a>".repeat(MAX_XML_DEPTH + 1);
        assert!(nesting(&over).is_err());
        // A quote in a tag name starts no attribute value in the parser: the scan must not
        // skip what the parser reads as elements.
        let quote_in_name = format!("<a\"{}", "<a>".repeat(MAX_XML_DEPTH + 1));
        assert!(nesting(&quote_in_name).is_err());
    }

    #[test]
    fn oversized_and_non_regular_files_are_refused_unread() {
        let dir = temp("size");
        let big = dir.join("big.urdf");
        let file = std::fs::File::create(&big).unwrap();
        file.set_len(MAX_URDF_BYTES + 1).unwrap();
        let err = read(&big).unwrap_err().to_string();
        assert!(
            err.contains("big.urdf") && err.contains("more than"),
            "{err}"
        );
        let err = read(&dir).unwrap_err().to_string();
        assert!(err.contains("a folder"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn graph_error(joints: &str) -> String {
        let text = robot(&format!(
            "<link name='a'/><link name='b'/><link name='c'/>{joints}"
        ));
        let robot = urdf_rs::read_from_string(&text).unwrap();
        joint_order(&robot).unwrap_err().to_string()
    }

    fn joint(name: &str, parent: &str, child: &str) -> String {
        format!(
            "<joint name='{name}' type='fixed'><parent link='{parent}'/><child link='{child}'/></joint>"
        )
    }

    #[test]
    fn joint_graphs_must_be_one_tree() {
        let cycle = graph_error(&format!(
            "{}{}{}",
            joint("ab", "a", "b"),
            joint("bc", "b", "c"),
            joint("ca", "c", "a")
        ));
        assert!(cycle.contains("form a cycle"), "{cycle}");
        let cycle_below_root = graph_error(&format!(
            "{}{}",
            joint("bc", "b", "c"),
            joint("cb", "c", "b")
        ));
        assert!(cycle_below_root.contains("cycle"), "{cycle_below_root}");
        let own = graph_error(&format!(
            "{}{}",
            joint("ab", "a", "b"),
            joint("cc", "c", "c")
        ));
        assert!(
            own.starts_with("joint[cc]") && own.contains("itself"),
            "{own}"
        );
        let two = graph_error(&format!(
            "{}{}",
            joint("ab", "a", "b"),
            joint("cb", "c", "b")
        ));
        assert!(
            two.starts_with("joint[cb]") && two.contains("already hangs from joint \"ab\""),
            "{two}"
        );
        let apart = graph_error(&joint("ab", "a", "b"));
        assert!(
            apart.starts_with("link[c]") && apart.contains("not connected"),
            "{apart}"
        );
        let dangling = graph_error(&format!(
            "{}{}",
            joint("ab", "a", "b"),
            joint("bx", "b", "x")
        ));
        assert!(
            dangling.starts_with("joint[bx].child.link") && dangling.contains("\"x\""),
            "{dangling}"
        );
        let twice = graph_error(&format!("{}{}", joint("j", "a", "b"), joint("j", "a", "c")));
        assert!(
            twice.contains("joint[j]") && twice.contains("twice"),
            "{twice}"
        );

        let text = robot(&format!(
            "<link name='a'/><link name='b'/><link name='c'/>{}{}",
            joint("bc", "b", "c"),
            joint("ab", "a", "b")
        ));
        let robot = urdf_rs::read_from_string(&text).unwrap();
        let order: Vec<&str> = joint_order(&robot)
            .unwrap()
            .iter()
            .map(|j| j.name.as_str())
            .collect();
        assert_eq!(order, ["ab", "bc"], "parents first");
    }

    fn number_error(body: &str) -> String {
        let robot = urdf_rs::read_from_string(&robot(body)).unwrap();
        check_numbers(&robot).unwrap_err().to_string()
    }

    fn finger(limit: &str) -> String {
        format!(
            "<link name='hand'/><link name='f'/><joint name='finger' type='prismatic'>\
             <parent link='hand'/><child link='f'/><axis xyz='1 0 0'/>{limit}</joint>"
        )
    }

    #[test]
    fn every_number_is_checked_where_it_enters() {
        let cases = [
            (
                finger("<limit lower='0' upper='inf' effort='1' velocity='1'/>"),
                "joint[finger].limit.upper: must be a finite number",
            ),
            (
                finger("<limit lower='NaN' upper='1' effort='1' velocity='1'/>"),
                "joint[finger].limit.lower: must be a finite number",
            ),
            (
                finger("<limit lower='0' upper='1' effort='-5' velocity='1'/>"),
                "joint[finger].limit.effort: must not be negative",
            ),
            (
                finger("<limit lower='1' upper='0' effort='1' velocity='1'/>"),
                "joint[finger].limit: lower must not exceed upper",
            ),
            (
                finger("<limit lower='0' upper='1e300' effort='1' velocity='1'/>"),
                "joint[finger].limit.upper: must be a finite number",
            ),
            (
                "<link name='a'><inertial><mass value='NaN'/>\
                 <inertia ixx='1' ixy='0' ixz='0' iyy='1' iyz='0' izz='1'/></inertial></link>"
                    .into(),
                "link[a].inertial.mass: must be a finite number",
            ),
            (
                "<link name='a'><inertial><mass value='-1'/>\
                 <inertia ixx='1' ixy='0' ixz='0' iyy='1' iyz='0' izz='1'/></inertial></link>"
                    .into(),
                "link[a].inertial.mass: must not be negative",
            ),
            (
                "<link name='a'><inertial><mass value='1'/>\
                 <inertia ixx='1' ixy='0' ixz='0' iyy='-1' iyz='0' izz='1'/></inertial></link>"
                    .into(),
                "link[a].inertial.inertia.iyy: must not be negative",
            ),
            (
                "<link name='a'><collision><geometry><cylinder radius='0.1' length='-1'/>\
                 </geometry></collision></link>"
                    .into(),
                "link[a].collision[0].geometry.cylinder.length: must be positive",
            ),
            (
                "<link name='a'><visual><geometry><box size='1 NaN 1'/></geometry></visual></link>"
                    .into(),
                "link[a].visual[0].geometry.box.size: must be a finite number",
            ),
            (
                "<link name='a'><visual><geometry><sphere radius='-0'/></geometry></visual></link>"
                    .into(),
                "link[a].visual[0].geometry.sphere.radius: must be positive",
            ),
            (
                "<link name='a'><visual><geometry><mesh filename='m.obj' scale='1 inf 1'/>\
                 </geometry></visual></link>"
                    .into(),
                "link[a].visual[0].geometry.mesh.scale: must be a finite number",
            ),
            (
                "<link name='a'><visual><geometry><mesh filename='m.obj' scale='1 0 1'/>\
                 </geometry></visual></link>"
                    .into(),
                "link[a].visual[0].geometry.mesh.scale: must be non-zero",
            ),
            (
                "<link name='a'><visual><origin xyz='0 NaN 0'/><geometry><sphere radius='1'/>\
                 </geometry></visual></link>"
                    .into(),
                "link[a].visual[0].origin.xyz: must be a finite number",
            ),
            (
                "<material name='m'><color rgba='1 2 1 1'/></material><link name='a'/>".into(),
                "material[m].color.rgba: components must lie in 0..=1",
            ),
        ];
        for (body, expected) in cases {
            let err = number_error(&body);
            assert!(err.starts_with(expected), "{err} (expected {expected})");
        }
        // A mirror is a valid scale.
        let mirrored = robot(
            "<link name='a'><visual><geometry><mesh filename='m.obj' scale='-1 1 1'/>\
             </geometry></visual></link>",
        );
        check(&urdf_rs::read_from_string(&mirrored).unwrap()).unwrap();
    }

    #[test]
    fn read_names_the_file_of_a_bad_number() {
        let dir = temp("numbers");
        let path = dir.join("g.urdf");
        std::fs::write(
            &path,
            robot(&finger(
                "<limit lower='0' upper='inf' effort='1' velocity='1'/>",
            )),
        )
        .unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("g.urdf: joint[finger].limit.upper"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
