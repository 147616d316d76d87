//! The item list of a batch: inputs expanded (folders, manifests, shapes), sorted, named
//! uniquely and sharded.
use super::{Item, Source};
use crate::error::{Error, Result};
use crate::io::EXTENSIONS;
use crate::provenance::{self};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The source kind of a file path, from its extension (`None`: not an input file).
fn classify(p: &Path) -> Option<Source> {
    if is_volume(p) {
        Some(Source::File(p.to_path_buf()))
    } else if crate::mesh::is_mesh_path(p) {
        Some(Source::Mesh(p.to_path_buf()))
    } else if p
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
    {
        Some(Source::Robot(p.to_path_buf()))
    } else {
        None
    }
}

fn is_volume(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Folders already searched (device, inode), so that symlink loops end.
type Seen = std::collections::HashSet<(u64, u64)>;

fn dir_key(meta: &std::fs::Metadata) -> (u64, u64) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        (meta.dev(), meta.ino())
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        (0, 0)
    }
}

fn walk(
    dir: &Path,
    out: &mut Vec<Source>,
    seen: &mut Seen,
    notes: &mut Vec<String>,
    depth: usize,
) -> Result<()> {
    let meta = std::fs::metadata(dir).map_err(|e| Error::io(dir, e))?;
    if !seen.insert(dir_key(&meta)) {
        notes.push(format!(
            "{}: skipped: a folder already searched (a symbolic link loop or a second path to it)",
            dir.display()
        ));
        return Ok(());
    }
    if depth > 64 {
        notes.push(format!(
            "{}: skipped: folders nested more than 64 deep",
            dir.display()
        ));
        return Ok(());
    }
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        let meta = match std::fs::metadata(&p) {
            Ok(m) => m,
            Err(e) => {
                if classify(&p).is_some() || p.symlink_metadata().is_ok_and(|m| m.is_symlink()) {
                    notes.push(format!("{}: skipped: {e}", p.display()));
                }
                continue;
            }
        };
        if meta.is_dir() {
            walk(&p, out, seen, notes, depth + 1)?;
        } else if let Some(s) = classify(&p) {
            if meta.is_file() {
                out.push(s);
            } else {
                notes.push(format!(
                    "{}: skipped: {}, not a regular file",
                    p.display(),
                    provenance::special_kind(&meta)
                ));
            }
        }
    }
    Ok(())
}

/// The longest manifest read.
const MAX_MANIFEST: u64 = 64 << 20;

fn add_input(
    spec: &str,
    base: &Path,
    depth: usize,
    out: &mut Vec<Source>,
    seen: &mut Seen,
    notes: &mut Vec<String>,
) -> Result<()> {
    if let Some(shape) = spec.strip_prefix("shape:") {
        out.push(Source::Shape(shape.to_string()));
        return Ok(());
    }
    let p = base.join(spec);
    let meta = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?;
    if meta.is_dir() {
        walk(&p, out, seen, notes, 0)
    } else if let Some(s) = classify(&p) {
        // Named explicitly: a FIFO or device fails as its item, with the reader's message.
        out.push(s);
        Ok(())
    } else {
        // A manifest: one input per line.
        if depth > 8 {
            return Err(Error::format(&p, "manifests nested more than 8 deep"));
        }
        let (f, meta) = provenance::open_regular(&p).map_err(|e| match e {
            Error::Format { msg, .. } => {
                Error::format(&p, format!("not a volume and not a text manifest: {msg}"))
            }
            e => e,
        })?;
        if meta.len() > MAX_MANIFEST {
            return Err(Error::format(
                &p,
                format!(
                    "not a volume, and too large for a manifest ({} bytes, at most {MAX_MANIFEST})",
                    meta.len()
                ),
            ));
        }
        let mut text = String::new();
        std::io::Read::read_to_string(&mut std::io::Read::take(f, MAX_MANIFEST), &mut text)
            .map_err(|e| Error::format(&p, format!("not a volume and not a text manifest: {e}")))?;
        let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if !line.is_empty() {
                add_input(line, &dir, depth + 1, out, seen, notes)?;
            }
        }
        Ok(())
    }
}

/// A file name's stem, losslessly: valid UTF-8 as it is (`%` as `%25`), every byte that is
/// not UTF-8 as `%XX`. Two different names never give one stem.
pub fn lossless_name(name: &std::ffi::OsStr) -> String {
    let mut s = String::new();
    for chunk in name.as_encoded_bytes().utf8_chunks() {
        s.push_str(&chunk.valid().replace('%', "%25"));
        for b in chunk.invalid() {
            s.push_str(&format!("%{b:02X}"));
        }
    }
    s
}

/// The 128-bit BLAKE3 suffix that tells same-named inputs apart (no collision in practice,
/// unlike the 32-bit one it replaces).
fn suffix(key: &[u8]) -> String {
    let h = blake3::hash(key);
    h.to_hex()[..32].to_string()
}

/// The path an input is known by: its canonical path (one file reached by several paths is
/// one item), or the path as given when it cannot be resolved.
fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Expands `inputs` into the sorted, de-duplicated item list with unique output names.
pub fn collect_items(inputs: &[String]) -> Result<Vec<Item>> {
    Ok(collect_items_noted(inputs)?.0)
}

