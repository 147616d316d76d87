//! What `hdma robot` writes: the spherized URDF (collisions replaced by spheres, everything
//! else as written), cuRobo's `collision_spheres` YAML and a MuJoCo MJCF of sphere geoms.
use super::geometry::{apply, quaternion};
use super::urdf::{Pose, Urdf};
use crate::export::WorldSphere;

/// The spheres of one link, in the link frame (metres), padding included.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkSpheres {
    /// Name of the link.
    pub link: String,
    /// Its spheres.
    pub spheres: Vec<WorldSphere>,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The URDF text with every link that has spheres getting them as its collision elements
/// (its old `<collision>` elements removed, the spheres written where the first one was);
/// visuals, inertials, joints and links without spheres are kept byte for byte.
///
/// `visual_path` maps a visual mesh `filename` to the text to write instead (e.g. a path from
/// the output folder); `None` keeps it.
pub fn spherized_urdf(
    urdf: &Urdf,
    spheres: &[LinkSpheres],
    visual_path: &dyn Fn(&str) -> Option<String>,
) -> String {
    let text = &urdf.text;
    // (start, end, replacement) edits, sorted by start.
    let mut edits: Vec<(usize, usize, String)> = Vec::new();
    for (r, name) in &urdf.visual_meshes {
        if let Some(p) = visual_path(name) {
            edits.push((r.start, r.end, xml_escape(&p)));
        }
    }
    for ls in spheres {
        let Some(link) = urdf.links.iter().find(|l| l.name == ls.link) else {
            continue;
        };
        for (k, c) in link.collisions.iter().enumerate() {
            // Take the element's line indentation with it.
            let mut start = c.range.start;
            let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
            if text[line_start..start].trim().is_empty() {
                start = line_start;
            }
            let mut end = c.range.end;
            let rest = &text[end..];
            let line_end = rest.find('\n').map_or(text.len(), |i| end + i + 1);
            if text[end..line_end].trim().is_empty() {
                end = line_end;
            }
            let indent = &text[line_start..c.range.start];
            let indent = if indent.trim().is_empty() {
                indent
            } else {
                "    "
            };
            let rep = if k == 0 {
                let mut s = String::new();
                for (i, sp) in ls.spheres.iter().enumerate() {
                    let [x, y, z] = sp.center;
                    s.push_str(&format!(
                        "{indent}<collision name=\"{}_sphere_{i}\">\n{indent}  <origin xyz=\"{x} {y} {z}\" rpy=\"0 0 0\"/>\n{indent}  <geometry>\n{indent}    <sphere radius=\"{}\"/>\n{indent}  </geometry>\n{indent}</collision>\n",
                        xml_escape(&ls.link),
                        sp.radius
                    ));
                }
                s
            } else {
                String::new()
            };
            edits.push((start, end, rep));
        }
    }
    edits.sort_by_key(|e| e.0);
    let mut out = String::with_capacity(text.len() + 200 * edits.len());
    let mut at = 0;
    for (s, e, rep) in edits {
        if s < at {
            continue;
        }
        out.push_str(&text[at..s]);
        out.push_str(&rep);
        at = e;
    }
    out.push_str(&text[at..]);
    out
}

