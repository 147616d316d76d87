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

/// What is at an output path, after symbolic links.
enum Target {
    /// Nothing: a new file is created.
    Missing,
    /// A regular file (the path itself or the end of its symlinks): replaced atomically.
    Regular(PathBuf),
    /// A character device or a FIFO (e.g. `/dev/null`, `/dev/stdout` on a pipe): written
    /// through, never replaced.
    Stream(&'static str),
}

/// Classifies `path`: a symlink to a regular file is written through to that file (the link
/// stays a link); a device node or FIFO is written through; a block device, socket, folder or
/// a link that leads nowhere is refused.
fn target(path: &Path) -> Result<Target> {
    let lmeta = match path.symlink_metadata() {
        Ok(m) => m,
        Err(_) if path.as_os_str().as_encoded_bytes().ends_with(b"/") => {
            return Err(cannot_write(
                path,
                "it ends in '/', which names a folder, not a file".into(),
            ))
        }
        // Not there, or its folder is not (a folder): the checks of its place say which.
        Err(_) => return Ok(Target::Missing),
    };
    let meta = if lmeta.file_type().is_symlink() {
        match std::fs::metadata(path) {
            Ok(m) => m,
            Err(e) => {
                let why = if e.raw_os_error() == Some(40) {
                    "it is a symbolic link in a loop".to_string()
                } else {
                    match std::fs::read_link(path) {
                        Ok(t) => format!(
                            "it is a symbolic link to {}, which does not exist",
                            t.display()
                        ),
                        Err(_) => format!("it is a symbolic link that cannot be followed: {e}"),
                    }
                };
                return Err(cannot_write(path, why));
            }
        }
    } else {
        lmeta.clone()
    };
    if meta.is_file() {
        if lmeta.file_type().is_symlink() {
            let real = std::fs::canonicalize(path).map_err(|e| Error::io(path, e))?;
            return Ok(Target::Regular(real));
        }
        return Ok(Target::Regular(path.to_path_buf()));
    }
    if meta.is_dir() {
        return Err(cannot_write(path, "it is a folder".into()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_char_device() {
            return Ok(Target::Stream("a character device"));
        }
        if t.is_fifo() {
            return Ok(Target::Stream("a FIFO"));
        }
        if t.is_block_device() {
            return Err(cannot_write(
                path,
                "it is a block device; a tree is never written over a disk".into(),
            ));
        }
    }
    Err(cannot_write(
        path,
        format!("it is {}", crate::provenance::special_kind(&meta)),
    ))
}

/// Writes `path` atomically: `write` fills a temporary file `.NAME.hdma-tmp.HOST.NS.PID.TOKEN`
/// in the same directory, which is flushed, fsynced and renamed onto `path`. Without
/// `overwrite`, an existing `path` is an error (an [`Error::Io`] of kind `AlreadyExists`, "file
/// exists (use --force to overwrite)"). On any error the temporary file is removed, so no
/// partial output is ever left behind.
///
/// Special outputs are never replaced by a regular file: a symbolic link is followed and its
/// regular target replaced (the link stays), a character device or FIFO (`/dev/null`,
/// `/dev/stdout`) is written through (no `--force` needed: nothing is replaced), and a block
/// device, socket or dangling link is refused.
pub fn write_atomic(
    path: &Path,
    overwrite: bool,
    write: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    // Staged and committed at once (a device or FIFO is written through, nothing to commit).
    match stage_output(path, overwrite, write)? {
        Some(staged) => staged.commit(),
        None => Ok(()),
    }
}

/// A failure while writing the temporary file of `path` (a full disk, say): named by the output
/// the user asked for, with the temporary file's name.
fn temp_error(path: &Path, tmp: &Path, e: std::io::Error) -> Error {
    let name = tmp.file_name().unwrap_or_default().to_string_lossy();
    Error::io(
        path,
        std::io::Error::new(e.kind(), format!("{e} (writing its temporary file {name})")),
    )
}

/// Writes into a character device or FIFO in place. A FIFO without a reader is an error, not
/// a hang.
fn write_through(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let mut oo = OpenOptions::new();
    oo.write(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        oo.custom_flags(libc::O_NONBLOCK);
    }
    let file = oo.open(path).map_err(|e| {
        if e.raw_os_error() == Some(libc::ENXIO) {
            cannot_write(path, "it is a FIFO that no process reads".into())
        } else {
            Error::io(path, e)
        }
    })?;
    #[cfg(unix)]
    {
        use std::os::fd::AsRawFd;
        // Blocking writes from here on: a slow reader is waited for, not an error.
        let fd = file.as_raw_fd();
        // SAFETY: fcntl on a file descriptor this function owns.
        unsafe {
            let fl = libc::fcntl(fd, libc::F_GETFL);
            if fl >= 0 {
                libc::fcntl(fd, libc::F_SETFL, fl & !libc::O_NONBLOCK);
            }
        }
    }
    let mut w = BufWriter::new(file);
    write(&mut w)?;
    w.flush().map_err(|e| Error::io(path, e))?;
    Ok(())
}

/// A file written to its temporary name, fsynced, waiting for [`Staged::commit`]; dropped
/// uncommitted, the temporary file is removed. Several staged files committed one after the
/// other make a multi-file output whose files are all complete before any is replaced.
pub struct Staged {
    tmp: TempGuard,
    path: PathBuf,
    /// Replace an existing file (else the commit refuses one that appeared meanwhile).
    overwrite: bool,
}

impl Staged {
    /// Renames the temporary file onto its output.
    pub fn commit(self) -> Result<()> {
        let tmp = self.tmp.0.clone().expect("a staged file has a temporary");
        let path = self.path.as_path();
        if self.overwrite {
            std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        } else {
            match std::fs::hard_link(&tmp, path) {
                Ok(()) => {
                    let _ = std::fs::remove_file(&tmp);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    return Err(exists(path))
                }
                Err(_) => {
                    if path.symlink_metadata().is_ok() {
                        return Err(exists(path));
                    }
                    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
                }
            }
        }
        self.tmp.disarm();
        sync_dir(path);
        Ok(())
    }
}

/// [`write_atomic`] in two steps, for outputs that must appear together: the file is written
/// to its temporary name now (`Some`, put in place by [`Staged::commit`]); a character device
/// or FIFO is written through at once (`None`: nothing to commit, nothing to undo).
pub fn stage_output(
    path: &Path,
    overwrite: bool,
    write: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<Option<Staged>> {
    let real = match target(path)? {
        Target::Stream(_) => return write_through(path, write).map(|()| None),
        Target::Regular(real) => {
            if !overwrite {
                return Err(exists(path));
            }
            real
        }
        Target::Missing => path.to_path_buf(),
    };
    write_staged(&real, overwrite, write).map(Some)
}

/// Writes and fsyncs the temporary file of `path` (replaced on [`Staged::commit`]). `path`
/// must be a regular file or missing: a device, FIFO or link in an output folder is refused
/// (a batch never writes through them).
pub fn stage(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<Staged> {
    match target(path)? {
        Target::Missing => {}
        Target::Regular(real) if real == path => {}
        Target::Regular(_) => {
            return Err(cannot_write(
                path,
                "it is a symbolic link; a batch replaces only its own regular files".into(),
            ))
        }
        Target::Stream(what) => {
            return Err(cannot_write(
                path,
                format!("it is {what}; a batch replaces only its own regular files"),
            ))
        }
    }
    write_staged(path, true, write)
}

fn write_staged(
    path: &Path,
    overwrite: bool,
    write: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<Staged> {
    let (tmp, file) = create_temp(path)?;
    let guard = TempGuard(Some(tmp.clone()));
    let mut w = BufWriter::new(file);
    write(&mut w)?;
    let file = w
        .into_inner()
        .map_err(|e| temp_error(path, &tmp, e.into_error()))?;
    file.sync_all().map_err(|e| temp_error(path, &tmp, e))?;
    Ok(Staged {
        tmp: guard,
        path: path.to_path_buf(),
        overwrite,
    })
}

/// Checks, before any work, that [`write_atomic`] can create `path`: its folder exists and is
/// a folder, and without `overwrite` the file does not exist yet. Errors name `path`.
pub fn check_writable(path: &Path, overwrite: bool) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::Invalid(format!(
            "{}: an output path needs a file name",
            path.display()
        )));
    }
    let real = match target(path)? {
        // Written through: nothing to create.
        Target::Stream(_) => return Ok(()),
        Target::Regular(real) => {
            if !overwrite {
                return Err(exists(path));
            }
            real
        }
        Target::Missing => path.to_path_buf(),
    };
    match place_problem(&real) {
        Some(problem) => Err(cannot_write(path, problem)),
        None => probe(&real),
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

/// The marker between an output's name and the owner fields of its temporary files.
pub const TEMP_MARK: &str = ".hdma-tmp.";

/// This process's owner fields `HOST.NS.PID` of a temporary name: the host name (characters
/// other than letters, digits and `-` as `_`), the PID namespace's inode (0 when unknown) and
/// the PID.
fn owner() -> (String, String, u32) {
    let host = hostname()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect::<String>();
    let host = if host.is_empty() { "host".into() } else { host };
    (host, pid_namespace(), std::process::id())
}

fn hostname() -> String {
    #[cfg(unix)]
    {
        let mut buf = [0u8; 256];
        // SAFETY: the buffer is valid for its length; gethostname NUL-terminates on success
        // (we stop at the first NUL or the end).
        let r = unsafe { libc::gethostname(buf.as_mut_ptr() as *mut libc::c_char, buf.len()) };
        if r == 0 {
            let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
            return String::from_utf8_lossy(&buf[..end]).into_owned();
        }
    }
    String::new()
}

fn pid_namespace() -> String {
    std::fs::read_link("/proc/self/ns/pid")
        .ok()
        .map(|l| {
            l.to_string_lossy()
                .chars()
                .filter(char::is_ascii_digit)
                .collect::<String>()
        })
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "0".into())
}

/// 64 random bits: std's hasher keys come from the OS's random source once per process
/// (then increase by one per `RandomState`), and each token also hashes a counter and the
/// time, so no two calls of one process repeat and processes do not share a sequence.
fn random_token() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(COUNT.fetch_add(1, Ordering::Relaxed));
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    h.write_u64(now);
    h.write_u32(std::process::id());
    h.finish()
}

/// A fresh temporary name for `name` in its folder: `.NAME.hdma-tmp.HOST.NS.PID.TOKEN`
/// (what [`clean_stale_temps`] recognises; a folder of that name is removed whole).
pub fn temp_name(name: &std::ffi::OsStr) -> std::ffi::OsString {
    let (host, ns, pid) = owner();
    let mut t = std::ffi::OsString::from(".");
    t.push(name);
    t.push(format!(
        "{TEMP_MARK}{host}.{ns}.{pid}.{:016x}",
        random_token()
    ));
    t
}

/// This process's `(HOST, NS, PID)` fields of a temporary file's name.
pub fn temp_owner() -> (String, String, u32) {
    owner()
}

/// Creates a fresh temporary file `.NAME.hdma-tmp.HOST.NS.PID.TOKEN` next to `path` (TOKEN:
/// 16 random hex digits).
fn create_temp(path: &Path) -> Result<(PathBuf, File)> {
    let name = path.file_name().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: an output path needs a file name",
            path.display()
        ))
    })?;
    let dir = parent(path);
    let (host, ns, pid) = owner();
    let mut last = None;
    for _ in 0..16 {
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(
            "{TEMP_MARK}{host}.{ns}.{pid}.{:016x}",
            random_token()
        ));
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

