//! What the text mutations see in a text input: tokens (numbers, words, punctuation, space),
//! lines, and bracketed blocks or XML elements. One rough lexer for every text format, which
//! never fails: its input is as often broken as not.

use std::ops::Range;

use super::kinds::Flavor;

#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Tk {
    Num,
    Word,
    Punct,
    Space,
    Other,
}

#[derive(Clone, Copy)]
pub struct Tok {
    pub kind: Tk,
    pub start: usize,
    pub end: usize,
}

impl Tok {
    pub fn range(&self) -> Range<usize> {
        self.start..self.end
    }
}

/// Where a number starting at `i` ends: sign, digits, fraction, exponent.
fn number_end(b: &[u8], i: usize) -> Option<usize> {
    let digit = |k: usize| b.get(k).is_some_and(u8::is_ascii_digit);
    let mut j = i;
    if matches!(b[j], b'-' | b'+') {
        j += 1;
    }
    let int_start = j;
    while digit(j) {
        j += 1;
    }
    let mut any = j > int_start;
    if b.get(j) == Some(&b'.') && (any || digit(j + 1)) {
        j += 1;
        while digit(j) {
            j += 1;
            any = true;
        }
    }
    if !any {
        return None;
    }
    if matches!(b.get(j), Some(b'e' | b'E')) {
        let mut k = j + 1;
        if matches!(b.get(k), Some(b'-' | b'+')) {
            k += 1;
        }
        if digit(k) {
            while digit(k) {
                k += 1;
            }
            j = k;
        }
    }
    Some(j)
}

pub fn tokenize(b: &[u8]) -> Vec<Tok> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let start = i;
        let kind = if let Some(end) = number_end(b, i) {
            i = end;
            Tk::Num
        } else if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            Tk::Word
        } else if c.is_ascii_whitespace() {
            while i < b.len() && b[i].is_ascii_whitespace() {
                i += 1;
            }
            Tk::Space
        } else if c.is_ascii_punctuation() {
            i += 1;
            Tk::Punct
        } else {
            while i < b.len() && !(b[i].is_ascii_graphic() || b[i].is_ascii_whitespace()) {
                i += 1;
            }
            Tk::Other
        };
        out.push(Tok {
            kind,
            start,
            end: i,
        });
    }
    out
}

/// Whether `t` is the punctuation mark `c`.
pub fn is(src: &[u8], t: &Tok, c: u8) -> bool {
    t.kind == Tk::Punct && src[t.start] == c
}

/// Where the tokens that `keep` keeps stand in `toks`.
pub fn indices(toks: &[Tok], keep: impl Fn(&Tok) -> bool) -> Vec<usize> {
    (0..toks.len()).filter(|&i| keep(&toks[i])).collect()
}

/// Each line with its newline.
pub fn lines(src: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in src.iter().enumerate() {
        if b == b'\n' {
            out.push(start..i + 1);
            start = i + 1;
        }
    }
    if start < src.len() {
        out.push(start..src.len());
    }
    out
}

/// A bracketed block or an XML element: all of it, and what is inside.
pub struct Block {
    pub outer: Range<usize>,
    pub inner: Range<usize>,
    /// XML: the start tag and the element's name.
    pub start_tag: Range<usize>,
    pub name: Range<usize>,
    pub self_closing: bool,
}

fn bracket_blocks(src: &[u8], toks: &[Tok]) -> Vec<Block> {
    let mut stack: Vec<(u8, Tok)> = Vec::new();
    let mut out = Vec::new();
    for t in toks.iter().filter(|t| t.kind == Tk::Punct) {
        match src[t.start] {
            c @ (b'(' | b'[' | b'{') => stack.push((c, *t)),
            c @ (b')' | b']' | b'}') => {
                let opener = match c {
                    b')' => b'(',
                    b']' => b'[',
                    _ => b'{',
                };
                if stack.last().is_some_and(|(o, _)| *o == opener) {
                    let (_, open) = stack.pop().unwrap();
                    out.push(Block {
                        outer: open.start..t.end,
                        inner: open.end..t.start,
                        start_tag: open.range(),
                        name: open.range(),
                        self_closing: false,
                    });
                }
            }
            _ => {}
        }
    }
    out
}

fn xml_elements(src: &[u8], toks: &[Tok]) -> Vec<Block> {
    let mut stack: Vec<(Range<usize>, Range<usize>)> = Vec::new();
    let mut out = Vec::new();
    let mut k = 0;
    while k < toks.len() {
        if !is(src, &toks[k], b'<') {
            k += 1;
            continue;
        }
        let Some(end) = (k + 1..toks.len()).find(|&j| is(src, &toks[j], b'>')) else {
            break;
        };
        let tag = toks[k].start..toks[end].end;
        match toks.get(k + 1) {
            Some(n) if n.kind == Tk::Word => {
                if is(src, &toks[end - 1], b'/') {
                    out.push(Block {
                        outer: tag.clone(),
                        inner: tag.end..tag.end,
                        start_tag: tag,
                        name: n.range(),
                        self_closing: true,
                    });
                } else {
                    stack.push((n.range(), tag));
                }
            }
            Some(n) if is(src, n, b'/') => {
                if let Some(close) = toks.get(k + 2).filter(|t| t.kind == Tk::Word) {
                    let name = &src[close.range()];
                    if let Some(at) = stack.iter().rposition(|(n, _)| &src[n.clone()] == name) {
                        let (name, start_tag) = stack[at].clone();
                        stack.truncate(at);
                        out.push(Block {
                            outer: start_tag.start..tag.end,
                            inner: start_tag.end..tag.start,
                            start_tag,
                            name,
                            self_closing: false,
                        });
                    }
                }
            }
            // Comments, declarations, processing instructions.
            _ => {}
        }
        k = end + 1;
    }
    out
}

/// Bracketed blocks for JSON and RON, elements for XML; the line formats have none.
pub fn blocks(src: &[u8], toks: &[Tok], flavor: Flavor) -> Vec<Block> {
    match flavor {
        Flavor::Json | Flavor::Ron => bracket_blocks(src, toks),
        Flavor::Xml => xml_elements(src, toks),
        Flavor::Obj | Flavor::Mtl | Flavor::Stl => Vec::new(),
    }
}

/// Where every token but space stands in `toks`.
pub fn solid(toks: &[Tok]) -> Vec<usize> {
    indices(toks, |t| t.kind != Tk::Space)
}
