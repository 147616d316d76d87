//! Resuming: the identity record (sidecar) of each item's outputs, and why an item must be
//! built again.
use super::items::item_files;
use super::{BatchOptions, Item, Source};
use crate::error::{Error, Result};
use crate::io::stage;
use crate::provenance::{self, Identity, InputId};
use std::collections::BTreeMap;
use std::path::Path;

/// Whether `path` holds a complete tree (parses to the end, right format).
pub fn is_complete(path: &Path) -> bool {
    crate::verify::read_tree(path).is_ok()
}

/// Every option of `opts` that changes what `item` writes, by name, as text. `*_all` entries
/// are the whole option structs, so that an option added later changes the record too.
pub fn option_record(opts: &BatchOptions, item: &Item) -> BTreeMap<String, String> {
    let b = &opts.build;
    let x = &opts.extra;
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    let opt = |v: Option<usize>| v.map_or("none".to_string(), |n| n.to_string());
    put("hdma_version", env!("CARGO_PKG_VERSION").into());
    put("tree_format", "hdma-sphere-tree".into());
    put("algorithm", format!("{:?}", b.algorithm).to_lowercase());
    put("factor", b.factor.to_string());
    put("border", format!("{:?}", b.border).to_lowercase());
    put("nested", b.nested.to_string());
    put("max_spheres", opt(b.max_spheres));
    put("branch", b.branch.to_string());
    put("dag", b.dag.to_string());
    put("check_leaves", b.check_leaves.to_string());
    put("build_all", format!("{b:?}"));
    match &item.source {
        Source::File(_) => {
            put("threshold", opts.threshold.to_string());
            put("raw_dims", format!("{:?}", opts.read.raw_dims));
            put("raw_bytes", opt(opts.read.raw_bytes));
        }
        Source::Mesh(_) => {
            put("resolution", x.voxelize.resolution.to_string());
            put("mesh_voxel_size", format!("{:?}", x.voxelize.voxel_size));
            put("conservative", x.voxelize.conservative.to_string());
            put("centre_only", x.centre_only.to_string());
            put("voxelize_all", format!("{:?}", x.voxelize));
        }
        Source::Robot(_) => {
            let r = crate::robot::RobotOptions {
                build: b.clone(),
                force: false,
                ..x.robot.clone()
            };
            put("robot_all", format!("{r:?}"));
        }
        Source::Shape(_) => {}
    }
    if !matches!(item.source, Source::Robot(_)) {
        let mut f: Vec<String> = x.formats.iter().map(|f| format!("{f:?}")).collect();
        f.sort();
        f.dedup();
        put("formats", f.join(","));
        put("sph_branch", opt(x.branch));
        put("sph_levels", opt(x.sph_levels));
        put("obj_detail", x.obj_detail.to_string());
        put("voxel_size", format!("{:?}", x.voxel_size));
        put(
            "exports_all",
            format!(
                "{:?}",
                (
                    &x.formats,
                    x.max_spheres,
                    x.branch,
                    x.sph_levels,
                    x.obj_detail,
                    x.voxel_size
                )
            ),
        );
    }
    m
}

/// The identity of `item`'s input now (a file's content is hashed; a robot's hash covers its
/// URDF and every collision mesh it references, resolved as the build resolves them).
pub fn input_identity(item: &Item, opts: &BatchOptions) -> Result<InputId> {
    match &item.source {
        Source::File(p) => provenance::file_id("file", p),
        Source::Mesh(p) => provenance::file_id("mesh", p),
        Source::Robot(p) => {
            let mut id = provenance::file_id("robot", p)?;
            let text = String::from_utf8(crate::io::read_file(p)?).unwrap_or_default();
            // A URDF that does not parse fails its build; its own hash is the identity.
            if let Ok(urdf) = crate::robot::urdf::parse(text) {
                let mut h = blake3::Hasher::new();
                h.update(id.blake3.as_deref().unwrap_or("").as_bytes());
                for link in &urdf.links {
                    for c in &link.collisions {
                        if let crate::robot::urdf::Geometry::Mesh { filename, .. } = &c.geometry {
                            let m =
                                crate::robot::resolve_mesh(p, filename, &opts.extra.robot.packages)
                                    .ok()
                                    .and_then(|m| provenance::file_id("mesh", &m).ok());
                            h.update(filename.as_bytes());
                            h.update(m.and_then(|m| m.blake3).unwrap_or_default().as_bytes());
                        }
                    }
                }
                id.blake3 = Some(h.finalize().to_hex().to_string());
            }
            Ok(id)
        }
        Source::Shape(s) => Ok(InputId {
            kind: "shape".into(),
            name: s.clone(),
            size: None,
            mtime_ns: None,
            blake3: None,
        }),
    }
}

/// The out-dir names of the files an item writes, sidecar excluded.
fn output_names(item: &Item, formats: &[crate::export::Format]) -> Vec<String> {
    let mut v = item_files(item, formats);
    v.pop();
    v
}

/// Why `item` must be built (`None`: its outputs are complete, and were built from this
/// input with these options).
pub(super) fn why_build(item: &Item, opts: &BatchOptions) -> Option<String> {
    let out = opts.out_dir.join(&item.output);
    let side = provenance::sidecar_path(&out);
    let names = output_names(item, &opts.extra.formats);
    if names
        .iter()
        .all(|n| opts.out_dir.join(n).symlink_metadata().is_err())
    {
        return Some("new".into());
    }
    let Some(old) = provenance::read_sidecar(&side) else {
        return Some(format!(
            "no identity record {} (built by an older hdma or not by a batch)",
            side.file_name().unwrap_or_default().to_string_lossy()
        ));
    };
    let input = match input_identity(item, opts) {
        Ok(i) => i,
        // The build reports the input's problem.
        Err(e) => return Some(format!("the input cannot be read: {e}")),
    };
    let hashes: BTreeMap<String, Option<String>> = names
        .iter()
        .map(|n| (n.clone(), provenance::output_hash(&opts.out_dir.join(n))))
        .collect();
    if let Some(why) = provenance::why_rebuild(&old, &input, &option_record(opts, item), &hashes) {
        return Some(why);
    }
    // The JSON must still be a complete tree.
    if !matches!(item.source, Source::Robot(_)) && !is_complete(&out) {
        return Some(format!("{} is not a complete tree", item.output));
    }
    None
}

/// Writes the sidecar of a built item: its input identity, options and output hashes.
pub(super) fn write_sidecar(item: &Item, opts: &BatchOptions, input: InputId) -> Result<()> {
    let out = opts.out_dir.join(&item.output);
    let mut outputs = BTreeMap::new();
    for n in output_names(item, &opts.extra.formats) {
        let p = opts.out_dir.join(&n);
        let h = provenance::output_hash(&p)
            .ok_or_else(|| Error::format(&p, "missing right after it was written"))?;
        outputs.insert(n, h);
    }
    let id = Identity {
        format: provenance::FORMAT.into(),
        version: provenance::VERSION,
        input,
        options: option_record(opts, item),
        outputs,
    };
    let side = provenance::sidecar_path(&out);
    let text = provenance::to_json(&id);
    stage(&side, |w| {
        w.write_all(text.as_bytes())
            .map_err(|e| Error::io(&side, e))
    })?
    .commit()
}
