//! The picture of `examples/instanced` (its drawing code, included as it is): one level of a
//! tree drawn as instanced spheres from the node buffer uploaded with VERTEX usage, on the
//! test's own device. Every pixel is checked against a CPU ray cast of the same camera: a
//! pixel shows the nearest sphere under it, or nothing, except within a hair of a silhouette
//! or of a depth tie.
#[path = "../../examples/instanced/draw.rs"]
#[allow(dead_code)]
mod draw;

use crate::common::gpu_context;
use draw::{draw_level, Camera, Shading};
use glam::Vec3;
use hdma::layout::{upload_to, UploadOptions};
use hdma::tree::{build, Algorithm, BuildOptions};

/// What a CPU ray cast sees at pixel `(x, y)`: the nearest sphere's node index (or `None`),
/// and whether the answer is certain (not within `eps` of an edge or a depth tie).
fn cast(
    nodes: &[hdma::layout::Node],
    first: u32,
    cam: &Camera,
    p: Vec3,
    eps: f32,
) -> (Option<u32>, bool) {
    let mut hits: Vec<(f32, u32)> = Vec::new();
    let mut certain = true;
    for (i, n) in nodes.iter().enumerate() {
        let c = Vec3::from(n.center);
        let rel = c - p;
        let along = rel.dot(cam.forward);
        let d = (rel - cam.forward * along).length();
        if (d - n.radius).abs() < eps * n.radius.max(1.0) {
            certain = false;
        }
        if d < n.radius {
            let t = along - (n.radius * n.radius - d * d).sqrt();
            hits.push((t, first + i as u32));
        }
    }
    hits.sort_by(|a, b| a.0.total_cmp(&b.0));
    if hits.len() > 1 && hits[1].0 - hits[0].0 < eps * 4.0 {
        certain = false;
    }
    (hits.first().map(|h| h.1), certain)
}

#[test]
fn instanced_spheres_show_the_nearest_sphere_at_every_pixel() {
    let Some(ctx) = gpu_context() else { return };
    let (device, queue) = (ctx.device().clone(), ctx.queue().clone());
    for (spec, algorithm, level) in [
        ("torus:40", Algorithm::Tight, 2usize),
        ("balls:48", Algorithm::Extended, 1),
        ("ellipsoid:36", Algorithm::Tight, 3),
    ] {
        let g = hdma::shapes::parse_shape(spec).unwrap();
        let opts = BuildOptions {
            algorithm,
            ..Default::default()
        };
        let (tree, _) = build(&mut hdma::backend::CpuBackend, &g, &opts, &mut |_| {}).unwrap();
        let level = level.min(tree.levels.len() - 1);
        let up = upload_to(
            &device,
            &tree,
            &UploadOptions::default().with_usage(wgpu::BufferUsages::VERTEX),
        )
        .unwrap();
        let range = up.levels[level];
        let nodes = &up.nodes[range.first as usize..][..range.count as usize];
        let cam = Camera::framing(nodes, Vec3::new(-1.0, -0.8, -0.6));
        let (w, h) = (96u32, 72u32);
        let rgba = draw_level(
            &device,
            &queue,
            &up.buffers.nodes,
            range,
            &cam,
            w,
            h,
            Shading::Id,
        );
        let (mut checked, mut covered, mut wrong) = (0, 0, Vec::new());
        let mut shown = std::collections::HashSet::new();
        for y in 0..h {
            for x in 0..w {
                let px = &rgba[((y * w + x) * 4) as usize..][..4];
                let id = px[0] as u32 | (px[1] as u32) << 8 | (px[2] as u32) << 16;
                let got = id.checked_sub(1);
                let (want, certain) = cast(nodes, range.first, &cam, cam.pixel(x, y, w, h), 1e-3);
                if let Some(g) = got {
                    shown.insert(g);
                }
                if !certain {
                    continue;
                }
                checked += 1;
                covered += want.is_some() as usize;
                if got != want {
                    wrong.push((x, y, got, want));
                }
            }
        }
        assert!(
            wrong.is_empty(),
            "{spec} level {level}: {} pixels differ, e.g. {:?}",
            wrong.len(),
            &wrong[..wrong.len().min(5)]
        );
        // The test means something: most pixels decided, a real share covered, many spheres seen.
        assert!(
            checked as f64 > 0.9 * (w * h) as f64,
            "{spec}: only {checked} certain pixels"
        );
        assert!(
            covered as f64 > 0.08 * (w * h) as f64,
            "{spec}: {covered} covered pixels"
        );
        assert!(
            shown.len() >= (range.count as usize).min(4),
            "{spec}: {} of {} spheres visible",
            shown.len(),
            range.count
        );
        // The lit picture has the same silhouette.
        let lit = draw_level(
            &device,
            &queue,
            &up.buffers.nodes,
            range,
            &cam,
            w,
            h,
            Shading::Lit,
        );
        assert_eq!(&rgba[..3], &[0, 0, 0], "{spec}: the corner is background");
        let background = &lit[..3];
        for i in 0..(w * h) as usize {
            let bg = &lit[4 * i..4 * i + 3] == background;
            let empty = rgba[4 * i..4 * i + 3] == [0, 0, 0];
            assert_eq!(
                bg,
                empty,
                "{spec}: pixel {i} lit {:?} id {:?}",
                &lit[4 * i..4 * i + 4],
                &rgba[4 * i..4 * i + 4]
            );
        }
    }
}
