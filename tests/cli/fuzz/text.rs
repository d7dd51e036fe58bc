//! Mutations of text (JSON, RON, XML, OBJ, MTL, ASCII STL): numbers, words and quoted strings
//! replaced, tokens, lines and blocks deleted, duplicated and swapped, nesting, and the
//! format's own pieces (`pieces`).

use std::ops::Range;

use arbitrary::Unstructured;

use super::kinds::Flavor;
use super::mutate::{
    ArbResult, MAX_GROWTH, below, find, flip_bytes, generic, pick, repeat_capped, splice, truncate,
};
use super::pieces::structural;
use super::tokens::{Block, Tk, Tok, blocks, indices, is, lines, solid, tokenize};

/// What a text mutation makes: the new text, or `None` where the text has nothing it works on
/// (no numbers, no blocks...) and a format-blind mutation takes its place.
pub type Mutation = ArbResult<Option<Vec<u8>>>;

/// Numbers a text field may be given instead of its own.
pub const NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "Infinity",
    "-Infinity",
    "infinity",
    "-1",
    "0",
    "-0",
    "-0.0",
    "1",
    "2",
    "0.5",
    "1e39",
    "-1e39",
    "3.4028236e38",
    "1e-46",
    "4294967295",
    "4294967296",
    "-4294967296",
    "2147483648",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1e300",
    "-1e300",
    "1e309",
    "4096",
    "8192",
    "8193",
    "65536",
    "16777217",
    "1000001",
];

/// One text mutation, or a format-blind one where the text has nothing it needs (no
/// numbers, no blocks...).
pub fn mutate(src: &[u8], flavor: Flavor, u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let toks = tokenize(src);
    let out = match u.int_in_range(0..=20u8)? {
        0..=2 => replace_number(src, &toks, u)?,
        3 => perturb_number(src, &toks, u)?,
        4 => replace_word(src, &toks, u)?,
        5 => replace_quoted(src, &toks, u)?,
        6 => swap_tokens(src, &toks, u)?,
        7 => delete_token(src, &toks, u)?,
        8 => duplicate_token(src, &toks, flavor, u)?,
        9 => delete_lines(src, u)?,
        10 => duplicate_lines(src, u)?,
        11 => swap_lines(src, u)?,
        12 => delete_block(src, &toks, flavor, u)?,
        13 => duplicate_block(src, &toks, flavor, u)?,
        14 | 15 => nest(src, &toks, flavor, u)?,
        16 | 17 => structural(src, &toks, flavor, u)?,
        18 => Some(insert_snippet(src, u)?),
        19 => Some(truncate(src, u)?),
        _ => Some(flip_bytes(src, u)?),
    };
    match out {
        Some(out) => Ok(out),
        None => generic(src, u),
    }
}

/// A number becomes NaN, inf, a huge or negative value, 400 digits...; sometimes every
/// number of its line (`v nan nan nan`).
fn replace_number(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let numbers = indices(toks, |t| t.kind == Tk::Num);
    if numbers.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &numbers)?];
    let value: Vec<u8> = if u.ratio(1u8, 12u8)? {
        b"9".repeat(400)
    } else {
        pick(u, NUMBERS)?.as_bytes().to_vec()
    };
    if !u.ratio(1u8, 4u8)? {
        return Ok(Some(splice(src, t.range(), &value)));
    }
    let line_start = src[..t.start]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let line_end = find(src, b"\n", t.start).unwrap_or(src.len());
    // In one pass: a line can hold 100,000 numbers (a face with that many corners).
    let mut budget = MAX_GROWTH / value.len().max(1);
    let mut out = Vec::with_capacity(src.len());
    let mut copied = 0;
    for &i in &numbers {
        let n = toks[i];
        if n.start >= line_start && n.end <= line_end && budget > 0 {
            out.extend_from_slice(&src[copied..n.start]);
            out.extend_from_slice(&value);
            copied = n.end;
            budget -= 1;
        }
    }
    out.extend_from_slice(&src[copied..]);
    Ok(Some(out))
}

