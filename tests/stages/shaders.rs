//! Every kernel in `shaders/`, assembled exactly as at load time (prelude + params + envelope +
//! generated bindings + kernel), parses and validates with naga, and its reflection matches the
//! kernel table of `src/gpu/kernels.rs`: the uniform struct's member offsets against the Rust
//! struct (`std::mem::offset_of!`), each binding's kind and access, the workgroup size. No GPU
//! needed.
use hdma::gpu::kernels::{kernel_source, Kernel, KernelDef, Params, RdmaHeader, Ty, WORKGROUP};
use naga::{AddressSpace, ScalarKind, StorageAccess, TypeInner};
use std::path::Path;

fn parse(label: &str, src: &str) -> naga::Module {
    let module = match naga::front::wgsl::parse_str(src) {
        Ok(m) => m,
        Err(e) => panic!("{label}: WGSL parse error:\n{}", e.emit_to_string(src)),
    };
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    );
    if let Err(e) = v.validate(&module) {
        panic!("{label}: validation error:\n{}", e.emit_to_string(src));
    }
    module
}

fn defs() -> impl Iterator<Item = &'static KernelDef> {
    Kernel::ALL.iter().map(|k| k.def())
}

#[test]
fn every_kernel_validates_with_one_and_several_chunks() {
    for def in defs() {
        for (chunks, shift) in [(1, 0), (2, 25), (4, 25), (5, 10)] {
            let label = format!("{}.wgsl:{} ({chunks} chunks)", def.file, def.entry);
            parse(&label, &kernel_source(def, chunks, shift));
        }
    }
}

#[test]
fn every_shader_file_is_a_kernel_or_a_prelude() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("shaders/") {
        let p = e.expect("entry").path();
        if p.extension().and_then(|x| x.to_str()) != Some("wgsl") {
            continue;
        }
        let stem = p
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        if stem == "params" || stem == "envelope" {
            continue;
        }
        n += 1;
        let defs: Vec<_> = defs().filter(|d| d.file == stem).collect();
        assert!(
            !defs.is_empty(),
            "{} is not loaded by src/gpu/kernels.rs",
            p.display()
        );
        // The embedded text is the file on disk.
        let text = std::fs::read_to_string(&p).expect("read");
        assert!(
            defs.iter().all(|d| d.source == text),
            "{}: stale embedded source",
            p.display()
        );
    }
    let mut files: Vec<_> = defs().map(|d| d.file).collect();
    files.dedup();
    assert_eq!(n, files.len(), "kernel files on disk and in the table");
}

#[test]
fn preludes_validate_alone() {
    // The generated prelude and params.wgsl are self-contained; envelope.wgsl with stub line
    // functions.
    let prelude = format!(
        "{}{}",
        hdma::gpu::wgsl::prelude(),
        hdma::gpu::kernels::PARAMS_WGSL
    );
    parse("prelude + params.wgsl", &prelude);
    let stubs = "fn site_g(j: u32) -> i32 { return i32(j); }\n\
                 fn line_ld(k: u32) -> i32 { return 0; }\n\
                 fn line_st(k: u32, v: i32) {}\n\
                 fn emit(k: u32, s: i32, v: i32) {}\n";
    let src = format!("{prelude}{}{stubs}", hdma::gpu::kernels::ENVELOPE_WGSL);
    parse("envelope.wgsl", &src);
}

/// `(name, offset)` of a struct type's members, and its span.
fn members(m: &naga::Module, ty: naga::Handle<naga::Type>) -> (Vec<(String, usize)>, usize) {
    match &m.types[ty].inner {
        TypeInner::Struct { members, span } => (
            members
                .iter()
                .map(|x| (x.name.clone().unwrap_or_default(), x.offset as usize))
                .collect(),
            *span as usize,
        ),
        t => panic!("not a struct: {t:?}"),
    }
}

fn owned(fields: &[(&str, usize)]) -> Vec<(String, usize)> {
    fields.iter().map(|(n, o)| (n.to_string(), *o)).collect()
}