fn yaml_key(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// cuRobo's sphere file: `collision_spheres:` mapping each link to a list of
/// `{"center": [x, y, z], "radius": r}` in the link frame (metres).
pub fn curobo_yaml(robot: &str, spheres: &[LinkSpheres], padding: f64) -> String {
    let mut s = format!(
        "# cuRobo collision spheres of robot '{robot}', link frames, metres (padding {padding} m included), written by hdma\n"
    );
    s.push_str("collision_spheres:\n");
    for ls in spheres {
        s.push_str(&format!("  {}:\n", yaml_key(&ls.link)));
        for sp in &ls.spheres {
            let [x, y, z] = sp.center;
            s.push_str(&format!(
                "    - \"center\": [{x}, {y}, {z}]\n      \"radius\": {}\n",
                sp.radius
            ));
        }
    }
    s
}

fn pos_quat(p: &Pose) -> String {
    let [x, y, z] = p.xyz;
    let q = quaternion(p.rpy);
    format!(
        "pos=\"{x} {y} {z}\" quat=\"{} {} {} {}\"",
        q[0], q[1], q[2], q[3]
    )
}

/// A MuJoCo model: one body per link nested along the joints (hinge for revolute and
/// continuous, slide for prismatic, none for fixed; floating and planar joints are written as
/// fixed), each link's spheres as sphere geoms, the URDF's inertials as `<inertial>` (a tiny
/// one for moving bodies that have neither inertial nor spheres).
pub fn mjcf(urdf: &Urdf, spheres: &[LinkSpheres]) -> String {
    let mut s = format!(
        "<mujoco model=\"{}\">\n  <compiler angle=\"radian\" balanceinertia=\"true\" boundmass=\"1e-6\" boundinertia=\"1e-9\"/>\n  <worldbody>\n",
        xml_escape(&urdf.name)
    );
    let children = |l: &str| -> Vec<usize> {
        (0..urdf.joints.len())
            .filter(|&j| urdf.joints[j].parent == l)
            .collect()
    };
    let roots: Vec<&str> = urdf
        .links
        .iter()
        .filter(|l| !urdf.joints.iter().any(|j| j.child == l.name))
        .map(|l| l.name.as_str())
        .collect();
    // Depth-first, iterative: (link, joint that leads to it, depth).
    fn body(
        s: &mut String,
        urdf: &Urdf,
        spheres: &[LinkSpheres],
        link: &str,
        joint: Option<usize>,
        depth: usize,
        children: &dyn Fn(&str) -> Vec<usize>,
        seen: &mut Vec<String>,
    ) {
        if seen.iter().any(|x| x == link) || depth > 1000 {
            return;
        }
        seen.push(link.to_string());
        let ind = "  ".repeat(depth + 2);
        let place = joint
            .map(|j| format!(" {}", pos_quat(&urdf.joints[j].origin)))
            .unwrap_or_default();
        s.push_str(&format!(
            "{ind}<body name=\"{}\"{place}>\n",
            xml_escape(link)
        ));
        let mut moving = false;
        if let Some(j) = joint {
            let jt = &urdf.joints[j];
            let [ax, ay, az] = jt.axis;
            let kind = match jt.kind.as_str() {
                "revolute" | "continuous" => Some("hinge"),
                "prismatic" => Some("slide"),
                _ => None,
            };
            if let Some(k) = kind {
                moving = true;
                let range = match (jt.kind.as_str(), jt.limit) {
                    ("continuous", _) | (_, None) => String::new(),
                    (_, Some((lo, hi))) if lo < hi => format!(" range=\"{lo} {hi}\""),
                    _ => String::new(),
                };
                s.push_str(&format!(
                    "{ind}  <joint name=\"{}\" type=\"{k}\" axis=\"{ax} {ay} {az}\"{range}/>\n",
                    xml_escape(&jt.name)
                ));
            }
        }
        let l = urdf.links.iter().find(|l| l.name == link);
        let sp = spheres.iter().find(|x| x.link == link);
        match l.and_then(|l| l.inertial.as_ref()) {
            Some(i) if i.mass > 0.0 => {
                let [ixx, iyy, izz, ixy, ixz, iyz] = i.inertia;
                let full = if ixx > 0.0 && iyy > 0.0 && izz > 0.0 {
                    format!(" fullinertia=\"{ixx} {iyy} {izz} {ixy} {ixz} {iyz}\"")
                } else {
                    let d = 1e-6f64.max(i.mass * 1e-4);
                    format!(" diaginertia=\"{d} {d} {d}\"")
                };
                // fullinertia is in the body frame: rotate the tensor by the inertial's rpy.
                let r = super::geometry::rotation(i.origin.rpy);
                let m = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]];
                let mut b = [[0.0f64; 3]; 3];
                for (a, row) in b.iter_mut().enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        for k in 0..3 {
                            for l in 0..3 {
                                *v += r[a][k] * m[k][l] * r[c][l];
                            }
                        }
                    }
                }
                let full = if full.contains("fullinertia") {
                    format!(
                        " fullinertia=\"{} {} {} {} {} {}\"",
                        b[0][0], b[1][1], b[2][2], b[0][1], b[0][2], b[1][2]
                    )
                } else {
                    full
                };
                let [x, y, z] = i.origin.xyz;
                s.push_str(&format!(
                    "{ind}  <inertial pos=\"{x} {y} {z}\" mass=\"{}\"{full}/>\n",
                    i.mass
                ));
            }
            _ if moving && sp.is_none_or(|x| x.spheres.is_empty()) => {
                s.push_str(&format!(
                    "{ind}  <inertial pos=\"0 0 0\" mass=\"0.001\" diaginertia=\"1e-6 1e-6 1e-6\"/>\n"
                ));
            }
            _ => {}
        }
        if let Some(sp) = sp {
            for (k, b) in sp.spheres.iter().enumerate() {
                let [x, y, z] = b.center;
                s.push_str(&format!(
                    "{ind}  <geom name=\"{}_sphere_{k}\" type=\"sphere\" pos=\"{x} {y} {z}\" size=\"{}\"/>\n",
                    xml_escape(link),
                    b.radius
                ));
            }
        }
        for j in children(link) {
            let c = urdf.joints[j].child.clone();
            body(s, urdf, spheres, &c, Some(j), depth + 1, children, seen);
        }
        s.push_str(&format!("{ind}</body>\n"));
    }
    let mut seen = Vec::new();
    for r in roots {
        body(&mut s, urdf, spheres, r, None, 0, &children, &mut seen);
    }
    s.push_str("  </worldbody>\n</mujoco>\n");
    let _ = apply;
    s
}
