//! The documentation: every relative link of every Markdown file resolves inside the
//! repository, and the library crates' rustdoc builds without a warning (`missing_docs` is on
//! in each of them, so an undocumented public item fails here).

use std::path::{Path, PathBuf};
use std::process::Command;

use super::common::repo;

/// Folders of the checkout that hold no documentation of the project.
const SKIP: [&str; 4] = ["target", "out", "datasets", ".git"];

fn markdown_files(dir: &Path, top: bool, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if !(top && SKIP.contains(&name.as_str())) {
                markdown_files(&path, false, out);
            }
        } else if name.ends_with(".md") {
            out.push(path);
        }
    }
}

/// The text outside fenced code blocks and inline code spans, where links are links.
fn prose(markdown: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in markdown.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            let mut code = false;
            for c in line.chars() {
                if c == '`' {
                    code = !code;
                } else if !code {
                    out.push(c);
                }
            }
            out.push('\n');
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, spaces to hyphens, letters, digits, `-` and `_`.
fn anchor(heading: &str) -> String {
    let text: String = heading.chars().filter(|&c| c != '`').collect();
    text.trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(file: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(file).unwrap_or_default();
    let mut seen: Vec<String> = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            let base = anchor(line.trim_start_matches('#'));
            let n = seen
                .iter()
                .filter(|a| **a == base || a.starts_with(&format!("{base}-")))
                .count();
            seen.push(if n == 0 {
                base.clone()
            } else {
                format!("{base}-{n}")
            });
        }
    }
    seen
}

/// The targets of `[text](target)` links in `text`.
fn link_targets(text: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        let end = rest.find([')', '\n']).unwrap_or(rest.len());
        let target = rest[..end].trim().trim_matches(['<', '>']);
        let target = target.split_whitespace().next().unwrap_or("");
        if !target.is_empty() {
            targets.push(target.to_string());
        }
    }
    targets
}

#[test]
fn every_relative_link_resolves_inside_the_repository() {
    let root = repo().canonicalize().unwrap();
    let mut files = Vec::new();
    markdown_files(&root, true, &mut files);
    assert!(files.len() > 10, "found only {files:?}");
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in &files {
        let text = prose(&std::fs::read_to_string(file).unwrap());
        for target in link_targets(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            checked += 1;
            let (path, fragment) = target.split_once('#').unwrap_or((&target, ""));
            let dest = if path.is_empty() {
                file.clone()
            } else {
                file.parent().unwrap().join(path)
            };
            let shown = format!(
                "{}: ({target})",
                file.strip_prefix(&root).unwrap().display()
            );
            match dest.canonicalize() {
                Err(_) => broken.push(format!("{shown}: no such file")),
                Ok(d) if !d.starts_with(&root) => broken.push(format!("{shown}: outside")),
                Ok(d) => {
                    let is_md = d.extension().is_some_and(|e| e == "md");
                    if !fragment.is_empty() && is_md && !anchors(&d).iter().any(|a| a == fragment) {
                        broken.push(format!("{shown}: no heading #{fragment}"));
                    }
                }
            }
        }
    }
    assert!(checked > 100, "only {checked} links checked");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

/// `cargo doc --no-deps` over the workspace with rustdoc's warnings as errors. It shares the
/// test build's target folder (cargo releases its lock before the tests run), so in CI it costs
/// the dependencies' metadata once and the four crates' docs.
#[test]
fn the_rustdoc_builds_without_warnings() {
    let output = Command::new(env!("CARGO"))
        .args([
            "doc",
            "--no-deps",
            "--workspace",
            "--features",
            "nerfgrasp-cli/viewer",
        ])
        .env("RUSTDOCFLAGS", "-D warnings")
        .current_dir(repo())
        .output()
        .expect("cargo runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "cargo doc failed:\n{stderr}");
    assert!(!stderr.contains("warning"), "cargo doc warned:\n{stderr}");
}

#[test]
fn the_link_reader_finds_links_and_anchors() {
    assert_eq!(
        link_targets("see [a](docs/x.md#y) and [b](<c.md>) and [`e`](f \"title\")"),
        ["docs/x.md#y", "c.md", "f"]
    );
    assert_eq!(
        prose("a `[x](y)` b\n```\n[p](q)\n```\n[r](s)"),
        "a  b\n[r](s)\n"
    );
    assert_eq!(
        anchor(" Grasp evaluation (`eval grasps`)"),
        "grasp-evaluation-eval-grasps"
    );
}
