//! Running a batch: inputs read ahead, trees built on one device, outputs written behind it.
use super::items::{check_names, extra_paths, item_files};
use super::record::{input_identity, why_build, write_sidecar};
use super::{BatchExtras, BatchOptions, Event, Item, ItemReport, Source, Status};
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::io::{read_grid, stage, Staged};
use crate::provenance::{self, InputId};
use crate::tree::{build, BuildStats, SphereTree};
use crate::volume::Grid;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::time::Instant;

/// An input read ahead of the device.
enum Loaded {
    /// A grid, with a mesh's placement and surface.
    Grid(
        Grid,
        Option<crate::export::World>,
        Option<crate::mesh::bound::Surface>,
    ),
    /// A robot: spherized on the device thread (it reads its own links).
    Robot(PathBuf),
}

fn load(item: &Item, opts: &BatchOptions) -> Result<(Loaded, InputId)> {
    // The identity is taken just before the read, so it records what was built.
    let id = input_identity(item, opts)?;
    Ok((load_input(item, opts)?, id))
}

fn load_input(item: &Item, opts: &BatchOptions) -> Result<Loaded> {
    match &item.source {
        Source::File(p) => Ok(Loaded::Grid(
            read_grid(p, &opts.read, opts.threshold)?,
            None,
            None,
        )),
        Source::Shape(s) => Ok(Loaded::Grid(crate::shapes::parse_shape(s)?, None, None)),
        Source::Mesh(p) => {
            let mut warn = |_: &str| {};
            if opts.extra.centre_only {
                let v = crate::mesh::load_mesh(p, &opts.extra.voxelize, &mut warn)?;
                Ok(Loaded::Grid(v.grid, Some(v.world), None))
            } else {
                let (v, s) =
                    crate::mesh::bound::load_mesh_bounded(p, &opts.extra.voxelize, &mut warn)?;
                Ok(Loaded::Grid(v.grid, Some(v.world), Some(s)))
            }
        }
        Source::Robot(p) => Ok(Loaded::Robot(p.clone())),
    }
}

/// Stages (writes to temporary files, not yet in place) the formats beyond the JSON for the
/// tree written at `out`.
fn stage_extras(
    tree: &SphereTree,
    out: &Path,
    world: Option<&crate::export::World>,
    extra: &BatchExtras,
) -> Result<Vec<Staged>> {
    let mut staged = Vec::new();
    use crate::export::{self, Format};
    let w = match world {
        Some(w) => *w,
        None => export::World {
            voxel_size: extra.voxel_size.unwrap_or(1.0),
            ..Default::default()
        },
    };
    for (f, p) in extra_paths(out, &extra.formats) {
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "object".into());
        let name = name.strip_suffix(".flat").unwrap_or(&name).to_string();
        match f {
            Format::Json => {}
            Format::Sph => {
                let t = export::sph::to_sph_fixed(
                    tree,
                    &w,
                    extra.branch.unwrap_or(export::sph::DEFAULT_BRANCH),
                    extra.sph_levels.unwrap_or(export::sph::DEFAULT_LEVELS),
                )
                .map_err(|e| Error::format(&p, e.to_string()))?;
                staged.push(stage(&p, |wr| export::sph::write_sph(wr, &p, &t))?);
            }
            Format::Flat | Format::Urdf | Format::Obj => {
                if f == Format::Urdf && world.is_none() && extra.voxel_size.is_none() {
                    return Err(Error::format(
                        &p,
                        "URDF is in metres and a volume's voxels have no unit: give --voxel-size (metres per voxel)",
                    ));
                }
                let level = export::choose_level(tree, extra.max_spheres)
                    .map_err(|e| Error::format(&p, e.to_string()))?;
                let spheres = export::level_spheres(tree, level, &w)?;
                staged.push(stage(&p, |wr| match f {
                    Format::Flat => export::flat::write_flat(wr, &p, &spheres),
                    Format::Urdf => export::urdf::write_urdf(wr, &p, &name, &spheres),
                    _ => export::obj::write_obj_detail(wr, &p, &spheres, extra.obj_detail),
                })?);
            }
        }
    }
    Ok(staged)
}