/// [`collect_items`], with notes on what was skipped while searching folders (symlink loops,
/// FIFOs and devices with an input's extension, dangling links).
pub fn collect_items_noted(inputs: &[String]) -> Result<(Vec<Item>, Vec<String>)> {
    let mut sources = Vec::new();
    let mut seen = Seen::new();
    let mut notes = Vec::new();
    for s in inputs {
        add_input(s, Path::new(""), 0, &mut sources, &mut seen, &mut notes)?;
    }
    sources.sort();
    sources.dedup();
    // One file by several paths is one item (the first path in sorted order).
    let key = |s: &Source| -> Vec<u8> {
        match s {
            Source::File(p) | Source::Mesh(p) | Source::Robot(p) => {
                canonical(p).as_os_str().as_encoded_bytes().to_vec()
            }
            Source::Shape(x) => [b"shape:".as_slice(), x.as_bytes()].concat(),
        }
    };
    let mut keys = std::collections::HashSet::new();
    let sources: Vec<(Source, Vec<u8>)> = sources
        .into_iter()
        .filter_map(|s| {
            let k = key(&s);
            keys.insert(k.clone()).then_some((s, k))
        })
        .collect();
    if sources.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no inputs found (volumes .{}, meshes .{}, robots .urdf, shapes shape:NAME)",
            inputs.join(" "),
            EXTENSIONS.join(" ."),
            crate::mesh::EXTENSIONS.join(" .")
        )));
    }
    let stem = |s: &Source| match s {
        Source::File(p) | Source::Mesh(p) | Source::Robot(p) => p
            .file_stem()
            .map(lossless_name)
            .unwrap_or_else(|| "input".into()),
        Source::Shape(s) => format!("shape-{}", s.replace([':', '/'], "-")),
    };
    // Stems equal but for case share one output on case-insensitive file systems.
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for (s, _) in &sources {
        *count.entry(stem(s).to_lowercase()).or_default() += 1;
    }
    let items: Vec<Item> = sources
        .into_iter()
        .map(|(s, key)| {
            let st = stem(&s);
            let name = if count[&st.to_lowercase()] > 1 {
                format!("{st}-{}", suffix(&key))
            } else {
                st
            };
            // A robot's output is a folder.
            let output = match &s {
                Source::Robot(_) => name,
                _ => format!("{name}.json"),
            };
            Item { source: s, output }
        })
        .collect();
    Ok((items, notes))
}

/// Every file name an item writes in the out-dir: its output, the extra formats, the sidecar.
pub(super) fn item_files(item: &Item, formats: &[crate::export::Format]) -> Vec<String> {
    let out = Path::new(&item.output);
    let mut v = vec![item.output.clone()];
    if !matches!(item.source, Source::Robot(_)) {
        v.extend(
            extra_paths(out, formats)
                .into_iter()
                .map(|(_, p)| p.to_string_lossy().into_owned()),
        );
    }
    v.push(provenance::sidecar_path(out).to_string_lossy().into_owned());
    v
}

/// Refuses, before any work, two items that would write one file (compared without case, as
/// a case-insensitive file system would), naming both inputs.
pub fn check_names(items: &[Item], formats: &[crate::export::Format]) -> Result<()> {
    let mut owner: std::collections::HashMap<String, (&Item, String)> = Default::default();
    for it in items {
        for f in item_files(it, formats) {
            if let Some((other, g)) = owner.get(&f.to_lowercase()) {
                if !std::ptr::eq(*other, it) {
                    let names = if *g == f {
                        g.clone()
                    } else {
                        format!("{g} and {f}, one file where case is not told apart")
                    };
                    return Err(Error::Invalid(format!(
                        "inputs {} and {} would both write {names}; rename one or give them different --out-dir folders",
                        other.label(),
                        it.label(),
                    )));
                }
            }
            owner.insert(f.to_lowercase(), (it, f));
        }
    }
    Ok(())
}

/// Parses `I/N` (1 ≤ I ≤ N).
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let bad = || {
        Error::Invalid(format!(
            "shard '{s}': expected I/N with 1 ≤ I ≤ N, e.g. 2/8"
        ))
    };
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let i: usize = i.trim().parse().map_err(|_| bad())?;
    let n: usize = n.trim().parse().map_err(|_| bad())?;
    if n == 0 || i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// The items of shard `i` of `n`: every n-th item of the sorted list, from the i-th.
pub fn shard(items: Vec<Item>, i: usize, n: usize) -> Vec<Item> {
    items
        .into_iter()
        .enumerate()
        .filter(|(k, _)| k % n == i - 1)
        .map(|(_, it)| it)
        .collect()
}

/// The files of an item beyond its JSON, for `formats`.
pub(super) fn extra_paths(
    out: &Path,
    formats: &[crate::export::Format],
) -> Vec<(crate::export::Format, PathBuf)> {
    formats
        .iter()
        .filter(|f| **f != crate::export::Format::Json)
        .map(|f| (*f, f.path_for(out)))
        .collect()
}
