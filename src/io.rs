//! File helpers shared by every format: atomic writes (temporary file, then rename, so a killed
//! job never leaves half a file where a whole one is expected) and JSON with located errors.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Write a file atomically: `fill` writes into `<path>.tmp-<pid>`, which is synced and renamed
/// over `path` only when `fill` succeeds. Parent folders are created.
pub fn write_atomic(
    path: impl AsRef<Path>,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let path = path.as_ref();
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let tmp = temporary_sibling(path);
    let result = (|| {
        let mut file = fs::File::create(&tmp)?;
        {
            let mut buffered = std::io::BufWriter::new(&mut file);
            fill(&mut buffered)?;
            buffered.flush()?;
        }
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Write `bytes` atomically.
pub fn write_bytes_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

fn temporary_sibling(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    path.with_file_name(name)
}

/// Read a whole file, naming it in the error.
pub fn read(path: impl AsRef<Path>) -> Result<Vec<u8>> {
    let path = path.as_ref();
    fs::read(path).map_err(|e| Error::io(path, e))
}

/// Parse JSON text into `T`; errors carry `path`, line, column and the dotted field path.
pub fn parse_json<T: DeserializeOwned>(path: impl AsRef<Path>, text: &str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        Error::Parse {
            path: path.as_ref().to_path_buf(),
            line: inner.line(),
            column: inner.column(),
            field: if field == "." { String::new() } else { field },
            message: strip_location(&inner.to_string()),
        }
    })?;
    de.end().map_err(|e| Error::Parse {
        path: path.as_ref().to_path_buf(),
        line: e.line(),
        column: e.column(),
        field: String::new(),
        message: "trailing characters after the JSON value".into(),
    })?;
    Ok(value)
}

/// serde_json appends " at line L column C"; the error already carries those separately.
fn strip_location(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

/// Read and parse a JSON file.
pub fn load_json<T: DeserializeOwned>(path: impl AsRef<Path>) -> Result<T> {
    let path = path.as_ref();
    let bytes = read(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        column: 0,
        field: String::new(),
        message: format!("not UTF-8 text: {e}"),
    })?;
    parse_json(path, text)
}

/// Write `value` as pretty JSON, atomically.
pub fn save_json<T: Serialize + ?Sized>(path: impl AsRef<Path>, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::invalid("", format!("cannot serialise to JSON: {e}")))?;
    write_bytes_atomic(path, format!("{text}\n").as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug)]
    #[allow(dead_code)]
    struct Inner {
        value: f32,
    }

    #[derive(serde::Deserialize, Debug)]
    #[allow(dead_code)]
    struct Outer {
        items: Vec<Inner>,
    }

    #[test]
    fn parse_errors_carry_line_column_and_field() {
        let text = "{\n  \"items\": [\n    {\"value\": 1},\n    {\"value\": \"x\"}\n  ]\n}";
        let err = parse_json::<Outer>("f.json", text).unwrap_err();
        match err {
            Error::Parse {
                line, field, path, ..
            } => {
                assert_eq!(line, 4);
                assert_eq!(field, "items[1].value");
                assert_eq!(path, PathBuf::from("f.json"));
            }
            other => panic!("unexpected error {other}"),
        }
    }

    #[test]
    fn atomic_write_leaves_no_temporary_on_failure() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-io-{}", std::process::id()));
        let path = dir.join("out.txt");
        write_bytes_atomic(&path, b"first").unwrap();
        let failed = write_atomic(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("killed"))
        });
        assert!(failed.is_err());
        assert_eq!(fs::read(&path).unwrap(), b"first");
        let leftovers: Vec<_> = fs::read_dir(&dir).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "temporary file left behind");
        fs::remove_dir_all(&dir).unwrap();
    }
}
