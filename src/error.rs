//! One error type for the whole library. Every variant names where the problem is: the file,
//! the line and column where a parser knows them, and the field.

use std::fmt;
use std::path::{Path, PathBuf};

/// Result alias used across the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong, phrased for the person who has to fix the input. Cloned as a
/// value (an I/O error is shared), so that an app can hand one to every request it fails.
#[derive(Clone, Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error, shared so that the error can be cloned.
        #[source]
        source: std::sync::Arc<std::io::Error>,
    },
    /// A JSON (or other text) file could not be parsed into the expected shape.
    #[error("{}:{line}:{column}: {field}{message}", path.display(), field = FieldPrefix(field))]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line of the problem, from 1.
        line: usize,
        /// Column of the problem, from 1 (0 where not known).
        column: usize,
        /// Dotted path of the field, e.g. `objects[1].volume.box.half_extents`; empty at top level.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A value is well-formed but not acceptable (zero extents, NaN, non-rigid pose, ...).
    #[error("{}{field}{message}", FileSuffix(file), field = FieldPrefix(field))]
    Invalid {
        /// The file the value came from (`None`: not known, or not from a file).
        file: Option<PathBuf>,
        /// Dotted path of the field, as in `Parse`; empty at top level.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{}: {message}", path.display())]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A weights file is missing, truncated, corrupt or made for another configuration.
    #[error("{}: {message}", path.display())]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A tensor computation failed inside the burn backend.
    #[error("tensor backend: {0}")]
    Backend(String),
}

struct FieldPrefix<'a>(&'a str);

impl fmt::Display for FieldPrefix<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            Ok(())
        } else {
            write!(f, "{}: ", clipped(self.0, MAX_FIELD_CHARS))
        }
    }
}

/// Longest field path an error shows: a name taken from a file can be megabytes long.
const MAX_FIELD_CHARS: usize = 240;

/// `text` cut to at most `max` characters, its middle elided.
pub fn clipped(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    let n = text.chars().count();
    if n <= max {
        return text.into();
    }
    let keep = max.saturating_sub(1) / 2;
    let head: String = text.chars().take(keep).collect();
    let tail: String = text.chars().skip(n - keep).collect();
    format!("{head}…{tail}").into()
}

/// Names from a file listed in an error: the first few, each clipped, and how many more.
pub fn listing(names: &[&str]) -> String {
    const SHOWN: usize = 8;
    let mut out: Vec<String> = names
        .iter()
        .take(SHOWN)
        .map(|n| format!("{:?}", clipped(n, 64)))
        .collect();
    if names.len() > SHOWN {
        out.push(format!("and {} more", names.len() - SHOWN));
    }
    format!("[{}]", out.join(", "))
}

struct FileSuffix<'a>(&'a Option<PathBuf>);

impl fmt::Display for FileSuffix<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(p) => write!(f, "{}: ", p.display()),
            None => Ok(()),
        }
    }
}

impl Error {
    /// An invalid value at `field`, not yet tied to a file.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            file: None,
            field: field.into(),
            message: message.into(),
        }
    }

    /// An I/O failure on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source: std::sync::Arc::new(source),
        }
    }

    /// Attach the file an `Invalid` error came from; other errors pass through.
    pub fn in_file(self, path: impl AsRef<Path>) -> Self {
        match self {
            Error::Invalid {
                file: None,
                field,
                message,
            } => Error::Invalid {
                file: Some(path.as_ref().to_path_buf()),
                field,
                message,
            },
            other => other,
        }
    }

    /// Prefix the field path of an `Invalid` error, e.g. `volume` inside `objects[2]`.
    pub fn within(self, parent: &str) -> Self {
        match self {
            Error::Invalid {
                file,
                field,
                message,
            } => Error::Invalid {
                file,
                field: join_field(parent, &field),
                message,
            },
            other => other,
        }
    }
}

fn join_field(parent: &str, child: &str) -> String {
    match (parent.is_empty(), child.is_empty()) {
        (true, _) => child.to_string(),
        (false, true) => parent.to_string(),
        (false, false) if child.starts_with('[') => format!("{parent}{child}"),
        (false, false) => format!("{parent}.{child}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Names and fields taken from a file are shown clipped, so a megabyte-long name cannot
    /// make a megabyte-long message.
    #[test]
    fn long_names_are_clipped_in_messages() {
        assert_eq!(clipped("short", 10), "short");
        let long = "x".repeat(1000);
        let cut = clipped(&long, 11);
        assert_eq!(cut, "xxxxx…xxxxx");
        let field = format!("link[{long}]");
        let message = Error::invalid(field, "defined twice").to_string();
        assert!(message.chars().count() < 300, "{message}");
        assert!(message.starts_with("link[xxx") && message.ends_with("xxx]: defined twice"));
        let names: Vec<String> = (0..20).map(|i| format!("l{i}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        assert_eq!(listing(&names[..2]), "[\"l0\", \"l1\"]");
        assert!(listing(&names).ends_with("\"l7\", and 12 more]"));
    }

    #[test]
    fn messages_name_file_and_field() {
        let e = Error::invalid("half_extents", "must be positive, got 0")
            .within("volume")
            .within("objects[1]")
            .in_file("scene.json");
        assert_eq!(
            e.to_string(),
            "scene.json: objects[1].volume.half_extents: must be positive, got 0"
        );
        let e = Error::Parse {
            path: "s.json".into(),
            line: 3,
            column: 7,
            field: "objects[0].pose".into(),
            message: "expected a map".into(),
        };
        assert_eq!(e.to_string(), "s.json:3:7: objects[0].pose: expected a map");
    }
}