/// A number negated, scaled by 1e6 or 1e30, off by one, past 2³²...
fn perturb_number(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let numbers = indices(toks, |t| t.kind == Tk::Num);
    if numbers.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &numbers)?];
    let x: f64 = std::str::from_utf8(&src[t.range()])
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0);
    let y = match u.int_in_range(0..=7u8)? {
        0 => -x,
        1 => x * 1e6,
        2 => x * 1e30,
        3 => x + 1.0,
        4 => x - 1.0,
        5 => x / 1e6,
        6 => x + 4_294_967_296.0,
        _ => x.trunc(),
    };
    let text = if y.fract() == 0.0 && y.abs() < 1e18 {
        format!("{}", y as i64)
    } else {
        format!("{y}")
    };
    Ok(Some(splice(src, t.range(), text.as_bytes())))
}

const WORDS: &[&str] = &[
    "NaN",
    "inf",
    "true",
    "false",
    "null",
    "None",
    "Some",
    "x",
    "box",
    "sphere",
    "cylinder",
    "mesh",
    "F32",
    "prismatic",
    "revolute",
    "continuous",
    "fixed",
    "floating",
    "planar",
];

/// A word becomes another word of the file (a field name, an enum variant, a keyword) or
/// a keyword of some format.
fn replace_word(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let words = indices(toks, |t| t.kind == Tk::Word);
    if words.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &words)?];
    let with: Vec<u8> = if u.arbitrary::<bool>()? {
        src[toks[*pick(u, &words)?].range()].to_vec()
    } else {
        pick(u, WORDS)?.as_bytes().to_vec()
    };
    Ok(Some(splice(src, t.range(), &with)))
}

const STRINGS: &[&str] = &[
    "",
    " ",
    ".",
    "..",
    "./",
    "../escape.png",
    "/nonexistent/absolute.png",
    "a/../../b.png",
    "summary.json",
    "script.ron",
    "out/recording.rrd",
    "NaN",
    "\\u0000",
    "\\ud800",
    "\\",
    "é",
    "file://part.obj",
    "package://x/part.obj",
];

/// What is between two quotes becomes another quoted string of the file (a link name, an
/// object or camera name, a key) or a path that tries to leave its folder.
fn replace_quoted(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let quotes = indices(toks, |t| {
        is(src, t, b'"') && (t.start == 0 || src[t.start - 1] != b'\\')
    });
    let spans: Vec<Range<usize>> = quotes
        .chunks_exact(2)
        .map(|pair| toks[pair[0]].end..toks[pair[1]].start)
        .collect();
    if spans.is_empty() {
        return Ok(None);
    }
    let span = pick(u, &spans)?.clone();
    let with: Vec<u8> = match u.int_in_range(0..=4u8)? {
        0 | 1 => src[pick(u, &spans)?.clone()].to_vec(),
        2 => b"a".repeat(70_000),
        _ => pick(u, STRINGS)?.as_bytes().to_vec(),
    };
    Ok(Some(splice(src, span, &with)))
}

fn swap_tokens(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let solid = solid(toks);
    if solid.len() < 2 {
        return Ok(None);
    }
    let (a, b) = (*pick(u, &solid)?, *pick(u, &solid)?);
    let (a, b) = (toks[a.min(b)], toks[a.max(b)]);
    if a.start == b.start {
        return Ok(None);
    }
    Ok(Some(
        [
            &src[..a.start],
            &src[b.range()],
            &src[a.end..b.start],
            &src[a.range()],
            &src[b.end..],
        ]
        .concat(),
    ))
}

fn delete_token(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> Mutation {
    let solid = solid(toks);
    if solid.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &solid)?];
    Ok(Some(splice(src, t.range(), b"")))
}

