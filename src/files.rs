//! Output files that never destroy an input: an output is refused when it is the same file
//! (device and inode, after symlinks) as one of the command's inputs, and is written through a
//! temporary file in its own directory, renamed into place only once complete.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Why an output file was not written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The output is one of the inputs (or the bench store).
    #[error(
        "{out_flag} {} is the same file as {in_flag} {}: refusing to overwrite an input (name another file)",
        out.display(),
        input.display()
    )]
    SameFile {
        /// The output's flag.
        out_flag: String,
        /// The output as given.
        out: PathBuf,
        /// The input's flag.
        in_flag: String,
        /// The input as given.
        input: PathBuf,
    },
    /// The output cannot be written there at all (bad input: exit 2).
    #[error("{flag} {}: {reason}", path.display())]
    Unwritable {
        /// The output's flag.
        flag: String,
        /// The output as given.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Writing failed part-way (a full disk, an I/O error); the old file is untouched.
    #[error("{flag} {}: write failed, nothing replaced: {source}", path.display())]
    Failed {
        /// The output's flag.
        flag: String,
        /// The output as given.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
}

impl FileError {
    /// Whether this is the user's choice of path (exit 2) rather than a failure to write (1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, FileError::Failed { .. })
    }
}

/// One checked output file: its flag, the path as given and where it really lands.
#[derive(Debug, Clone)]
pub struct Output {
    flag: String,
    given: PathBuf,
    target: PathBuf,
}

/// Whether two paths name the same existing file (device and inode; the canonical path where
/// the platform has no inodes).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(ma), Ok(mb)) => same_meta(&ma, &mb, a, b),
        _ => false,
    }
}

#[cfg(unix)]
fn same_meta(ma: &std::fs::Metadata, mb: &std::fs::Metadata, _: &Path, _: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    ma.dev() == mb.dev() && ma.ino() == mb.ino()
}

