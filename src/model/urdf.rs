//! URDF → [`DeviceDescription`] over urdf-rs, with the consistency checks a
//! physics model needs. Every error names the file, the element and what is
//! wrong.

use super::{DeviceDescription, Geometry, Inertial, Joint, JointKind, Link, Shape};
use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a URDF file cannot be used.
#[derive(Debug, Error)]
pub enum UrdfError {
    /// The file could not be read.
    #[error("{path}: cannot read the URDF: {message}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        message: String,
    },
    /// Not a well-formed URDF document.
    #[error("{path}: not a valid URDF document: {message}")]
    Syntax {
        /// File.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// An element is inconsistent.
    #[error("{path}: {element}: {problem}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// The element, e.g. `link 'leg_1'` or `joint 'tip_1_deflection'`.
        element: String,
        /// What is wrong and what is allowed.
        problem: String,
    },
}

/// Read and check the URDF file at `path`.
pub fn load_urdf(path: &Path) -> Result<DeviceDescription, UrdfError> {
    let text = std::fs::read_to_string(path).map_err(|e| UrdfError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    parse_urdf(&text, path)
}

/// Parse and check URDF text; `path` names the file in messages and anchors
/// relative mesh paths.
pub fn parse_urdf(text: &str, path: &Path) -> Result<DeviceDescription, UrdfError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| {
        let parser = e.to_string().replace('\n', " ");
        UrdfError::Syntax {
            path: path.to_path_buf(),
            message: match locate_syntax_error(text) {
                Some(at) => format!("{at} ({parser})"),
                None => parser,
            },
        }
    })?;
    Checker { path }.description(&robot)
}

/// Attributes that URDF defines as numbers (one or several, space-separated).
const NUMERIC_ATTRIBUTES: [&str; 16] = [
    "value", "ixx", "ixy", "ixz", "iyy", "iyz", "izz", "xyz", "rpy", "radius", "length", "size",
    "lower", "upper", "effort", "velocity",
];

/// Where urdf-rs's error is, for a message that names the line and the
/// element: urdf-rs says only "invalid float literal" or "unexpected end".
/// A second, diagnostic pass with quick-xml (urdf-rs's own XML reader)
/// finds the first malformed XML or the first numeric attribute that is
/// not a number, with the link or joint it is in. None if it finds neither.
fn locate_syntax_error(text: &str) -> Option<String> {
    use quick_xml::events::Event;
    let line_of = |offset: u64| {
        text[..(offset as usize).min(text.len())]
            .matches('\n')
            .count()
            + 1
    };
    let mut reader = quick_xml::Reader::from_str(text);
    let mut owner = String::from("the robot");
    loop {
        let start = reader.buffer_position();
        let element = match reader.read_event() {
            Err(e) => {
                return Some(format!(
                    "line {}: malformed XML: {e}",
                    line_of(reader.error_position())
                ))
            }
            Ok(Event::Eof) => return None,
            Ok(Event::Start(e)) | Ok(Event::Empty(e)) => e.into_owned(),
            Ok(_) => continue,
        };
        let tag = String::from_utf8_lossy(element.name().as_ref()).to_string();
        for attr in element.attributes() {
            let Ok(attr) = attr else {
                return Some(format!(
                    "line {}: <{tag}> in {owner}: malformed attribute",
                    line_of(start)
                ));
            };
            let key = String::from_utf8_lossy(attr.key.as_ref()).to_string();
            let value = attr
                .unescape_value()
                .map(|v| v.to_string())
                .unwrap_or_default();
            if key == "name" && (tag == "link" || tag == "joint") {
                owner = format!("{tag} '{value}'");
            }
            let numeric = NUMERIC_ATTRIBUTES.contains(&key.as_str())
                && !(tag == "material" || tag == "color" || tag == "texture");
            let not_numbers = value.trim().is_empty()
                || value.split_whitespace().any(|v| v.parse::<f64>().is_err());
            if numeric && not_numbers {
                return Some(format!(
                    "line {}: <{tag} {key}=\"{value}\"> in {owner}: {key} must be a number",
                    line_of(start)
                ));
            }
        }
    }
}

struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    fn err(&self, element: String, problem: impl Into<String>) -> UrdfError {
        UrdfError::Invalid {
            path: self.path.to_path_buf(),
            element,
            problem: problem.into(),
        }
    }

    fn description(&self, robot: &urdf_rs::Robot) -> Result<DeviceDescription, UrdfError> {
        if robot.links.is_empty() {
            return Err(self.err("robot".into(), "has no <link>"));
        }
        let materials: HashMap<String, [f64; 4]> = robot
            .materials
            .iter()
            .filter_map(|m| m.color.as_ref().map(|c| (m.name.clone(), c.rgba.0)))
            .collect();
        let mut index = HashMap::new();
        let mut links = Vec::new();
        for l in &robot.links {
            if index.insert(l.name.clone(), links.len()).is_some() {
                return Err(self.err(
                    format!("link '{}'", l.name),
                    "is defined twice; link names must be unique",
                ));
            }
            links.push(self.link(l, &materials)?);
        }
        let mut joints: Vec<Joint> = Vec::new();
        let mut parent_of: HashMap<usize, String> = HashMap::new();
        for j in &robot.joints {
            if joints.iter().any(|k| k.name == j.name) {
                return Err(self.err(
                    format!("joint '{}'", j.name),
                    "is defined twice; joint names must be unique",
                ));
            }
            let joint = self.joint(j, &index)?;
            if let Some(other) = parent_of.insert(joint.child, j.name.clone()) {
                return Err(self.err(
                    format!("link '{}'", j.child.link),
                    format!("is the child of joints '{other}' and '{}'; a URDF is a tree, each link has one parent", j.name),
                ));
            }
            joints.push(joint);
        }
        let roots: Vec<usize> = (0..links.len())
            .filter(|i| !parent_of.contains_key(i))
            .collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => {
                return Err(self.err(
                    "joints".into(),
                    "form a loop: every link has a parent, so there is no root",
                ))
            }
            many => {
                let names: Vec<&str> = many.iter().map(|&i| links[i].name.as_str()).collect();
                return Err(self.err(
                    "links".into(),
                    format!("{names:?} have no parent: a URDF has exactly one root link"),
                ));
            }
        };
        let desc = DeviceDescription {
            name: robot.name.clone(),
            file: self.path.to_path_buf(),
            links,
            joints,
            root,
        };
        self.check_reachable(&desc)?;
        Ok(desc)
    }

    /// With one parent per link and one root, a link not reachable from the
    /// root sits on a loop.
    fn check_reachable(&self, d: &DeviceDescription) -> Result<(), UrdfError> {
        let mut seen = vec![false; d.links.len()];
        let mut stack = vec![d.root];
        while let Some(l) = stack.pop() {
            seen[l] = true;
            stack.extend(d.child_joints(l).map(|j| j.child).filter(|&c| !seen[c]));
        }
        match seen.iter().position(|s| !s) {
            Some(i) => Err(self.err(
                format!("link '{}'", d.links[i].name),
                "is on a loop of joints, not connected to the root",
            )),
            None => Ok(()),
        }
    }

    fn link(
        &self,
        l: &urdf_rs::Link,
        materials: &HashMap<String, [f64; 4]>,
    ) -> Result<Link, UrdfError> {
        let element = format!("link '{}'", l.name);
        let inertial = self.inertial(&l.inertial, &element)?;
        let collisions = l
            .collision
            .iter()
            .map(|c| self.geometry(&c.name, &c.origin, &c.geometry, None, &element))
            .collect::<Result<_, _>>()?;
        let visuals = l
            .visual
            .iter()
            .map(|v| {
                let rgba = v.material.as_ref().and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| c.rgba.0)
                        .or_else(|| materials.get(&m.name).copied())
                });
                self.geometry(&v.name, &v.origin, &v.geometry, rgba, &element)
            })
            .collect::<Result<_, _>>()?;
        Ok(Link {
            name: l.name.clone(),
            inertial,
            collisions,
            visuals,
        })
    }

    fn inertial(&self, i: &urdf_rs::Inertial, element: &str) -> Result<Inertial, UrdfError> {
        let m = i.mass.value;
        if !(m.is_finite() && m >= 0.0) {
            return Err(self.err(
                format!("{element} <mass>"),
                format!("value = {m} is not allowed: a finite mass ≥ 0 kg"),
            ));
        }
        let t = &i.inertia;
        let inertia = Matrix3::new(
            t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
        );
        if m > 0.0 {
            let eig = inertia.symmetric_eigenvalues();
            let (a, b, c) = (eig[0], eig[1], eig[2]);
            let scale = a.abs().max(b.abs()).max(c.abs());
            if !inertia.iter().all(|x| x.is_finite()) || a.min(b).min(c) <= 0.0 {
                return Err(self.err(
                    format!("{element} <inertia>"),
                    format!("is not symmetric positive definite (principal moments {a:e}, {b:e}, {c:e} kg m²)"),
                ));
            }
            // A physical body's principal moments obey the triangle inequality.
            let tol = 1e-9 * scale;
            if a + b < c - tol || a + c < b - tol || b + c < a - tol {
                return Err(self.err(
                    format!("{element} <inertia>"),
                    format!("principal moments {a:e}, {b:e}, {c:e} kg m² violate the triangle inequality: no mass distribution has them"),
                ));
            }
        }
        Ok(Inertial {
            mass: m,
            frame: self.pose(&i.origin, &format!("{element} <inertial>"))?,
            inertia,
        })
    }

    fn pose(&self, p: &urdf_rs::Pose, element: &str) -> Result<Isometry3<f64>, UrdfError> {
        let (x, r) = (p.xyz.0, p.rpy.0);
        if !x.iter().chain(r.iter()).all(|v| v.is_finite()) {
            return Err(self.err(
                format!("{element} <origin>"),
                "xyz and rpy must be finite numbers",
            ));
        }
        Ok(Isometry3::from_parts(
            Translation3::new(x[0], x[1], x[2]),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
        ))
    }

    fn geometry(
        &self,
        name: &Option<String>,
        origin: &urdf_rs::Pose,
        g: &urdf_rs::Geometry,
        rgba: Option<[f64; 4]>,
        element: &str,
    ) -> Result<Geometry, UrdfError> {
        let what = format!("{element} geometry '{}'", name.clone().unwrap_or_default());
        let positive = |v: f64, field: &str| -> Result<f64, UrdfError> {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(self.err(
                    what.clone(),
                    format!("{field} = {v} is not allowed: a finite length > 0 m"),
                ))
            }
        };
        let shape = match g {
            urdf_rs::Geometry::Box { size } => Shape::Cuboid(Vector3::new(
                positive(size.0[0], "size x")? / 2.0,
                positive(size.0[1], "size y")? / 2.0,
                positive(size.0[2], "size z")? / 2.0,
            )),
            urdf_rs::Geometry::Sphere { radius } => Shape::Sphere(positive(*radius, "radius")?),
            urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder(
                positive(*radius, "radius")?,
                positive(*length, "length")? / 2.0,
            ),
            urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule(
                positive(*radius, "radius")?,
                positive(*length, "length")? / 2.0,
            ),
            urdf_rs::Geometry::Mesh { filename, scale } => {
                let file = filename.trim_start_matches("file://");
                let resolved = self.path.parent().unwrap_or(Path::new(".")).join(file);
                if !resolved.is_file() {
                    return Err(self.err(
                        what,
                        format!(
                            "mesh '{filename}' not found (looked for {})",
                            resolved.display()
                        ),
                    ));
                }
                let s = scale.map_or([1.0; 3], |s| s.0);
                Shape::Mesh(resolved, Vector3::new(s[0], s[1], s[2]))
            }
        };
        Ok(Geometry {
            name: name.clone(),
            pose: self.pose(origin, &what)?,
            shape,
            rgba,
        })
    }

    fn joint(
        &self,
        j: &urdf_rs::Joint,
        index: &HashMap<String, usize>,
    ) -> Result<Joint, UrdfError> {
        let element = format!("joint '{}'", j.name);
        let find = |role: &str, name: &str| {
            index.get(name).copied().ok_or_else(|| {
                self.err(
                    element.clone(),
                    format!("{role} link '{name}' does not exist"),
                )
            })
        };
        let parent = find("parent", &j.parent.link)?;
        let child = find("child", &j.child.link)?;
        if parent == child {
            return Err(self.err(element, "connects a link to itself"));
        }
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Floating => JointKind::Floating,
            ref other => {
                return Err(self.err(
                    element,
                    format!("type {other:?} is not supported: use fixed, prismatic, revolute, continuous or floating"),
                ))
            }
        };
        let a = Vector3::from(j.axis.xyz.0);
        let axis = Unit::try_new(a, 1e-12)
            .filter(|_| a.iter().all(|v| v.is_finite()))
            .ok_or_else(|| {
                self.err(
                    format!("{element} <axis>"),
                    format!("xyz = {a:?} must be a non-zero, finite vector"),
                )
            })?;
        let limits = match kind {
            JointKind::Prismatic | JointKind::Revolute => {
                let (lo, hi) = (j.limit.lower, j.limit.upper);
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(self.err(
                        format!("{element} <limit>"),
                        format!("lower = {lo}, upper = {hi}: need finite lower ≤ upper"),
                    ));
                }
                Some((lo, hi))
            }
            _ => None,
        };
        Ok(Joint {
            name: j.name.clone(),
            kind,
            parent,
            child,
            origin: self.pose(&j.origin, &element)?,
            axis,
            limits,
        })
    }
}