fn duplicate_token(src: &[u8], toks: &[Tok], flavor: Flavor, u: &mut Unstructured) -> Mutation {
    let solid = solid(toks);
    if solid.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &solid)?];
    let times = *pick(u, &[1usize, 2, 100, 10_000])?;
    let sep: &[u8] = if flavor == Flavor::Json || flavor == Flavor::Ron {
        b", "
    } else {
        b" "
    };
    let piece = [sep, &src[t.range()]].concat();
    Ok(Some(splice(
        src,
        t.end..t.end,
        &repeat_capped(&piece, times),
    )))
}

fn delete_lines(src: &[u8], u: &mut Unstructured) -> Mutation {
    let lines = lines(src);
    if lines.is_empty() {
        return Ok(None);
    }
    let a = below(u, lines.len())?;
    let b = (a + below(u, 4)?).min(lines.len() - 1);
    Ok(Some(splice(src, lines[a].start..lines[b].end, b"")))
}

fn duplicate_lines(src: &[u8], u: &mut Unstructured) -> Mutation {
    let lines = lines(src);
    if lines.is_empty() {
        return Ok(None);
    }
    let a = below(u, lines.len())?;
    let b = (a + below(u, 8)?).min(lines.len() - 1);
    let mut piece = src[lines[a].start..lines[b].end].to_vec();
    if piece.last() != Some(&b'\n') {
        piece.push(b'\n');
    }
    let times = *pick(u, &[1usize, 2, 10, 100, 1000, 100_000])?;
    let at = lines[b].end;
    let mut out = src[..at].to_vec();
    if out.last().is_some_and(|&c| c != b'\n') {
        out.push(b'\n');
    }
    out.extend(repeat_capped(&piece, times));
    out.extend_from_slice(&src[at..]);
    Ok(Some(out))
}

fn swap_lines(src: &[u8], u: &mut Unstructured) -> Mutation {
    let lines = lines(src);
    if lines.len() < 2 {
        return Ok(None);
    }
    let mut order: Vec<Range<usize>> = lines.clone();
    let (a, b) = (below(u, lines.len())?, below(u, lines.len())?);
    order.swap(a, b);
    let mut out = Vec::with_capacity(src.len() + 1);
    for line in order {
        out.extend_from_slice(&src[line]);
        if out.last() != Some(&b'\n') {
            out.push(b'\n');
        }
    }
    Ok(Some(out))
}

/// A block or element goes, or only its content.
fn delete_block(src: &[u8], toks: &[Tok], flavor: Flavor, u: &mut Unstructured) -> Mutation {
    let blocks = blocks(src, toks, flavor);
    if blocks.is_empty() {
        return Ok(None);
    }
    let block = pick(u, &blocks)?;
    let range = if u.arbitrary::<bool>()? {
        block.outer.clone()
    } else {
        block.inner.clone()
    };
    Ok(Some(splice(src, range, b"")))
}

/// What goes between a block and its copies.
fn separator(flavor: Flavor) -> &'static [u8] {
    match flavor {
        Flavor::Json | Flavor::Ron => b", ",
        Flavor::Xml | Flavor::Obj | Flavor::Mtl | Flavor::Stl => b"\n",
    }
}

/// A block or element repeated, up to 100,000 times (an array that long, 100,000 links).
fn duplicate_block(src: &[u8], toks: &[Tok], flavor: Flavor, u: &mut Unstructured) -> Mutation {
    let blocks = blocks(src, toks, flavor);
    if blocks.is_empty() {
        return Ok(None);
    }
    let block = pick(u, &blocks)?;
    let times = *pick(u, &[1usize, 2, 10, 1000, 100_000])?;
    let piece = [separator(flavor), &src[block.outer.clone()]].concat();
    let at = block.outer.end;
    Ok(Some(splice(src, at..at, &repeat_capped(&piece, times))))
}