/// Writes every file of a built item all or nothing: each format to its temporary file first
/// (any failure removes them all and leaves the previous outputs as they were), then the old
/// identity record goes, the files are renamed into place (the JSON last) and the new record
/// is written. A kill part-way leaves no record, so the resume rebuilds the item whole.
fn write_item(
    item: &Item,
    tree: &SphereTree,
    world: Option<&crate::export::World>,
    opts: &BatchOptions,
    input: InputId,
) -> Result<()> {
    let out = opts.out_dir.join(&item.output);
    let mut staged = stage_extras(tree, &out, world, &opts.extra)?;
    staged.push(stage(&out, |w| {
        crate::export::write_tree_json(w, &out, tree, world)
    })?);
    let side = provenance::sidecar_path(&out);
    match std::fs::remove_file(&side) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(&side, e)),
    }
    for st in staged {
        st.commit()?;
    }
    write_sidecar(item, opts, input)
}

fn report_built(item: &Item, tree: &SphereTree, st: &BuildStats, read_s: f64) -> ItemReport {
    let mut seconds = BTreeMap::new();
    seconds.insert("read", read_s);
    seconds.insert("medial_axis", st.medial_axis.as_secs_f64());
    seconds.insert("or_reduce", st.or_reduce.as_secs_f64());
    seconds.insert("linking", st.linking.as_secs_f64());
    seconds.insert("extension", st.extension.as_secs_f64());
    seconds.insert("error", st.error.as_secs_f64());
    seconds.insert("build", st.total.as_secs_f64());
    ItemReport {
        spheres_per_level: tree.levels.iter().map(|l| l.spheres.len()).collect(),
        error_percent_per_level: tree.levels.iter().map(|l| l.error_percent).collect(),
        seconds,
        ..ItemReport::new(item, Status::Built)
    }
}

fn report_failed(item: &Item, e: &dyn std::fmt::Display) -> ItemReport {
    ItemReport {
        error: Some(crate::flags::as_flags(&e.to_string())),
        ..ItemReport::new(item, Status::Failed)
    }
}

