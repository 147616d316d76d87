//! The parts of a URDF that `hdma robot` reads (roxmltree, with the byte range of every
//! element so that the spherized URDF keeps everything else as written).
use std::ops::Range;

/// `<origin xyz rpy>`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Translation (metres).
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw (radians).
    pub rpy: [f64; 3],
}

/// A collision geometry.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// `<box size>`: edge lengths along x, y, z.
    Box([f64; 3]),
    /// `<cylinder>` along z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length along z.
        length: f64,
    },
    /// `<sphere radius>`.
    Sphere(f64),
    /// `<capsule>` along z: a cylinder between two hemispheres.
    Capsule {
        /// Radius of the cylinder and the hemispheres.
        radius: f64,
        /// Length of the cylinder (the hemispheres' centres are this far apart).
        length: f64,
    },
    /// `<mesh>`.
    Mesh {
        /// The `filename` attribute as written.
        filename: String,
        /// Scale along x, y, z (default 1).
        scale: [f64; 3],
    },
}

/// One `<collision>` element.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// Byte range of the element in the URDF text.
    pub range: Range<usize>,
    /// `<origin>` of the geometry in the link frame.
    pub origin: Pose,
    /// The geometry.
    pub geometry: Geometry,
}

/// `<inertial>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Inertial {
    /// `<origin>` of the centre of mass in the link frame.
    pub origin: Pose,
    /// `<mass value>` (0 when absent).
    pub mass: f64,
    /// ixx, iyy, izz, ixy, ixz, iyz.
    pub inertia: [f64; 6],
}

/// One `<link>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// The link's name.
    pub name: String,
    /// Its `<collision>` elements, in order.
    pub collisions: Vec<Collision>,
    /// Its `<inertial>`, if any.
    pub inertial: Option<Inertial>,
}

/// One `<joint>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// The joint's name (empty when absent).
    pub name: String,
    /// The `type` attribute (`fixed` when absent).
    pub kind: String,
    /// Name of the parent link.
    pub parent: String,
    /// Name of the child link.
    pub child: String,
    /// `<origin>` of the joint in the parent link's frame.
    pub origin: Pose,
    /// `<axis xyz>` (default x).
    pub axis: [f64; 3],
    /// `<limit lower upper>`, when either is given (a missing one is 0).
    pub limit: Option<(f64, f64)>,
}

/// A parsed URDF, with its text.
#[derive(Clone, Debug)]
pub struct Urdf {
    /// The `<robot name>` attribute (`robot` when absent).
    pub name: String,
    /// Every `<link>`, in order.
    pub links: Vec<Link>,
    /// Every `<joint>`, in order.
    pub joints: Vec<Joint>,
    /// Every `<visual>` mesh: the byte range of its `filename` value and the value.
    pub visual_meshes: Vec<(Range<usize>, String)>,
    /// The URDF text the byte ranges refer to.
    pub text: String,
}

fn nums<const N: usize>(s: &str, what: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{what} '{s}': expected {N} numbers"))?;
    if v.len() != N || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("{what} '{s}': expected {N} finite numbers"));
    }
    let mut a = [0.0; N];
    a.copy_from_slice(&v);
    Ok(a)
}

fn num(n: roxmltree::Node, attr: &str, what: &str) -> Result<f64, String> {
    let s = n
        .attribute(attr)
        .ok_or_else(|| format!("{what}: missing attribute '{attr}'"))?;
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{what}: {attr}='{s}' is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{what}: {attr}='{s}' is not finite"));
    }
    Ok(v)
}

fn pose(parent: roxmltree::Node) -> Result<Pose, String> {
    let mut p = Pose::default();
    if let Some(o) = parent.children().find(|c| c.has_tag_name("origin")) {
        if let Some(s) = o.attribute("xyz") {
            p.xyz = nums(s, "origin xyz")?;
        }
        if let Some(s) = o.attribute("rpy") {
            p.rpy = nums(s, "origin rpy")?;
        }
    }
    Ok(p)
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(tag))
}

fn geometry(col: roxmltree::Node) -> Result<Geometry, String> {
    let g = child(col, "geometry").ok_or("collision without <geometry>")?;
    let Some(e) = g.children().find(|c| c.is_element()) else {
        return Err("empty <geometry>".into());
    };
    match e.tag_name().name() {
        "box" => {
            let s = e.attribute("size").ok_or("box: missing attribute 'size'")?;
            Ok(Geometry::Box(nums(s, "box size")?))
        }
        "cylinder" => Ok(Geometry::Cylinder {
            radius: num(e, "radius", "cylinder")?,
            length: num(e, "length", "cylinder")?,
        }),
        "capsule" => Ok(Geometry::Capsule {
            radius: num(e, "radius", "capsule")?,
            length: num(e, "length", "capsule")?,
        }),
        "sphere" => Ok(Geometry::Sphere(num(e, "radius", "sphere")?)),
        "mesh" => {
            let filename = e
                .attribute("filename")
                .ok_or("mesh: missing attribute 'filename'")?
                .to_string();
            let scale = match e.attribute("scale") {
                Some(s) => {
                    let t: Vec<&str> = s.split_whitespace().collect();
                    if t.len() == 1 {
                        let v = nums::<1>(s, "mesh scale")?[0];
                        [v; 3]
                    } else {
                        nums(s, "mesh scale")?
                    }
                }
                None => [1.0; 3],
            };
            Ok(Geometry::Mesh { filename, scale })
        }
        other => Err(format!("unknown geometry <{other}>")),
    }
}

