//! File helpers shared by every format: atomic writes (temporary file, then rename, so a killed
//! job never leaves half a file where a whole one is expected), the several outputs of one
//! command written all or nothing ([`OutputSet`]), bounded reads of whole files and image
//! headers, and JSON with located errors.

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Write a file atomically: `fill` writes into `<path>.tmp-<pid>`, which is synced and renamed
/// over `path` only when `fill` succeeds. Parent folders are created. (An [`OutputSet`] of one.)
pub fn write_atomic(
    path: impl AsRef<Path>,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let mut set = OutputSet::new();
    set.write(path, fill)?;
    set.commit()
}

/// An output may replace a regular file, never a symlink (the rename would replace the link,
/// not what it points to), a device, a FIFO or a folder.
fn refuse_to_replace_non_file(path: &Path) -> Result<()> {
    match fs::symlink_metadata(path) {
        Ok(meta) if !meta.file_type().is_file() => {
            let kind = if meta.file_type().is_symlink() {
                "a symbolic link"
            } else if meta.is_dir() {
                "a folder"
            } else {
                "not a regular file (a FIFO, socket or device)"
            };
            Err(Error::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    format!("is {kind}; refusing to replace it with an output"),
                ),
            ))
        }
        _ => Ok(()),
    }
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

/// Whether `path` is named as one of [`write_atomic`]'s temporaries (`<name>.tmp-<pid>`), which
/// a killed job can leave behind.
pub fn is_temporary(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    name.rsplit_once(".tmp-").is_some_and(|(stem, pid)| {
        !stem.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
    })
}

/// `name` as a file-name part: every character but ASCII letters, digits, `-` and `_` becomes
/// `_`, so that no name can leave its folder or trip a file system over its encoding.
pub fn safe_file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// How a name fails to be a path inside its folder (see [`inside_folder`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outside {
    /// It names no file: empty, or only `.`.
    Empty,
    /// It is absolute.
    Absolute,
    /// It has a `..`.
    Parent,
}

/// `name`, as a file tells it, as a relative path inside the folder it is resolved against:
/// `.` dropped, and absolute paths and `..` refused, as they would reach outside that folder.
pub fn inside_folder(name: &str) -> std::result::Result<PathBuf, Outside> {
    let mut inside = PathBuf::new();
    for component in Path::new(name).components() {
        match component {
            std::path::Component::Normal(part) => inside.push(part),
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => return Err(Outside::Parent),
            std::path::Component::RootDir | std::path::Component::Prefix(_) => {
                return Err(Outside::Absolute);
            }
        }
    }
    if inside.as_os_str().is_empty() {
        return Err(Outside::Empty);
    }
    Ok(inside)
}

/// Largest file read whole into memory (JSON, scripts, weights, images): 256 MiB. The shipped
/// model's largest file is under 1 MiB, the LPIPS weights 10 MiB.
pub const MAX_FILE_BYTES: u64 = 256 * 1024 * 1024;

/// Most bytes one image decode may allocate: [`MAX_IMAGE_PIXELS`] at 16-bit RGBA, the widest
/// layout a PNG decodes to.
///
/// [`MAX_IMAGE_PIXELS`]: crate::camera::MAX_IMAGE_PIXELS
pub const MAX_IMAGE_DECODE_BYTES: u64 = 8 * crate::camera::MAX_IMAGE_PIXELS;

/// Refuse, from its metadata and before opening it, what is not a regular file (a FIFO blocks
/// the read, a device never ends) or is larger than `limit` bytes; its size otherwise.
pub fn check_regular_file(path: &Path, limit: u64) -> Result<u64> {
    let meta = fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        let kind = if meta.is_dir() {
            "a folder"
        } else {
            "not a regular file (a FIFO, socket or device)"
        };
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("is {kind}")),
        ));
    }
    if meta.len() > limit {
        return Err(too_large(path, meta.len(), limit));
    }
    Ok(meta.len())
}

fn too_large(path: &Path, size: u64, limit: u64) -> Error {
    Error::io(
        path,
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("is {size} bytes, more than the {limit} bytes a file read whole may have"),
        ),
    )
}