/// Runs the batch; returns every item's report (in item order). One failing item never stops
/// the batch; the caller decides the exit code from the reports.
pub fn run_batch<B: Backend>(
    backend: &mut B,
    items: &[Item],
    opts: &BatchOptions,
    on_event: &mut dyn FnMut(Event),
) -> Result<Vec<ItemReport>> {
    check_names(items, &opts.extra.formats)?;
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| Error::io(&opts.out_dir, e))?;
    let ours: std::collections::HashSet<String> = items
        .iter()
        .flat_map(|it| item_files(it, &opts.extra.formats))
        .collect();
    crate::io::atomic::clean_stale_temps(&opts.out_dir, &ours, crate::io::atomic::TEMP_GRACE);
    let summary_path = opts.out_dir.join(&opts.summary);
    let mut summary = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&summary_path)
        .map_err(|e| Error::io(&summary_path, e))?;

    let reasons: Vec<Option<String>> = items
        .iter()
        .map(|it| {
            if opts.force {
                Some("--force".to_string())
            } else {
                why_build(it, opts)
            }
        })
        .collect();
    let todo: Vec<usize> = (0..items.len()).filter(|&i| reasons[i].is_some()).collect();
    let mut needed = vec![false; items.len()];
    todo.iter().for_each(|&i| needed[i] = true);
    on_event(Event::Start {
        total: items.len(),
        todo: todo.len(),
    });
    for &i in &todo {
        if let Some(why) = reasons[i].as_deref().filter(|w| *w != "new") {
            on_event(Event::Rebuild {
                item: &items[i],
                why,
            });
        }
    }
    let mut reports: Vec<Option<ItemReport>> = vec![None; items.len()];
    let mut emit = |mut rep: ItemReport,
                    reports: &mut Vec<Option<ItemReport>>,
                    idx: usize,
                    on_event: &mut dyn FnMut(Event)|
     -> Result<()> {
        if rep.status != Status::Skipped {
            rep.reason = reasons[idx].clone();
        }
        let mut line =
            serde_json::to_string(&rep).map_err(|e| Error::format(&summary_path, e.to_string()))?;
        line.push('\n');
        summary
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&summary_path, e))?;
        on_event(Event::Done(&rep));
        reports[idx] = Some(rep);
        Ok(())
    };
    for (i, item) in items.iter().enumerate() {
        if !needed[i] {
            let rep = ItemReport::new(item, Status::Skipped);
            emit(rep, &mut reports, i, on_event)?;
        }
    }

    std::thread::scope(|scope| -> Result<()> {
        // Reader: inputs ahead of the device.
        let (load_tx, load_rx) =
            sync_channel::<(usize, Result<(Loaded, InputId)>, f64)>(opts.prefetch.clamp(1, 64));
        let todo_r = &todo;
        scope.spawn(move || {
            for &i in todo_r {
                let t = Instant::now();
                let g = load(&items[i], opts);
                if load_tx.send((i, g, t.elapsed().as_secs_f64())).is_err() {
                    break;
                }
            }
        });
        // Writer: trees to files, behind the device.
        let (write_tx, write_rx) = sync_channel::<(
            usize,
            SphereTree,
            Option<crate::export::World>,
            ItemReport,
            InputId,
        )>(2);
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(usize, ItemReport)>();
        scope.spawn(move || {
            for (i, tree, world, mut rep, id) in write_rx {
                let t = Instant::now();
                let r = write_item(&items[i], &tree, world.as_ref(), opts, id);
                let rep = match r {
                    Ok(()) => {
                        rep.seconds.insert("write", t.elapsed().as_secs_f64());
                        rep
                    }
                    Err(e) => report_failed(&items[i], &e),
                };
                if done_tx.send((i, rep)).is_err() {
                    break;
                }
            }
        });
        for (i, loaded, read_s) in load_rx {
            let item = &items[i];
            match loaded {
                Ok((Loaded::Robot(p), id)) => {
                    let t = Instant::now();
                    let ro = crate::robot::RobotOptions {
                        build: opts.build.clone(),
                        force: true,
                        ..opts.extra.robot.clone()
                    };
                    let out = opts.out_dir.join(&item.output);
                    let _ = std::fs::remove_file(provenance::sidecar_path(&out));
                    let rep =
                        match crate::robot::spherize_robot(backend, &p, &out, &ro, &mut |_| {})
                            .and_then(|r| write_sidecar(item, opts, id).map(|()| r))
                        {
                            Ok(r) => {
                                let mut seconds = BTreeMap::new();
                                seconds.insert("build", t.elapsed().as_secs_f64());
                                ItemReport {
                                    spheres_per_level: r.links.iter().map(|l| l.spheres).collect(),
                                    seconds,
                                    ..ItemReport::new(item, Status::Built)
                                }
                            }
                            Err(e) => report_failed(item, &e),
                        };
                    emit(rep, &mut reports, i, on_event)?;
                }
                Ok((Loaded::Grid(g, world, surface), id)) => {
                    let res =
                        build(backend, &g, &opts.build, &mut |_| {}).and_then(|(mut tree, st)| {
                            if let Some(s) = &surface {
                                crate::mesh::bound::bound_tree(&mut tree, s)?;
                                crate::tree::recount(&mut tree, &g);
                            }
                            Ok((tree, st))
                        });
                    match res {
                        Ok((tree, st)) => {
                            let rep = report_built(item, &tree, &st, read_s);
                            write_tx.send((i, tree, world, rep, id)).map_err(|_| {
                                Error::Invalid("internal: the writer thread stopped".into())
                            })?;
                        }
                        Err(e) => {
                            let e = match &item.source {
                                Source::Mesh(p) => Error::format(p, e.to_string()),
                                _ => e,
                            };
                            emit(report_failed(item, &e), &mut reports, i, on_event)?
                        }
                    }
                }
                Err(e) => emit(report_failed(item, &e), &mut reports, i, on_event)?,
            }
            while let Ok((j, rep)) = done_rx.try_recv() {
                emit(rep, &mut reports, j, on_event)?;
            }
        }
        drop(write_tx);
        for (j, rep) in done_rx {
            emit(rep, &mut reports, j, on_event)?;
        }
        Ok(())
    })?;
    Ok(reports.into_iter().flatten().collect())
}
