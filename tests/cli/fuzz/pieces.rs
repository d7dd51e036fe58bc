//! What the text mutations put in that means something in the format, not only in its syntax:
//! the statements, fields, joints and geometry that `structural` chooses from.

use arbitrary::Unstructured;

use super::kinds::Flavor;
use super::mutate::{ArbResult, below, find, pick, repeat_capped, splice};
use super::text::{Mutation, NUMBERS};
use super::tokens::{Tok, indices, is, lines};

/// Where a new line can go: the start of a random line.
fn line_start(src: &[u8], u: &mut Unstructured) -> ArbResult<usize> {
    let lines = lines(src);
    Ok(if lines.is_empty() {
        0
    } else {
        lines[below(u, lines.len() + 1)?.min(lines.len() - 1)].start
    })
}

const OBJ_LINES: &[&str] = &[
    "v nan nan nan",
    "v inf 0 0",
    "v 1e39 0 0",
    "v 1000001 0 0",
    "v 0 0 0 2 0 0",
    "v 0 0 0 nan 0.5 0.5",
    "v 1 2",
    "v",
    "vt nan nan",
    "vt",
    "vn nan nan nan",
    "f 1 2 3",
    "f 1 1 1",
    "f 0 0 0",
    "f 1 2 4294967296",
    "f -1 -2 -3",
    "f -100000000000 1 2",
    "f 1/99 2/1 3/1",
    "f 1//1 2//1 3//1",
    "f 1/ 2/ 3/",
    "f 1 2",
    "f",
    "mtllib model.mtl",
    "mtllib missing.mtl",
    "mtllib ../model.mtl",
    "mtllib model.obj",
    "mtllib .",
    "mtllib",
    "usemtl textured",
    "usemtl missing",
    "usemtl",
    "o",
    "s 1",
    "l 1 2",
    "curv 0 1 1 2",
];

const MTL_LINES: &[&str] = &[
    "newmtl",
    "newmtl textured",
    "newmtl fuzz",
    "Kd nan nan nan",
    "Kd 1e39 0 0",
    "Kd -1 0 0",
    "Kd 2 0 0",
    "Kd 1 1",
    "Kd",
    "map_Kd",
    "map_Kd missing.png",
    "map_Kd tex.png",
    "map_Kd -s 1 1 1 tex.png",
    "map_Kd .",
    "map_Kd model.mtl",
    "map_Kd ../tex.png",
    "Ns nan",
    "illum 2",
];

const STL_LINES: &[&str] = &[
    "solid",
    "solid fuzz",
    "endsolid",
    "facet normal nan nan nan",
    "facet normal 0 0 1",
    "outer loop",
    "endloop",
    "endfacet",
    "vertex nan nan nan",
    "vertex inf 0 0",
    "vertex 1e39 0 0",
    "vertex 1000001 0 0",
    "vertex 0 0",
    "vertex 0 0 0 0",
    "vertex",
];

/// Pieces that mean something in the format: a URDF joint that closes a cycle, odd
/// geometry, an entity bomb; a JSON member; RON extensions; OBJ, MTL and STL statements.
pub fn structural(src: &[u8], toks: &[Tok], flavor: Flavor, u: &mut Unstructured) -> Mutation {
    Ok(Some(match flavor {
        Flavor::Json => {
            let braces = indices(toks, |t| is(src, t, b'{'));
            if braces.is_empty() {
                return Ok(None);
            }
            let at = toks[*pick(u, &braces)?].end;
            let key = *pick(
                u,
                &[
                    "nest",
                    "frames",
                    "w",
                    "h",
                    "objects",
                    "grasps",
                    "__metadata__",
                    "extra",
                    "name",
                ],
            )?;
            let value = match u.int_in_range(0..=5u8)? {
                0 => number(u)?.to_string(),
                1 => "[]".into(),
                2 => "{}".into(),
                3 => "null".into(),
                4 => "\"text\"".into(),
                _ => format!("{}{}", "[".repeat(200), "]".repeat(200)),
            };
            splice(src, at..at, format!("\"{key}\": {value}, ").as_bytes())
        }
        Flavor::Ron => {
            if u.arbitrary::<bool>()? {
                let extensions = *pick(
                    u,
                    &[
                        "implicit_some",
                        "unwrap_newtypes",
                        "unwrap_variant_newtypes",
                        "explicit_struct_names",
                        "implicit_some, unwrap_newtypes, unwrap_variant_newtypes",
                        "no_such_extension",
                    ],
                )?;
                [format!("#![enable({extensions})]\n").as_bytes(), src].concat()
            } else {
                let parens = indices(toks, |t| is(src, t, b'('));
                if parens.is_empty() {
                    return Ok(None);
                }
                let at = toks[*pick(u, &parens)?].end;
                let key = *pick(
                    u,
                    &[
                        "image_size",
                        "bin",
                        "objects",
                        "cameras",
                        "commands",
                        "model",
                        "name",
                        "zz",
                    ],
                )?;
                let value = match u.int_in_range(0..=5u8)? {
                    0 => number(u)?.to_string(),
                    1 => "None".into(),
                    2 => "Some(NaN)".into(),
                    3 => "[]".into(),
                    4 => "\"\"".into(),
                    _ => "Some((centre: (NaN, 0.0), inner_size: (0.4, 0.2)))".into(),
                };
                splice(src, at..at, format!("{key}: {value}, ").as_bytes())
            }
        }
        Flavor::Xml => xml_piece(src, toks, u)?,
        Flavor::Obj | Flavor::Mtl | Flavor::Stl => {
            let list = match flavor {
                Flavor::Obj => OBJ_LINES,
                Flavor::Mtl => MTL_LINES,
                _ => STL_LINES,
            };
            let line = if flavor == Flavor::Obj && u.ratio(1u8, 16u8)? {
                // One face with 100,000 corners: a fan of 99,998 triangles.
                format!("f{}\n", " 1 2 3".repeat(33_334))
            } else {
                format!("{}\n", pick(u, list)?)
            };
            let at = line_start(src, u)?;
            let times = *pick(u, &[1usize, 1, 1, 1000])?;
            splice(src, at..at, &repeat_capped(line.as_bytes(), times))
        }
    }))
}

