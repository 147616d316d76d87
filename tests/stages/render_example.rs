//! The renderer behind `examples/render.rs`: a valid PNG (signature, IHDR, CRCs, zlib data of
//! the right size) with content: background, grey object voxels and coloured spheres.
use hdma::gpu::{GpuBackend, GpuContext};
use hdma::render::{encode_png, render_level, Image, RenderOptions, BACKGROUND};
use hdma::tree::{build, BuildOptions};
use std::collections::HashSet;
use std::io::Read;
use std::sync::Arc;

fn ctx() -> Option<Arc<GpuContext>> {
    match GpuContext::new() {
        Ok(c) => Some(Arc::new(c)),
        Err(_) if crate::common::may_skip_gpu() => None,
        Err(e) => panic!("{e}"),
    }
}

fn crc(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A minimal PNG reader for what `encode_png` writes: checks the signature, chunk CRCs, IHDR
/// (8-bit RGBA), inflates IDAT and undoes filter 0.
fn decode(png: &[u8]) -> Image {
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "signature");
    let mut p = 8;
    let (mut w, mut h) = (0, 0);
    let mut idat = Vec::new();
    let mut kinds = Vec::new();
    while p < png.len() {
        let len = u32::from_be_bytes(png[p..p + 4].try_into().unwrap()) as usize;
        let kind = &png[p + 4..p + 8];
        let data = &png[p + 8..p + 8 + len];
        let stored = u32::from_be_bytes(png[p + 8 + len..p + 12 + len].try_into().unwrap());
        assert_eq!(crc(&png[p + 4..p + 8 + len]), stored, "CRC of {kind:?}");
        match kind {
            b"IHDR" => {
                assert_eq!(len, 13);
                w = u32::from_be_bytes(data[0..4].try_into().unwrap());
                h = u32::from_be_bytes(data[4..8].try_into().unwrap());
                assert_eq!(&data[8..13], &[8, 6, 0, 0, 0], "8-bit RGBA, no interlace");
            }
            b"IDAT" => idat.extend_from_slice(data),
            _ => {}
        }
        kinds.push(kind.to_vec());
        p += 12 + len;
    }
    assert_eq!(p, png.len());
    assert_eq!(kinds.first().unwrap(), b"IHDR");
    assert_eq!(kinds.last().unwrap(), b"IEND");
    let mut raw = Vec::new();
    flate2::read::ZlibDecoder::new(&idat[..])
        .read_to_end(&mut raw)
        .unwrap();
    let stride = w as usize * 4 + 1;
    assert_eq!(raw.len(), stride * h as usize, "inflated size");
    let mut rgba = Vec::new();
    for row in raw.chunks_exact(stride) {
        assert_eq!(row[0], 0, "filter type");
        rgba.extend_from_slice(&row[1..]);
    }
    Image {
        width: w,
        height: h,
        rgba,
    }
}

#[test]
fn rendered_levels_are_valid_pngs_with_object_and_spheres() {
    let Some(ctx) = ctx() else { return };
    let grid = hdma::shapes::parse_shape("torus:40").unwrap();
    let mut backend = GpuBackend::with_context(ctx.clone()).unwrap();
    let (tree, _) = build(&mut backend, &grid, &BuildOptions::default(), &mut |_| {}).unwrap();
    let mut previous: Option<Vec<u8>> = None;
    for level in [0, tree.levels.len() - 1] {
        let opts = RenderOptions {
            level,
            width: 160,
            height: 120,
            ..Default::default()
        };
        let img = render_level(&ctx, &tree, &grid, &opts).unwrap();
        let png = encode_png(&img).unwrap();
        if let Some(dir) = std::env::var_os("HDMA_RENDER_OUT") {
            std::fs::write(
                std::path::Path::new(&dir).join(format!("level{level}.png")),
                &png,
            )
            .unwrap();
        }
        let back = decode(&png);
        assert_eq!((back.width, back.height), (160, 120));
        assert_eq!(back, img, "PNG round trip");
        let px: Vec<[u8; 4]> = img
            .rgba
            .chunks_exact(4)
            .map(|c| c.try_into().unwrap())
            .collect();
        assert!(px.iter().all(|p| p[3] == 255), "opaque");
        let colours: HashSet<[u8; 4]> = px.iter().copied().collect();
        assert!(
            colours.len() >= 8,
            "level {level}: {} colours",
            colours.len()
        );
        let fg = px.iter().filter(|&&p| p != BACKGROUND).count();
        assert!(
            fg > px.len() / 10 && fg < px.len(),
            "level {level}: {fg} of {} pixels drawn",
            px.len()
        );
        // Coloured (sphere) pixels and the corners left as background.
        let coloured = px
            .iter()
            .filter(|p| p[0].abs_diff(p[1]) > 20 || p[1].abs_diff(p[2]) > 20)
            .count();
        assert!(
            coloured > px.len() / 20,
            "level {level}: {coloured} coloured pixels"
        );
        assert_eq!(px[0], BACKGROUND);
        assert_ne!(previous.as_ref(), Some(&img.rgba), "levels differ");
        previous = Some(img.rgba);
    }
    // Without spheres in front, the object alone is grey: render with transparent spheres.
    let opts = RenderOptions {
        level: 0,
        width: 64,
        height: 64,
        sphere_alpha: 0.0,
        ..Default::default()
    };
    let img = render_level(&ctx, &tree, &grid, &opts).unwrap();
    let grey = img
        .rgba
        .chunks_exact(4)
        .filter(|p| p != &BACKGROUND && p[0] == p[1] && p[1] == p[2])
        .count();
    assert!(grey > 64 * 64 / 10, "{grey} grey object pixels");
    assert!(render_level(
        &ctx,
        &tree,
        &grid,
        &RenderOptions {
            level: tree.levels.len(),
            ..Default::default()
        }
    )
    .is_err());
}

/// `cargo test` builds the examples next to the test binaries: run `examples/render` itself
/// headless and check its PNG.
#[test]
fn the_render_example_runs_headless_and_writes_a_png_with_content() {
    if ctx().is_none() {
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap().join("examples");
    let example = dir.join(format!("render{}", std::env::consts::EXE_SUFFIX));
    if !example.exists() {
        // `cargo test --test render_example` alone does not build examples.
        eprintln!(
            "{} not built; run the whole `cargo test`",
            example.display()
        );
        return;
    }
    let out_dir = tempfile::tempdir().unwrap();
    let out = out_dir.path().join("level.png");
    let o = std::process::Command::new(&example)
        .args([
            "--shape",
            "torus:32",
            "--level",
            "2",
            "--size",
            "96x80",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = decode(&std::fs::read(&out).unwrap());
    assert_eq!((img.width, img.height), (96, 80));
    let colours: HashSet<&[u8]> = img.rgba.chunks_exact(4).collect();
    assert!(colours.len() >= 8, "{} colours", colours.len());
    let fg = img
        .rgba
        .chunks_exact(4)
        .filter(|p| *p != BACKGROUND)
        .count();
    assert!(fg > 96 * 80 / 10, "{fg} pixels drawn");
}
