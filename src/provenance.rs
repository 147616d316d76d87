//! What an output was built from: the identity of its input (size, mtime, BLAKE3 of the
//! bytes) and every option that changes the tree, recorded in a sidecar `OUTPUT.hdma-id`
//! beside each batch output, with the BLAKE3 of every file the item wrote. A resumed batch
//! skips an item only when the recorded identity equals the current one and every recorded
//! output still has its recorded hash; otherwise it rebuilds the item and says why.
//!
//! The sidecar is written last, after every output of the item is in place: it is the item's
//! commit record, so an item whose formats were only partly written (a kill between two
//! renames) is rebuilt whole on resume.
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The sidecar's `format` field.
pub const FORMAT: &str = "hdma-batch-identity";
/// The sidecar's layout version.
pub const VERSION: u32 = 1;
/// The suffix of a sidecar: `NAME.json` has `NAME.json.hdma-id`.
pub const SUFFIX: &str = ".hdma-id";
/// The largest sidecar read (a real one is a few kB).
const MAX_SIDECAR: u64 = 1 << 20;

/// The identity of an input.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputId {
    /// "file", "mesh", "robot" or "shape".
    pub kind: String,
    /// The path as given (for people; comparison uses the content hash), or the shape spec.
    pub name: String,
    /// Bytes (files only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<u64>,
    /// Modification time in nanoseconds since the Unix epoch, as a decimal string (files only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mtime_ns: Option<String>,
    /// BLAKE3 of the bytes, hex (files only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blake3: Option<String>,
}

/// The sidecar.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The identity of the input.
    pub input: InputId,
    /// Every option that changes the outputs, by name, as text.
    pub options: BTreeMap<String, String>,
    /// Every file (or, for a robot, folder) of the item: name in the out-dir -> BLAKE3 hex
    /// (a folder: the hash of its sorted relative paths and contents).
    pub outputs: BTreeMap<String, String>,
}

/// The sidecar path of the output `out`.
pub fn sidecar_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_os_string();
    s.push(SUFFIX);
    PathBuf::from(s)
}

/// Opens `path` for reading only when it is a regular file (after symlinks): a FIFO is not
/// opened (it would block), a character device is refused (it may never end). The type is
/// checked again on the opened file, so a file swapped in between is caught too.
pub fn open_regular(path: &Path) -> Result<(std::fs::File, std::fs::Metadata)> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    refuse_special(path, &meta)?;
    let mut oo = std::fs::OpenOptions::new();
    oo.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        oo.custom_flags(libc::O_NONBLOCK);
    }
    let f = oo.open(path).map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    refuse_special(path, &meta)?;
    Ok((f, meta))
}

/// A readable input must be a regular file.
fn refuse_special(path: &Path, meta: &std::fs::Metadata) -> Result<()> {
    if meta.is_file() {
        return Ok(());
    }
    let what = special_kind(meta);
    Err(Error::format(path, format!("not a regular file ({what})")))
}

/// Words for a file type that is not a regular file.
pub fn special_kind(meta: &std::fs::Metadata) -> &'static str {
    if meta.is_dir() {
        return "a folder";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.file_type().is_symlink() {
        return "a symbolic link";
    }
    "not a regular file"
}

/// BLAKE3 of a regular file's bytes, with its size and mtime.
pub fn file_id(kind: &str, path: &Path) -> Result<InputId> {
    let (f, meta) = open_regular(path)?;
    let mut h = blake3::Hasher::new();
    // At most the size it had when opened (plus one byte, to see it grow): never unbounded.
    let mut r = f.take(meta.len().saturating_add(1));
    let n = std::io::copy(&mut r, &mut h).map_err(|e| Error::io(path, e))?;
    if n != meta.len() {
        return Err(Error::format(
            path,
            format!(
                "the file changed while it was read ({} bytes, then {n})",
                meta.len()
            ),
        ));
    }
    let mtime_ns = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos().to_string());
    Ok(InputId {
        kind: kind.into(),
        name: path.display().to_string(),
        size: Some(meta.len()),
        mtime_ns,
        blake3: Some(h.finalize().to_hex().to_string()),
    })
}

/// BLAKE3 of what is at `path`: a regular file's bytes, or a folder's sorted relative paths,
/// kinds and contents. `None` when it is missing or neither.
pub fn output_hash(path: &Path) -> Option<String> {
    let meta = std::fs::symlink_metadata(path).ok()?;
    let mut h = blake3::Hasher::new();
    if meta.is_file() {
        let (f, meta) = open_regular(path).ok()?;
        let n = std::io::copy(&mut f.take(meta.len()), &mut h).ok()?;
        (n == meta.len()).then_some(())?;
    } else if meta.is_dir() {
        hash_dir(path, Path::new(""), &mut h, 0)?;
    } else {
        return None;
    }
    Some(h.finalize().to_hex().to_string())
}