/// A number for a new field: odd or ordinary.
fn number(u: &mut Unstructured) -> ArbResult<&'static str> {
    Ok(if u.arbitrary::<bool>()? {
        *pick(u, NUMBERS)?
    } else {
        *pick(u, &["0.05", "0.1", "1", "-0.05", "0"])?
    })
}

/// URDF geometry with odd sizes, or a mesh file that is missing, of another format, a
/// URDF, outside the folder.
fn geometry(u: &mut Unstructured) -> ArbResult<String> {
    let (n1, n2, n3) = (number(u)?, number(u)?, number(u)?);
    Ok(match u.int_in_range(0..=4u8)? {
        0 => format!("<box size=\"{n1} {n2} {n3}\"/>"),
        1 => format!("<cylinder radius=\"{n1}\" length=\"{n2}\"/>"),
        2 => format!("<sphere radius=\"{n1}\"/>"),
        3 => format!("<capsule radius=\"{n1}\" length=\"{n2}\"/>"),
        _ => {
            let file = *pick(
                u,
                &[
                    "part.obj",
                    "part.stl",
                    "missing.obj",
                    "robot.urdf",
                    "gripper.urdf",
                    "../part.obj",
                    "",
                    ".",
                    "part.OBJ",
                    "package://x/part.obj",
                    "file://part.obj",
                ],
            )?;
            format!("<mesh filename=\"{file}\" scale=\"{n1} {n2} {n3}\"/>")
        }
    })
}

fn xml_piece(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    // Link names, from `<link name="...">`.
    let mut links: Vec<String> = Vec::new();
    let mut from = 0;
    while let Some(at) = find(src, b"<link name=\"", from) {
        let start = at + b"<link name=\"".len();
        let end = find(src, b"\"", start).unwrap_or(src.len());
        links.push(String::from_utf8_lossy(&src[start..end]).into_owned());
        from = end;
    }
    links.push("missing".into());
    let a = pick(u, &links)?.clone();
    let b = pick(u, &links)?.clone();
    let end = find(src, b"</robot>", 0).unwrap_or(src.len());
    let before_end = |piece: String| splice(src, end..end, format!("{piece}\n").as_bytes());
    Ok(match u.int_in_range(0..=7u8)? {
        // A joint between any two links: a cycle, a self-joint, a second parent, a
        // missing link.
        0 | 1 => {
            let kind = *pick(
                u,
                &[
                    "fixed",
                    "prismatic",
                    "revolute",
                    "continuous",
                    "floating",
                    "planar",
                ],
            )?;
            before_end(format!(
                "<joint name=\"fuzz_joint\" type=\"{kind}\"><parent link=\"{a}\"/><child \
                 link=\"{b}\"/><limit lower=\"{}\" upper=\"{}\" effort=\"{}\" \
                 velocity=\"1\"/></joint>",
                number(u)?,
                number(u)?,
                number(u)?
            ))
        }
        // A link of the same name, or one joined to nothing.
        2 => before_end(format!("<link name=\"{a}\"/><link name=\"fuzz_orphan\"/>")),
        // A link with odd collision and visual geometry and mass.
        3 | 4 => {
            let (collision, visual) = (geometry(u)?, geometry(u)?);
            let (m, i1, i2) = (number(u)?, number(u)?, number(u)?);
            before_end(format!(
                "<link name=\"fuzz_link\"><inertial><mass value=\"{m}\"/><inertia \
                 ixx=\"{i1}\" ixy=\"0\" ixz=\"0\" iyy=\"{i2}\" iyz=\"0\" izz=\"{i1}\"/>\
                 </inertial><visual><geometry>{visual}</geometry><material \
                 name=\"fuzz\"><color rgba=\"{m} {i1} {i2} 1\"/></material></visual>\
                 <collision><origin xyz=\"{i1} 0 0\" rpy=\"{i2} 0 0\"/><geometry>\
                 {collision}</geometry></collision></link><joint name=\"fuzz_link_joint\" \
                 type=\"fixed\"><parent link=\"{a}\"/><child link=\"fuzz_link\"/></joint>"
            ))
        }
        // An entity that expands a thousandfold.
        5 => {
            let doctype = b"<!DOCTYPE robot [<!ENTITY a \"aaaaaaaaaaaaaaaaaaaa\"><!ENTITY b \
                \"&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;\"><!ENTITY c \"&b;&b;&b;&b;&b;&b;&b;&b;&b;\
                &b;\">]>\n";
            let with = before_end("<link name=\"&c;\"/>".into());
            let at = find(&with, b"?>", 0).map_or(0, |i| i + 2);
            splice(&with, at..at, doctype)
        }
        // Markup the nesting check must skip as the XML parser does.
        _ => {
            let tags = indices(toks, |t| is(src, t, b'>'));
            let at = if tags.is_empty() {
                0
            } else {
                toks[*pick(u, &tags)?].end
            };
            let piece = *pick(
                u,
                &[
                    "<!-- <link> -->",
                    "<![CDATA[<link><link>]]>",
                    "<?pi <link> ?>",
                    "<!-- -- -->",
                    "<![CDATA[",
                    "<!--",
                    "<?",
                    "<a b='>'><c d=\"<\"/></a>",
                ],
            )?;
            splice(src, at..at, piece.as_bytes())
        }
    })
}