/// How long a temporary file of another host or PID namespace stays untouched before it
/// counts as abandoned (its writer cannot be asked whether it still runs).
pub const TEMP_GRACE: std::time::Duration = std::time::Duration::from_secs(3600);

/// Whether `name` is a temporary file of one of `outputs`, exactly: `.` + an output's name +
/// `.hdma-tmp.HOST.NS.PID.TOKEN`; returns the owner fields.
fn parse_temp<'a>(
    name: &'a str,
    outputs: &std::collections::HashSet<String>,
) -> Option<(&'a str, &'a str, u32)> {
    let rest = name.strip_prefix('.')?;
    let pos = rest.rfind(TEMP_MARK)?;
    if !outputs.contains(&rest[..pos]) {
        return None;
    }
    let fields: Vec<&str> = rest[pos + TEMP_MARK.len()..].split('.').collect();
    let [host, ns, pid, token] = fields[..] else {
        return None;
    };
    let ok = !host.is_empty()
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        && !ns.is_empty()
        && ns.chars().all(|c| c.is_ascii_digit())
        && token.len() == 16
        && token.chars().all(|c| c.is_ascii_hexdigit());
    let pid: u32 = pid.parse().ok().filter(|_| ok)?;
    Some((host, ns, pid))
}

/// Removes, from `dir`, the abandoned temporary files of the outputs named `outputs` (names
/// inside `dir`): exactly `.OUTPUT.hdma-tmp.HOST.NS.PID.TOKEN`, a regular file, and either
/// written by this host and PID namespace by a process that no longer runs, or untouched for
/// longer than `grace`. Nothing else is touched: not a user's `.notes.tmp.txt`, not a live
/// temporary of another process here or on another node. Returns what was removed.
pub fn clean_stale_temps(
    dir: &Path,
    outputs: &std::collections::HashSet<String>,
    grace: std::time::Duration,
) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return removed;
    };
    let (host, ns, me) = owner();
    for e in rd.filter_map(|e| e.ok()) {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some((h, n, pid)) = parse_temp(name, outputs) else {
            continue;
        };
        let path = e.path();
        let Ok(meta) = path.symlink_metadata() else {
            continue;
        };
        if !meta.is_file() && !meta.is_dir() {
            continue;
        }
        let here = h == host && n == ns;
        let dead = here && pid != me && !pid_alive(pid);
        let old = meta
            .modified()
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > grace);
        let mine = here && pid == me;
        if mine || !(dead || old) {
            continue;
        }
        let gone = if meta.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if gone.is_ok() {
            removed.push(path);
        }
    }
    removed
}

fn pid_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(p) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(p, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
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