/// The table's type of a binding, as naga sees it.
fn check_type(label: &str, m: &naga::Module, ty: naga::Handle<naga::Type>, want: Ty) {
    let inner = &m.types[ty].inner;
    let scalar = |t: naga::Handle<naga::Type>| match &m.types[t].inner {
        TypeInner::Scalar(s) => (false, s.kind, s.width),
        TypeInner::Atomic(s) => (true, s.kind, s.width),
        TypeInner::Struct { .. } => (false, ScalarKind::AbstractInt, 0),
        t => panic!("{label}: unexpected element {t:?}"),
    };
    match want {
        Ty::RdmaMarks | Ty::RdmaMarksRead => {
            let (mem, span) = members(m, ty);
            let mut expect = owned(RdmaHeader::FIELDS);
            expect.push(("words".into(), std::mem::size_of::<RdmaHeader>()));
            assert_eq!(mem, expect, "{label}: RdmaMarks layout vs RdmaHeader");
            assert!(span >= std::mem::size_of::<RdmaHeader>(), "{label}");
            let name = m.types[ty].name.clone().unwrap_or_default();
            let expect_name = if want == Ty::RdmaMarks {
                "RdmaMarks"
            } else {
                "RdmaMarksRead"
            };
            assert_eq!(name, expect_name, "{label}");
        }
        _ => {
            let TypeInner::Array { base, .. } = inner else {
                panic!("{label}: not an array: {inner:?}")
            };
            let got = scalar(*base);
            let expect = match want {
                Ty::I32 => (false, ScalarKind::Sint, 4),
                Ty::U32 => (false, ScalarKind::Uint, 4),
                Ty::AtomicI32 => (true, ScalarKind::Sint, 4),
                Ty::AtomicU32 => (true, ScalarKind::Uint, 4),
                Ty::Node | Ty::LevelRange => {
                    let name = m.types[*base].name.clone().unwrap_or_default();
                    assert_eq!(name, format!("{want:?}"), "{label}");
                    (false, ScalarKind::AbstractInt, 0)
                }
                _ => unreachable!(),
            };
            assert_eq!(got, expect, "{label}: element type");
        }
    }
}

#[test]
fn reflection_matches_the_kernel_table() {
    // The Rust side of the uniform layout is `offset_of!` (FIELDS is generated with it).
    assert_eq!(
        Params::FIELDS
            .iter()
            .find(|(n, _)| *n == "threads")
            .map(|f| f.1),
        Some(std::mem::offset_of!(Params, threads))
    );
    for def in defs() {
        for (chunks, shift) in [(1u32, 0u32), (3, 10)] {
            let label = format!("{}.wgsl:{} ({chunks} chunks)", def.file, def.entry);
            let m = parse(&label, &kernel_source(def, chunks, shift));
            // Workgroup size.
            let ep = m
                .entry_points
                .iter()
                .find(|e| e.name == def.entry)
                .unwrap_or_else(|| panic!("{label}: no entry point"));
            assert_eq!(ep.stage, naga::ShaderStage::Compute, "{label}");
            assert_eq!(ep.workgroup_size, [WORKGROUP, 1, 1], "{label}");
            // The expected bindings: 0 = uniform, then each table binding (chunks times when
            // chunked).
            let mut expect = Vec::new();
            for bd in def.bindings {
                let n = if bd.chunked { chunks } else { 1 };
                for c in 0..n {
                    let name = if bd.chunked {
                        format!("{}_{c}", bd.name)
                    } else {
                        bd.name.to_string()
                    };
                    expect.push((name, bd));
                }
            }
            let mut seen = vec![false; expect.len() + 1];
            for (_, var) in m.global_variables.iter() {
                let Some(rb) = &var.binding else { continue };
                assert_eq!(rb.group, 0, "{label}");
                let b = rb.binding as usize;
                assert!(b < seen.len(), "{label}: binding {b} not in the table");
                assert!(!seen[b], "{label}: binding {b} twice");
                seen[b] = true;
                if b == 0 {
                    assert_eq!(var.space, AddressSpace::Uniform, "{label}: binding 0");
                    let (wname, fields, size) = def.uniform();
                    assert_eq!(
                        m.types[var.ty].name.as_deref(),
                        Some(wname),
                        "{label}: uniform type"
                    );
                    let (mem, span) = members(&m, var.ty);
                    assert_eq!(mem, owned(fields), "{label}: uniform offsets vs Rust");
                    assert_eq!(span, size, "{label}: uniform size vs Rust");
                    continue;
                }
                let (name, bd) = &expect[b - 1];
                let vl = format!("{label}: binding {b} ({name})");
                assert_eq!(var.name.as_deref(), Some(name.as_str()), "{vl}");
                let AddressSpace::Storage { access } = var.space else {
                    panic!("{vl}: not a storage buffer")
                };
                let rw = StorageAccess::LOAD | StorageAccess::STORE;
                if bd.read_write() {
                    assert_eq!(access, rw, "{vl}: access");
                } else {
                    assert_eq!(access, StorageAccess::LOAD, "{vl}: access");
                }
                check_type(&vl, &m, var.ty, bd.ty);
            }
            assert!(seen.iter().all(|&s| s), "{label}: unbound table entries");
        }
    }
}

#[test]
fn chunk_limit_is_derived_from_the_table() {
    // Power labeling binds five per-voxel buffers and the marks: 32 storage buffers per stage
    // (lavapipe) give 6 chunks, wgpu's default 8 give 1.
    assert_eq!(hdma::gpu::kernels::max_chunks(32), 6);
    assert_eq!(hdma::gpu::kernels::max_chunks(8), 1);
    assert_eq!(hdma::gpu::kernels::max_chunks(4), 1);
}
