//! One level as URDF collision spheres of a single link:
//! `<robot name=..><link name=..><collision><origin xyz="x y z"/><geometry><sphere radius="r"/></geometry></collision>...</link></robot>`.
use super::{io_err, sanitize_name, WorldSphere};
use crate::error::Result;
use std::io::Write;
use std::path::Path;

/// Writes `spheres` as a URDF robot `name` with one link `name` (both sanitized); `path`
/// names the file in errors.
pub fn write_urdf(
    w: &mut dyn Write,
    path: &Path,
    name: &str,
    spheres: &[WorldSphere],
) -> Result<()> {
    write_urdf_named(w, path, name, name, spheres)
}

/// [`write_urdf`] with the robot and link names apart. The link gets an `<inertial>`
/// (consumers such as PyBullet warn without one): mass 1 at the spheres' centroid, the inertia
/// of a solid ball of that mass holding every sphere (a placeholder: the densities are not
/// known).
pub fn write_urdf_named(
    w: &mut dyn Write,
    path: &Path,
    robot: &str,
    link: &str,
    spheres: &[WorldSphere],
) -> Result<()> {
    let (robot, name) = (sanitize_name(robot), sanitize_name(link));
    let mut s = String::with_capacity(160 * spheres.len() + 128);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str(&format!(
        "<robot name=\"{robot}\">\n  <link name=\"{name}\">\n"
    ));
    let n = spheres.len().max(1) as f64;
    let c: [f64; 3] =
        std::array::from_fn(|a| spheres.iter().map(|sp| sp.center[a]).sum::<f64>() / n);
    let big = spheres
        .iter()
        .map(|sp| ((0..3).map(|a| (sp.center[a] - c[a]).powi(2)).sum::<f64>()).sqrt() + sp.radius)
        .fold(0.0, f64::max);
    let i = (0.4 * big * big).max(1e-12);
    s.push_str(&format!(
        "    <inertial>\n      <origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\n      <mass value=\"1\"/>\n      <inertia ixx=\"{i}\" ixy=\"0\" ixz=\"0\" iyy=\"{i}\" iyz=\"0\" izz=\"{i}\"/>\n    </inertial>\n",
        c[0], c[1], c[2]
    ));
    for (i, sp) in spheres.iter().enumerate() {
        let [x, y, z] = sp.center;
        s.push_str(&format!(
            "    <collision name=\"sphere_{i}\">\n      <origin xyz=\"{x} {y} {z}\" rpy=\"0 0 0\"/>\n      <geometry><sphere radius=\"{}\"/></geometry>\n    </collision>\n",
            sp.radius
        ));
    }
    s.push_str("  </link>\n</robot>\n");
    w.write_all(s.as_bytes()).map_err(io_err(path))
}

/// Reads back the collision spheres of a URDF written by [`write_urdf`] (a small scanner for
/// `<origin xyz=".."/>` followed by `<sphere radius=".."/>`, not a general XML parser).
pub fn read_urdf_spheres(text: &str) -> Vec<WorldSphere> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("<collision") {
        rest = &rest[i + 10..];
        let end = rest.find("</collision>").unwrap_or(rest.len());
        let block = &rest[..end];
        let attr = |key: &str| -> Option<&str> {
            let k = block.find(key)? + key.len();
            let e = block[k..].find('"')?;
            Some(&block[k..k + e])
        };
        let xyz: Option<Vec<f64>> = attr("xyz=\"").map(|v| {
            v.split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect()
        });
        let r: Option<f64> = attr("radius=\"").and_then(|v| v.parse().ok());
        if let (Some(c), Some(r)) = (xyz, r) {
            if c.len() == 3 {
                out.push(WorldSphere {
                    center: [c[0], c[1], c[2]],
                    radius: r,
                });
            }
        }
        rest = &rest[end..];
    }
    out
}
