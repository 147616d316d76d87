//! Atomic output: write a temporary file next to the target, fsync, rename.
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The error for an existing output written without `overwrite`.
fn exists(path: &Path) -> Error {
    Error::io(
        path,
        std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "file exists (use --force to overwrite)",
        ),
    )
}

/// Writes `path` atomically: `write` fills a temporary file `.NAME.tmp.PID` in the same
/// directory, which is flushed, fsynced and renamed onto `path`. Without `overwrite`, an
/// existing `path` is an error (an [`Error::Io`] of kind `AlreadyExists`, "file exists (use
/// --force to overwrite)"). On any error the temporary file is removed, so no partial output
/// is ever left behind.
pub fn write_atomic(
    path: &Path,
    overwrite: bool,
    write: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    if !overwrite && path.symlink_metadata().is_ok() {
        return Err(exists(path));
    }
    let (tmp, file) = create_temp(path)?;
    let guard = TempGuard(Some(tmp.clone()));
    let mut w = BufWriter::new(file);
    write(&mut w)?;
    let file = w
        .into_inner()
        .map_err(|e| Error::io(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    drop(file);
    if overwrite {
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
    } else {
        // A hard link never replaces an existing file, closing the race with the check above.
        match std::fs::hard_link(&tmp, path) {
            Ok(()) => {
                let _ = std::fs::remove_file(&tmp);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => return Err(exists(path)),
            Err(_) => {
                // Filesystems without hard links: check again and rename.
                if path.symlink_metadata().is_ok() {
                    return Err(exists(path));
                }
                std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
            }
        }
    }
    guard.disarm();
    sync_dir(path);
    Ok(())
}

/// Checks, before any work, that [`write_atomic`] can create `path`: its folder exists and is
/// a folder, and without `overwrite` the file does not exist yet. Errors name `path`.
pub fn check_writable(path: &Path, overwrite: bool) -> Result<()> {
    if !overwrite && path.symlink_metadata().is_ok() {
        return Err(exists(path));
    }
    if path.file_name().is_none() {
        return Err(Error::Invalid(format!(
            "{}: an output path needs a file name",
            path.display()
        )));
    }
    match place_problem(path) {
        Some(problem) => Err(cannot_write(path, problem)),
        None => probe(path),
    }
}

/// What makes `path` an impossible output, short of trying: it is a folder, or its folder is
/// missing or not a folder.
fn place_problem(path: &Path) -> Option<String> {
    if path.is_dir() {
        return Some("it is a folder".into());
    }
    let dir = parent(path);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => None,
        Ok(_) => Some(format!("{} is not a folder", dir.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Some(format!("the folder {} does not exist", dir.display()))
        }
        Err(e) => Some(format!("the folder {} cannot be used: {e}", dir.display())),
    }
}

fn cannot_write(path: &Path, problem: String) -> Error {
    Error::io(
        path,
        std::io::Error::other(format!("cannot write the output: {problem}")),
    )
}

/// Creates and removes a temporary file next to `path`, so that a folder the process may not
/// write to (read-only, full, permissions) is refused before any work rather than after it.
fn probe(path: &Path) -> Result<()> {
    let (tmp, file) = create_temp(path)?;
    drop(file);
    let _ = std::fs::remove_file(&tmp);
    Ok(())
}

/// The folder that holds `path` (`.` for a bare file name).
fn parent(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Removes the temporary file when dropped, unless disarmed.
struct TempGuard(Option<PathBuf>);

impl TempGuard {
    fn disarm(mut self) {
        self.0 = None;
    }
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Creates a fresh temporary file `.NAME.tmp.PID[.K]` next to `path`.
fn create_temp(path: &Path) -> Result<(PathBuf, File)> {
    let name = path.file_name().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: an output path needs a file name",
            path.display()
        ))
    })?;
    let dir = parent(path);
    let pid = std::process::id();
    let mut last = None;
    for k in 0..100u32 {
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".tmp.{pid}"));
        if k > 0 {
            tmp_name.push(format!(".{k}"));
        }
        let tmp = dir.join(tmp_name);
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((tmp, e)),
            Err(e) => {
                // Name the output the user asked for, not the temporary file.
                if let Some(problem) = place_problem(path) {
                    return Err(cannot_write(path, problem));
                }
                return Err(Error::io(
                    path,
                    std::io::Error::new(
                        e.kind(),
                        format!("cannot create a file in {}: {e}", dir.display()),
                    ),
                ));
            }
        }
    }
    match last {
        Some((tmp, e)) => Err(Error::io(tmp, e)),
        None => Err(Error::Invalid(format!(
            "{}: no temporary file name",
            path.display()
        ))),
    }
}

/// Best-effort fsync of the directory holding `path`, so the rename is durable.
fn sync_dir(path: &Path) {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    #[cfg(not(unix))]
    let _ = path;
}

/// Whether `a` and `b` name the same file: equal canonical paths (or, on Unix, the same
/// device and inode) when both exist, equal paths otherwise.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(ca), Ok(cb)) => {
            if ca == cb {
                return true;
            }
            #[cfg(unix)]
            {
                use std::os::unix::fs::MetadataExt;
                if let (Ok(ma), Ok(mb)) = (std::fs::metadata(&ca), std::fs::metadata(&cb)) {
                    return ma.dev() == mb.dev() && ma.ino() == mb.ino();
                }
            }
            false
        }
        (Err(_), Err(_)) => a == b,
        _ => false,
    }
}