/// Read a whole file of at most [`MAX_FILE_BYTES`], naming it in the error.
pub fn read(path: impl AsRef<Path>) -> Result<Vec<u8>> {
    read_limited(path, MAX_FILE_BYTES)
}

/// Read a whole regular file of at most `limit` bytes. The size is checked from metadata
/// before opening and again while reading, for files whose metadata says 0 (`/proc`).
pub fn read_limited(path: impl AsRef<Path>, limit: u64) -> Result<Vec<u8>> {
    let path = path.as_ref();
    let size = check_regular_file(path, limit)?;
    let file = fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(too_large(path, bytes.len() as u64, limit));
    }
    Ok(bytes)
}

/// A reader for the image at `path` with the image caps as decoder limits, its format guessed
/// from its first bytes.
fn image_reader(path: &Path) -> Result<image::ImageReader<std::io::BufReader<fs::File>>> {
    check_regular_file(path, MAX_FILE_BYTES)?;
    let mut reader = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| Error::io(path, e))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(crate::camera::MAX_IMAGE_SIDE);
    limits.max_image_height = Some(crate::camera::MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_DECODE_BYTES);
    reader.limits(limits);
    Ok(reader)
}

fn image_error(path: &Path, e: image::ImageError) -> Error {
    let message = match e {
        image::ImageError::Limits(e) => format!(
            "past the image limits of {} pixels a side and {} pixels ({e})",
            crate::camera::MAX_IMAGE_SIDE,
            crate::camera::MAX_IMAGE_PIXELS
        ),
        e => e.to_string(),
    };
    Error::Image {
        path: path.to_path_buf(),
        message,
    }
}

/// An image's decoder, its header's width and height checked against the camera caps.
fn image_decoder(path: &Path) -> Result<Box<dyn image::ImageDecoder>> {
    use image::ImageDecoder;
    let decoder: Box<dyn ImageDecoder> = Box::new(
        image_reader(path)?
            .into_decoder()
            .map_err(|e| image_error(path, e))?,
    );
    let (width, height) = decoder.dimensions();
    crate::camera::check_image_size(width, height).map_err(|message| Error::Image {
        path: path.to_path_buf(),
        message: format!("header: {message}"),
    })?;
    Ok(decoder)
}

/// An image's width and height, from its header alone; sizes past
/// [`MAX_IMAGE_SIDE`](crate::camera::MAX_IMAGE_SIDE) or
/// [`MAX_IMAGE_PIXELS`](crate::camera::MAX_IMAGE_PIXELS) are refused.
pub fn image_dimensions(path: impl AsRef<Path>) -> Result<(u32, u32)> {
    use image::ImageDecoder;
    Ok(image_decoder(path.as_ref())?.dimensions())
}

/// Decode an image (PNG). The header's size is checked against the caps before any pixel is
/// allocated, so a small file claiming a huge image is refused cheaply.
pub fn open_image(path: impl AsRef<Path>) -> Result<image::DynamicImage> {
    let path = path.as_ref();
    let decoder = image_decoder(path)?;
    image::DynamicImage::from_decoder(decoder).map_err(|e| image_error(path, e))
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

/// Read a JSON-lines file (a training log): one `T` per line, errors naming the line.
pub fn read_jsonl<T: DeserializeOwned>(path: impl AsRef<Path>) -> Result<Vec<T>> {
    let path = path.as_ref();
    let text = String::from_utf8_lossy(&read(path)?).into_owned();
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| Error::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                column: e.column(),
                field: String::new(),
                message: strip_location(&e.to_string()),
            })
        })
        .collect()
}

/// `value` as pretty JSON with a final newline: what [`save_json`] writes, for a file staged
/// in an [`OutputSet`].
pub fn json_bytes<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::invalid("", format!("cannot serialise to JSON: {e}")))?;
    Ok(format!("{text}\n").into_bytes())
}

/// Write `value` as pretty JSON, atomically.
pub fn save_json<T: Serialize + ?Sized>(path: impl AsRef<Path>, value: &T) -> Result<()> {
    write_bytes_atomic(path, &json_bytes(value)?)
}