#[cfg(not(unix))]
fn same_meta(_: &std::fs::Metadata, _: &std::fs::Metadata, a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

impl Output {
    /// Checks an output named by `flag` against the command's `inputs` (flag, path): refused
    /// when it is one of them, a directory, or in a directory that does not exist.
    pub fn new(flag: &str, path: &Path, inputs: &[(&str, &Path)]) -> Result<Self, FileError> {
        let unwritable = |reason: String| FileError::Unwritable {
            flag: flag.into(),
            path: path.to_path_buf(),
            reason,
        };
        let target = resolve(path).map_err(|e| unwritable(e.0))?;
        if target.is_dir() {
            return Err(unwritable("is a directory; name a file".into()));
        }
        for (in_flag, input) in inputs {
            if same_file(&target, input) {
                return Err(FileError::SameFile {
                    out_flag: flag.into(),
                    out: path.to_path_buf(),
                    in_flag: (*in_flag).into(),
                    input: input.to_path_buf(),
                });
            }
        }
        Ok(Self {
            flag: flag.into(),
            given: path.to_path_buf(),
            target,
        })
    }

    /// The path as the user gave it.
    pub fn path(&self) -> &Path {
        &self.given
    }

    /// Refuses this output when it is the same file as `other` (two outputs of one command).
    pub fn distinct_from(&self, other: &Output) -> Result<(), FileError> {
        if self.target == other.target {
            return Err(FileError::SameFile {
                out_flag: self.flag.clone(),
                out: self.given.clone(),
                in_flag: other.flag.clone(),
                input: other.given.clone(),
            });
        }
        Ok(())
    }

    /// Writes the file with `fill`, through a temporary file renamed into place when `fill`
    /// and the flush succeed; on any failure the old file (if any) is left as it was and the
    /// temporary file is removed. A device (`/dev/null`, `/dev/full`) is written directly.
    pub fn write(&self, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), FileError> {
        let failed = |source: std::io::Error| FileError::Failed {
            flag: self.flag.clone(),
            path: self.given.clone(),
            source,
        };
        if is_device(&self.target) {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(&self.target)
                .map_err(|e| self.unwritable(e))?;
            let mut w = BufWriter::new(file);
            return fill(&mut w).and_then(|()| w.flush()).map_err(failed);
        }
        let dir = self.target.parent().unwrap_or(Path::new("."));
        let tmp = tempfile::Builder::new()
            .prefix(".dmfb-")
            .suffix(".part")
            .tempfile_in(dir)
            .map_err(|e| self.unwritable(e))?;
        let mut w = BufWriter::new(tmp);
        fill(&mut w).and_then(|()| w.flush()).map_err(failed)?;
        let tmp = w.into_inner().map_err(|e| failed(e.into_error()))?;
        tmp.as_file().sync_all().map_err(failed)?;
        tmp.persist(&self.target).map_err(|e| failed(e.error))?;
        Ok(())
    }

    /// Writes `bytes` as the whole file (see [`Output::write`]).
    pub fn write_bytes(&self, bytes: &[u8]) -> Result<(), FileError> {
        self.write(|w| w.write_all(bytes))
    }

    fn unwritable(&self, e: std::io::Error) -> FileError {
        FileError::Unwritable {
            flag: self.flag.clone(),
            path: self.given.clone(),
            reason: format!("cannot be written: {e}"),
        }
    }
}

/// Writes `path` whole through `save`, which writes a temporary file beside it (for writers that
/// take a path, not a stream); the temporary file is renamed over `path` (over a symlink's
/// target) only when `save` succeeded, and removed otherwise.
pub fn write_via(path: &Path, save: impl FnOnce(&Path) -> std::io::Result<()>) -> std::io::Result<()> {
    let target = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // The temporary name keeps the extension: some writers add theirs when it is missing.
    let suffix = target
        .extension()
        .map_or(".part".to_string(), |e| format!(".part.{}", e.to_string_lossy()));
    let tmp = tempfile::Builder::new()
        .prefix(".dmfb-")
        .suffix(&suffix)
        .tempfile_in(dir)?;
    save(tmp.path())?;
    tmp.persist(&target).map_err(|e| e.error)?;
    Ok(())
}

/// Why a path leads nowhere a file can be written.
struct Unresolved(String);

/// Where a path really lands: symlinks followed; a file that does not exist yet is its
/// (existing, canonical) directory joined with its name.
fn resolve(path: &Path) -> Result<PathBuf, Unresolved> {
    if let Ok(real) = path.canonicalize() {
        return Ok(real);
    }
    if std::fs::symlink_metadata(path).is_ok() {
        return Err(Unresolved("is a symbolic link to nowhere".into()));
    }
    let name = path.file_name().ok_or_else(|| Unresolved("names no file".into()))?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    match parent.canonicalize() {
        Ok(dir) if dir.is_dir() => Ok(dir.join(name)),
        Ok(dir) => Err(Unresolved(format!("{} is not a directory", dir.display()))),
        Err(_) => Err(Unresolved(format!("directory {} does not exist", parent.display()))),
    }
}

/// Whether `path` is an existing file that is not a regular file (a device, a pipe).
fn is_device(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().expect("temp dir")
    }

    #[test]
    fn an_output_that_is_an_input_is_refused_also_through_a_symlink() {
        let d = dir();
        let input = d.path().join("store.db");
        std::fs::write(&input, b"precious").expect("write");
        let err = Output::new("--out", &input, &[("--store", &input)]).expect_err("same file");
        assert!(err.is_bad_input());
        assert!(
            err.to_string().contains("--out") && err.to_string().contains("--store"),
            "{err}"
        );
        #[cfg(unix)]
        {
            let link = d.path().join("link.csv");
            std::os::unix::fs::symlink(&input, &link).expect("symlink");
            let err = Output::new("--out", &link, &[("--store", &input)]).expect_err("through a link");
            assert!(matches!(err, FileError::SameFile { .. }), "{err}");
        }
        assert_eq!(std::fs::read(&input).expect("read"), b"precious");
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary_file() {
        let d = dir();
        let out = d.path().join("out.csv");
        std::fs::write(&out, b"old").expect("write");
        let o = Output::new("--out", &out, &[]).expect("fine");
        let err = o
            .write(|w| {
                w.write_all(b"half")?;
                Err(std::io::Error::other("disk on fire"))
            })
            .expect_err("fails");
        assert!(!err.is_bad_input());
        assert_eq!(std::fs::read(&out).expect("read"), b"old");
        let left: Vec<_> = std::fs::read_dir(d.path()).expect("ls").collect();
        assert_eq!(left.len(), 1, "a temporary file was left behind");
        o.write_bytes(b"new").expect("write");
        assert_eq!(std::fs::read(&out).expect("read"), b"new");
    }

    #[test]
    fn missing_directories_and_directories_are_refused_before_writing() {
        let d = dir();
        let missing = d.path().join("nope/out.csv");
        assert!(Output::new("--out", &missing, &[]).expect_err("missing").is_bad_input());
        assert!(Output::new("--out", d.path(), &[]).expect_err("a dir").is_bad_input());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_full_disk_is_a_write_failure() {
        let o = Output::new("--out", Path::new("/dev/full"), &[]).expect("a device");
        let err = o.write_bytes(&[0u8; 10_000]).expect_err("full");
        assert!(!err.is_bad_input(), "{err}");
    }
}