/// Nesting, up to 100,000 deep: a token, an element or the whole document wrapped, or
/// openers without their closers, or an empty nest put in.
fn nest(src: &[u8], toks: &[Tok], flavor: Flavor, u: &mut Unstructured) -> Mutation {
    let pairs: &[(&str, &str)] = match flavor {
        Flavor::Json => &[("[", "]"), ("{\"a\": ", "}"), ("[0, ", "]")],
        Flavor::Ron => &[("[", "]"), ("(", ")"), ("Some(", ")"), ("(a: ", ")")],
        Flavor::Xml => &[
            ("<x>", "</x>"),
            ("<link>", "</link>"),
            ("<visual>", "</visual>"),
            ("<geometry>", "</geometry>"),
        ],
        Flavor::Obj | Flavor::Mtl | Flavor::Stl => return Ok(None),
    };
    let depth = *pick(u, &[2usize, 63, 64, 65, 127, 128, 129, 1000, 100_000])?;
    let (mut open, mut close) = {
        let (o, c) = *pick(u, pairs)?;
        (o.as_bytes().to_vec(), c.as_bytes().to_vec())
    };
    let mode = u.int_in_range(0..=4u8)?;
    // Where nesting goes in: before a token, or for XML after a tag.
    let places = if flavor == Flavor::Xml {
        indices(toks, |t| is(src, t, b'>'))
    } else {
        solid(toks)
    };
    if places.is_empty() {
        return Ok(None);
    }
    let t = toks[*pick(u, &places)?];
    let mut wrapped = if flavor == Flavor::Xml {
        t.end..t.end
    } else {
        t.range()
    };
    if mode == 4 {
        // An element inside copies of itself, or a token inside copies of its block.
        let blocks: Vec<Block> = blocks(src, toks, flavor)
            .into_iter()
            .filter(|b| !b.self_closing)
            .collect();
        if blocks.is_empty() {
            return Ok(None);
        }
        let b = pick(u, &blocks)?;
        open = src[b.start_tag.clone()].to_vec();
        close = if flavor == Flavor::Xml {
            [b"</".as_slice(), &src[b.name.clone()], b">"].concat()
        } else {
            src[b.inner.end..b.outer.end].to_vec()
        };
        wrapped = b.outer.clone();
    }
    let depth = depth
        .min(MAX_GROWTH / (open.len() + close.len()).max(1))
        .max(1);
    let (open, close) = (open.repeat(depth), close.repeat(depth));
    Ok(Some(match mode {
        1 => [open.as_slice(), src, &close].concat(),
        2 => splice(src, wrapped.start..wrapped.start, &open),
        3 => splice(src, wrapped.start..wrapped.start, &[open, close].concat()),
        _ => [
            &src[..wrapped.start],
            &open,
            &src[wrapped.clone()],
            &close,
            &src[wrapped.end..],
        ]
        .concat(),
    }))
}

const SNIPPETS: &[&str] = &[
    "\0",
    "\u{feff}",
    "\u{fffd}",
    "\r",
    "\r\n",
    "\n",
    "\"",
    "'",
    "\\",
    "\\u0000",
    "<",
    ">",
    "</",
    "/>",
    "]]>",
    "<!--",
    "-->",
    "<?",
    "?>",
    "&",
    "&amp;",
    "&#0;",
    "&#x110000;",
    "&nosuch;",
    "#",
    "//",
    "/*",
    "*/",
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    ",",
    ":",
    ";",
    "r#\"",
    "\"#",
    "b\"",
    "e",
    "E+",
    "-",
    "+",
    ".",
    "0x",
    "1_000",
];

/// A piece of syntax, or a byte that is not UTF-8, anywhere.
fn insert_snippet(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let at = below(u, src.len() + 1)?;
    let piece: Vec<u8> = if u.ratio(1u8, 8u8)? {
        vec![*pick(u, &[0xffu8, 0xfe, 0xc0, 0x80, 0xed])?]
    } else {
        pick(u, SNIPPETS)?.as_bytes().to_vec()
    };
    Ok(splice(src, at..at, &piece))
}