/// Parses `text`; errors are one line (with the line number for malformed XML, and the link
/// or joint name otherwise).
pub fn parse(text: String) -> Result<Urdf, String> {
    let doc = roxmltree::Document::parse(&text).map_err(|e| format!("malformed XML: {e}"))?;
    let root = doc.root_element();
    if !root.has_tag_name("robot") {
        return Err(format!(
            "not a URDF: the root element is <{}>, expected <robot>",
            root.tag_name().name()
        ));
    }
    let name = root.attribute("name").unwrap_or("robot").to_string();
    let mut links = Vec::new();
    let mut joints = Vec::new();
    let mut visual_meshes = Vec::new();
    for v in root.descendants().filter(|n| n.has_tag_name("visual")) {
        for m in v.descendants().filter(|n| n.has_tag_name("mesh")) {
            if let Some(a) = m.attributes().find(|a| a.name() == "filename") {
                visual_meshes.push((a.range_value(), a.value().to_string()));
            }
        }
    }
    for n in root.children().filter(|c| c.is_element()) {
        match n.tag_name().name() {
            "link" => {
                let lname = n
                    .attribute("name")
                    .ok_or_else(|| "a <link> without a name".to_string())?
                    .to_string();
                let at = |e: String| format!("link '{lname}': {e}");
                let mut collisions = Vec::new();
                for c in n.children().filter(|c| c.has_tag_name("collision")) {
                    collisions.push(Collision {
                        range: c.range(),
                        origin: pose(c).map_err(at)?,
                        geometry: geometry(c).map_err(at)?,
                    });
                }
                let inertial = match child(n, "inertial") {
                    None => None,
                    Some(i) => {
                        let mass = match child(i, "mass") {
                            Some(m) => num(m, "value", "inertial mass").map_err(at)?,
                            None => 0.0,
                        };
                        let mut inertia = [0.0; 6];
                        if let Some(t) = child(i, "inertia") {
                            for (k, a) in ["ixx", "iyy", "izz", "ixy", "ixz", "iyz"]
                                .iter()
                                .enumerate()
                            {
                                if t.attribute(*a).is_some() {
                                    inertia[k] = num(t, a, "inertia").map_err(at)?;
                                }
                            }
                        }
                        Some(Inertial {
                            origin: pose(i).map_err(at)?,
                            mass,
                            inertia,
                        })
                    }
                };
                if links.iter().any(|l: &Link| l.name == lname) {
                    return Err(format!("link '{lname}' is defined twice"));
                }
                links.push(Link {
                    name: lname,
                    collisions,
                    inertial,
                });
            }
            "joint" => {
                let jname = n.attribute("name").unwrap_or("").to_string();
                let at = |e: String| format!("joint '{jname}': {e}");
                let kind = n.attribute("type").unwrap_or("fixed").to_string();
                let link_of = |tag: &str| -> Result<String, String> {
                    child(n, tag)
                        .and_then(|p| p.attribute("link"))
                        .map(str::to_string)
                        .ok_or_else(|| at(format!("missing <{tag} link=...>")))
                };
                let axis = match child(n, "axis").and_then(|a| a.attribute("xyz")) {
                    Some(s) => nums(s, "axis xyz").map_err(at)?,
                    None => [1.0, 0.0, 0.0],
                };
                let limit = match child(n, "limit") {
                    Some(l) if l.attribute("lower").is_some() || l.attribute("upper").is_some() => {
                        let lo = if l.attribute("lower").is_some() {
                            num(l, "lower", "limit").map_err(at)?
                        } else {
                            0.0
                        };
                        let hi = if l.attribute("upper").is_some() {
                            num(l, "upper", "limit").map_err(at)?
                        } else {
                            0.0
                        };
                        Some((lo, hi))
                    }
                    _ => None,
                };
                joints.push(Joint {
                    parent: link_of("parent")?,
                    child: link_of("child")?,
                    origin: pose(n).map_err(at)?,
                    name: jname,
                    kind,
                    axis,
                    limit,
                });
            }
            _ => {}
        }
    }
    if links.is_empty() {
        return Err("the robot has no <link>".into());
    }
    for j in &joints {
        for l in [&j.parent, &j.child] {
            if !links.iter().any(|k| &k.name == l) {
                return Err(format!("joint '{}': unknown link '{l}'", j.name));
            }
        }
    }
    drop(doc);
    Ok(Urdf {
        name,
        links,
        joints,
        visual_meshes,
        text,
    })
}