fn hash_dir(root: &Path, rel: &Path, h: &mut blake3::Hasher, depth: usize) -> Option<()> {
    if depth > 16 {
        return None;
    }
    let mut names: Vec<_> = std::fs::read_dir(root.join(rel))
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    names.sort();
    for n in names {
        let r = rel.join(&n);
        let p = root.join(&r);
        let meta = std::fs::symlink_metadata(&p).ok()?;
        let key = r.as_os_str().as_encoded_bytes();
        h.update(&(key.len() as u64).to_le_bytes());
        h.update(key);
        if meta.is_dir() {
            h.update(b"d");
            hash_dir(root, &r, h, depth + 1)?;
        } else if meta.is_file() {
            h.update(b"f");
            let f = std::fs::File::open(&p).ok()?;
            h.update(&meta.len().to_le_bytes());
            std::io::copy(&mut f.take(meta.len()), h).ok()?;
        } else {
            return None;
        }
    }
    Some(())
}

/// Reads a sidecar; `None` when it is missing, too large or not one.
pub fn read_sidecar(path: &Path) -> Option<Identity> {
    let (f, _) = open_regular(path).ok()?;
    let mut s = String::new();
    f.take(MAX_SIDECAR).read_to_string(&mut s).ok()?;
    let id: Identity = serde_json::from_str(&s).ok()?;
    (id.format == FORMAT && id.version == VERSION).then_some(id)
}

/// The sidecar's text.
pub fn to_json(id: &Identity) -> String {
    let mut s = serde_json::to_string_pretty(id).expect("an identity serializes");
    s.push('\n');
    s
}

/// Why an item whose sidecar says `old` must be rebuilt for the current input `input` and
/// `options`, given the hashes `outputs` of what is in the out-dir now; `None`: it may be
/// skipped.
pub fn why_rebuild(
    old: &Identity,
    input: &InputId,
    options: &BTreeMap<String, String>,
    outputs: &BTreeMap<String, Option<String>>,
) -> Option<String> {
    let mut why = Vec::new();
    if old.input.kind != input.kind {
        why.push(format!(
            "the input is a {} now, was a {}",
            input.kind, old.input.kind
        ));
    } else if old.input.blake3 != input.blake3 {
        why.push("the input's content changed".to_string());
    } else if input.blake3.is_none() && old.input.name != input.name {
        why.push(format!(
            "the shape changed ({} -> {})",
            old.input.name, input.name
        ));
    }
    // Named options first; the catch-all records (`*_all`) only when nothing else differs.
    let keys: std::collections::BTreeSet<&String> =
        old.options.keys().chain(options.keys()).collect();
    let mut opt = Vec::new();
    let mut catch_all = Vec::new();
    for k in keys {
        let (a, b) = (old.options.get(k), options.get(k));
        if a != b {
            let s = format!(
                "{k} {} -> {}",
                a.map(String::as_str).unwrap_or("(unset)"),
                b.map(String::as_str).unwrap_or("(unset)")
            );
            if k.ends_with("_all") {
                catch_all.push(s);
            } else {
                opt.push(s);
            }
        }
    }
    if opt.is_empty() {
        opt = catch_all;
    }
    if !opt.is_empty() {
        why.push(format!("options changed: {}", opt.join(", ")));
    }
    for (name, now) in outputs {
        match (old.outputs.get(name), now) {
            (_, None) => why.push(format!("{name} is missing")),
            (None, Some(_)) => why.push(format!("{name} is not in the identity record")),
            (Some(a), Some(b)) if a != b => why.push(format!("{name} changed since it was built")),
            _ => {}
        }
    }
    (!why.is_empty()).then(|| why.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(hash: &str, opts: &[(&str, &str)]) -> Identity {
        Identity {
            format: FORMAT.into(),
            version: VERSION,
            input: InputId {
                kind: "file".into(),
                name: "a.vol".into(),
                size: Some(1),
                mtime_ns: Some("1".into()),
                blake3: Some(hash.into()),
            },
            options: opts
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            outputs: [("a.json".to_string(), "h".to_string())].into(),
        }
    }

    #[test]
    fn differences_are_named() {
        let old = id("x", &[("factor", "2"), ("build_all", "a")]);
        let outs: BTreeMap<_, _> = [("a.json".to_string(), Some("h".to_string()))].into();
        assert_eq!(why_rebuild(&old, &old.input, &old.options, &outs), None);
        let new = id("y", &[("factor", "3"), ("build_all", "b")]);
        let w = why_rebuild(&old, &new.input, &new.options, &outs).unwrap();
        assert_eq!(
            w,
            "the input's content changed; options changed: factor 2 -> 3"
        );
        let new = id("x", &[("factor", "2"), ("build_all", "b")]);
        let w = why_rebuild(&old, &new.input, &new.options, &outs).unwrap();
        assert_eq!(w, "options changed: build_all a -> b");
        let outs: BTreeMap<_, _> = [("a.json".to_string(), Some("g".to_string()))].into();
        let w = why_rebuild(&old, &old.input, &old.options, &outs).unwrap();
        assert_eq!(w, "a.json changed since it was built");
    }
}