/// The outputs of one command, written all or nothing. A command with several outputs that
/// wrote each with [`write_atomic`] would keep the first when a later one fails, beside older
/// versions of the others; here each output is staged under `write_atomic`'s temporary name
/// and synced, [`commit`](OutputSet::commit) renames them all into place at the end, and a set
/// dropped uncommitted (an error on the way out of the command) removes its temporaries.
#[derive(Debug, Default)]
#[must_use = "staged outputs are removed unless the set is committed"]
pub struct OutputSet {
    /// In staging order, which is the order of the renames.
    staged: Vec<Staged>,
}

#[derive(Debug)]
struct Staged {
    tmp: PathBuf,
    path: PathBuf,
}

impl OutputSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stage `path`: `fill` writes its temporary, which is synced. Parent folders are created
    /// now, and a `path` that is not a regular file, or is already in the set, is refused now,
    /// before the command's work is committed.
    pub fn write(
        &mut self,
        path: impl AsRef<Path>,
        fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<()> {
        let path = path.as_ref();
        refuse_to_replace_non_file(path)?;
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        let tmp = staging_name(path);
        if self.staged.iter().any(|s| s.tmp == tmp) {
            // Both would share one temporary, and the second would replace the first.
            return Err(Error::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "is named twice among one command's outputs",
                ),
            ));
        }
        let written = (|| {
            let mut file = fs::File::create(&tmp)?;
            {
                let mut buffered = std::io::BufWriter::new(&mut file);
                fill(&mut buffered)?;
                buffered.flush()?;
            }
            file.sync_all()
        })();
        match written {
            Ok(()) => {
                self.staged.push(Staged {
                    tmp,
                    path: path.to_path_buf(),
                });
                Ok(())
            }
            Err(e) => {
                let _ = fs::remove_file(&tmp);
                Err(Error::io(path, e))
            }
        }
    }

    /// Stage `path` with `bytes`.
    pub fn write_bytes(&mut self, path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
        self.write(path, |w| w.write_all(bytes))
    }

    /// Stage `path` with `value` as pretty JSON (what [`save_json`] writes).
    pub fn write_json<T: Serialize + ?Sized>(
        &mut self,
        path: impl AsRef<Path>,
        value: &T,
    ) -> Result<()> {
        self.write_bytes(path, &json_bytes(value)?)
    }

    /// Rename every staged output into place. The targets are checked again first, so what
    /// became a folder or a link since staging stops the commit before any rename; a rename
    /// that still fails removes the temporaries not yet renamed and names its file.
    pub fn commit(mut self) -> Result<()> {
        // An error here or below drops `self`, which removes what is still staged.
        for staged in &self.staged {
            refuse_to_replace_non_file(&staged.path)?;
        }
        while !self.staged.is_empty() {
            let staged = self.staged.remove(0);
            if let Err(e) = fs::rename(&staged.tmp, &staged.path) {
                let _ = fs::remove_file(&staged.tmp);
                return Err(Error::io(&staged.path, e));
            }
        }
        Ok(())
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        for staged in &self.staged {
            let _ = fs::remove_file(&staged.tmp);
        }
    }
}

