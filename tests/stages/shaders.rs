//! Every kernel in `shaders/`, assembled exactly as at load time (params + envelope +
//! generated bindings + kernel), parses and validates with naga. No GPU needed.
use hdma::gpu::kernels::{kernel_source, KERNELS};
use std::path::Path;

fn validate(label: &str, src: &str) {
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
}

#[test]
fn every_kernel_validates_with_one_and_several_chunks() {
    for def in KERNELS {
        for (chunks, shift) in [(1, 0), (2, 25), (4, 25), (5, 10)] {
            let label = format!("{}.wgsl:{} ({chunks} chunks)", def.file, def.entry);
            validate(&label, &kernel_source(def, chunks, shift));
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
        let defs: Vec<_> = KERNELS.iter().filter(|d| d.file == stem).collect();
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
    assert!(n >= 11, "expected the 11 kernel files, found {n}");
}

#[test]
fn preludes_validate_alone() {
    // params.wgsl is self-contained; envelope.wgsl with stub line functions.
    validate("params.wgsl", hdma::gpu::kernels::PARAMS_WGSL);
    let stubs = "fn site_g(j: u32) -> i32 { return i32(j); }\n\
                 fn line_ld(k: u32) -> i32 { return 0; }\n\
                 fn line_st(k: u32, v: i32) {}\n\
                 fn emit(k: u32, s: i32, v: i32) {}\n";
    let src = format!(
        "{}{}{stubs}",
        hdma::gpu::kernels::PARAMS_WGSL,
        hdma::gpu::kernels::ENVELOPE_WGSL
    );
    validate("envelope.wgsl", &src);
}