/// The temporary of `path`, in its parent as resolved, so that two spellings of one output
/// (`a.png`, `./a.png`) are seen to share it.
fn staging_name(path: &Path) -> PathBuf {
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    match (fs::canonicalize(parent), path.file_name()) {
        (Ok(dir), Some(name)) => temporary_sibling(&dir.join(name)),
        _ => temporary_sibling(path),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// CRC-32 (ISO-HDLC, as PNG chunks use), bit by bit.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    /// A small valid PNG whose header (with a correct CRC) claims `width`×`height` pixels.
    pub(crate) fn png_claiming(width: u32, height: u32) -> Vec<u8> {
        let mut bytes = Vec::new();
        image::RgbaImage::new(1, 1)
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .unwrap();
        // Signature (8), IHDR length (4) and type (4), then width and height.
        bytes[16..20].copy_from_slice(&width.to_be_bytes());
        bytes[20..24].copy_from_slice(&height.to_be_bytes());
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        bytes
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-io-{tag}-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_png_header_claiming_a_huge_image_is_refused_before_decoding() {
        let dir = temp_dir("png");
        let path = dir.join("huge.png");
        let bytes = png_claiming(100_000, 100_000);
        assert!(bytes.len() < 100, "{} bytes", bytes.len());
        fs::write(&path, &bytes).unwrap();
        for e in [
            image_dimensions(&path).unwrap_err().to_string(),
            open_image(&path).unwrap_err().to_string(),
        ] {
            assert!(e.contains("huge.png") && e.contains("8192"), "{e}");
        }
        // Within the side cap, past the pixel cap: refused from the header too.
        fs::write(&path, png_claiming(8192, 8192)).unwrap();
        let e = image_dimensions(&path).unwrap_err().to_string();
        assert!(
            e.contains("huge.png") && e.contains("16777216 pixels"),
            "{e}"
        );
        // An ordinary image still reads.
        fs::write(&path, png_claiming(1, 1)).unwrap();
        assert_eq!(image_dimensions(&path).unwrap(), (1, 1));
        assert_eq!(open_image(&path).unwrap().width(), 1);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn whole_file_reads_are_capped_and_only_of_regular_files() {
        let dir = temp_dir("read");
        let path = dir.join("big.json");
        fs::write(&path, vec![b' '; 100]).unwrap();
        assert_eq!(read_limited(&path, 100).unwrap().len(), 100);
        let e = read_limited(&path, 99).unwrap_err().to_string();
        assert!(
            e.contains("big.json") && e.contains("more than the 99 bytes"),
            "{e}"
        );
        let e = read(&dir).unwrap_err().to_string();
        assert!(e.contains("a folder"), "{e}");
        let e = load_json::<serde_json::Value>(&dir)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a folder"), "{e}");
        // A FIFO is refused from its metadata: opening it would block until a writer comes.
        #[cfg(unix)]
        {
            let fifo = dir.join("fifo.json");
            let made = std::process::Command::new("mkfifo").arg(&fifo).status();
            if made.is_ok_and(|s| s.success()) {
                let e = load_json::<serde_json::Value>(&fifo)
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains("fifo.json") && e.contains("not a regular file"),
                    "{e}"
                );
            }
        }
        // /dev/zero is a device, endless if read.
        #[cfg(target_os = "linux")]
        {
            let e = read("/dev/zero").unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        fs::remove_dir_all(&dir).unwrap();
    }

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

    #[cfg(unix)]
    #[test]
    fn an_output_never_replaces_a_symlink_a_device_or_a_folder() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-io-out-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(dir.join("folder")).unwrap();
        fs::write(dir.join("target.txt"), b"keep").unwrap();
        std::os::unix::fs::symlink(dir.join("target.txt"), dir.join("link.png")).unwrap();
        for (name, kind) in [("link.png", "symbolic link"), ("folder", "a folder")] {
            let err = write_bytes_atomic(dir.join(name), b"x")
                .unwrap_err()
                .to_string();
            assert!(err.contains(name) && err.contains(kind), "{err}");
        }
        let err = write_bytes_atomic("/dev/null", b"x")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("/dev/null") && err.contains("not a regular file"),
            "{err}"
        );
        assert_eq!(fs::read(dir.join("target.txt")).unwrap(), b"keep");
        assert!(
            fs::symlink_metadata(dir.join("link.png"))
                .unwrap()
                .file_type()
                .is_symlink()
        );
        // A regular file is replaced as always.
        write_bytes_atomic(dir.join("target.txt"), b"new").unwrap();
        assert_eq!(fs::read(dir.join("target.txt")).unwrap(), b"new");
        fs::remove_dir_all(&dir).unwrap();
    }

    /// The regular files under `dir`, relative and sorted (temporaries included).
    fn files_under(dir: &Path) -> Vec<String> {
        let mut found = Vec::new();
        let mut folders = vec![dir.to_path_buf()];
        while let Some(folder) = folders.pop() {
            for entry in fs::read_dir(&folder).unwrap() {
                let path = entry.unwrap().path();
                let kind = fs::symlink_metadata(&path).unwrap().file_type();
                if kind.is_dir() {
                    folders.push(path);
                } else {
                    let name = path.strip_prefix(dir).unwrap();
                    found.push(name.to_string_lossy().into_owned());
                }
            }
        }
        found.sort();
        found
    }

    #[test]
    fn an_output_set_writes_all_of_its_files_or_none() {
        let dir = temp_dir("set");
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a.png"), dir.join("sub/b.json"));

        // A failing second output: neither file, no temporaries.
        let mut set = OutputSet::new();
        set.write_bytes(&a, b"a").unwrap();
        let err = set
            .write(&b, |w| {
                w.write_all(b"half")?;
                Err(std::io::Error::other("killed"))
            })
            .unwrap_err()
            .to_string();
        assert!(err.contains("b.json") && err.contains("killed"), "{err}");
        drop(set);
        assert!(files_under(&dir).is_empty(), "{:?}", files_under(&dir));

        // One output named twice (in two spellings) is refused.
        let mut set = OutputSet::new();
        set.write_bytes(&a, b"a").unwrap();
        let again = dir.join("sub/../a.png");
        let err = set.write_bytes(&again, b"b").unwrap_err().to_string();
        assert!(err.contains("named twice"), "{err}");
        drop(set);
        assert!(files_under(&dir).is_empty(), "{:?}", files_under(&dir));

        // A successful set writes both, creating folders; nothing lands before the commit.
        let mut set = OutputSet::new();
        set.write_bytes(&a, b"a").unwrap();
        set.write_json(&b, &[1, 2]).unwrap();
        assert!(!a.exists() && !b.exists());
        set.commit().unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"a");
        assert_eq!(fs::read_to_string(&b).unwrap(), "[\n  1,\n  2\n]\n");
        assert_eq!(files_under(&dir), ["a.png", "sub/b.json"]);

        // A rename failing mid-commit names its file and leaves no temporaries; the outputs
        // before it are in place, those after it untouched.
        let c = dir.join("c.txt");
        let mut set = OutputSet::new();
        set.write_bytes(&a, b"a2").unwrap();
        set.write_bytes(&b, b"b2").unwrap();
        set.write_bytes(&c, b"c2").unwrap();
        fs::remove_file(&set.staged[1].tmp).unwrap();
        let err = set.commit().unwrap_err().to_string();
        assert!(err.contains("b.json"), "{err}");
        assert_eq!(fs::read(&a).unwrap(), b"a2");
        assert_eq!(fs::read_to_string(&b).unwrap(), "[\n  1,\n  2\n]\n");
        assert_eq!(files_under(&dir), ["a.png", "sub/b.json"]);

        // What became a folder after staging stops the commit before any rename.
        let mut set = OutputSet::new();
        set.write_bytes(&a, b"a3").unwrap();
        set.write_bytes(&c, b"c3").unwrap();
        fs::create_dir(&c).unwrap();
        let err = set.commit().unwrap_err().to_string();
        assert!(err.contains("c.txt") && err.contains("a folder"), "{err}");
        assert_eq!(fs::read(&a).unwrap(), b"a2");
        assert_eq!(files_under(&dir), ["a.png", "sub/b.json"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn an_output_set_refuses_a_symlink_before_writing_anything() {
        let dir = temp_dir("set-link");
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join("target.txt"), b"keep").unwrap();
        std::os::unix::fs::symlink(dir.join("target.txt"), dir.join("link.png")).unwrap();
        let mut set = OutputSet::new();
        set.write_bytes(dir.join("first.png"), b"x").unwrap();
        let err = set
            .write_bytes(dir.join("link.png"), b"x")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("link.png") && err.contains("symbolic link"),
            "{err}"
        );
        drop(set);
        assert_eq!(files_under(&dir), ["link.png", "target.txt"]);
        assert_eq!(fs::read(dir.join("target.txt")).unwrap(), b"keep");
        fs::remove_dir_all(&dir).unwrap();
    }

    /// Only relative names without `..` resolve inside a folder, `.` dropped.
    #[test]
    fn inside_folder_refuses_what_would_leave_it() {
        assert_eq!(inside_folder("./a/./b.obj"), Ok(PathBuf::from("a/b.obj")));
        assert_eq!(inside_folder("/etc/passwd"), Err(Outside::Absolute));
        assert_eq!(inside_folder("a/../../b"), Err(Outside::Parent));
        assert_eq!(inside_folder(""), Err(Outside::Empty));
        assert_eq!(inside_folder("./."), Err(Outside::Empty));
    }
}
