//! Device models from URDF: [`urdf`] parses a file with urdf-rs and checks it
//! into a [`DeviceDescription`] (links with inertia and geometry, joints with
//! axes and limits), the engine-neutral form the 3-D engine builds from.

pub mod mesh;
pub mod urdf;

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};
use std::path::PathBuf;

pub use mesh::{read_stl, TriangleMesh};
pub use urdf::{load_urdf, parse_urdf, UrdfError};

/// Mass properties of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Inertial {
    /// Mass, kg (0 for a massless link).
    pub mass: f64,
    /// Centre of mass (and inertia frame) in the link frame.
    pub frame: Isometry3<f64>,
    /// Inertia tensor about the centre of mass, in `frame`, kg m².
    pub inertia: Matrix3<f64>,
}

/// A geometric primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Box with half extents, m.
    Cuboid(Vector3<f64>),
    /// Sphere, radius m.
    Sphere(f64),
    /// Cylinder along the local z axis: radius, half length, m.
    Cylinder(f64, f64),
    /// Capsule along the local z axis: radius, half length of the segment, m.
    Capsule(f64, f64),
    /// Triangle mesh file (resolved path) and scale.
    Mesh(PathBuf, Vector3<f64>),
}

/// A named shape placed in its link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    /// Element name (URDF `name` attribute), if any.
    pub name: Option<String>,
    /// Pose in the link frame.
    pub pose: Isometry3<f64>,
    /// The shape.
    pub shape: Shape,
    /// RGBA colour for visuals (from the material), if given.
    pub rgba: Option<[f64; 4]>,
}

/// One rigid link.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// Link name.
    pub name: String,
    /// Mass properties.
    pub inertial: Inertial,
    /// Collision geometry.
    pub collisions: Vec<Geometry>,
    /// Visual geometry (kept for the viewer).
    pub visuals: Vec<Geometry>,
}

/// Joint type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid connection.
    Fixed,
    /// Translation along the axis.
    Prismatic,
    /// Rotation about the axis, with limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Six degrees of freedom.
    Floating,
}

/// One joint between two links.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Joint name.
    pub name: String,
    /// Joint type.
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Child frame in the parent frame at zero joint displacement.
    pub origin: Isometry3<f64>,
    /// Joint axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Position limits (m or rad) for prismatic and revolute joints.
    pub limits: Option<(f64, f64)>,
}

/// A checked URDF model.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceDescription {
    /// Robot name.
    pub name: String,
    /// The file it was read from.
    pub file: PathBuf,
    /// Links; `links[root]` has no parent.
    pub links: Vec<Link>,
    /// Joints.
    pub joints: Vec<Joint>,
    /// Index of the root link.
    pub root: usize,
}

impl DeviceDescription {
    /// Index of the link named `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The joint named `name`.
    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    /// The joint whose child is link `child`.
    pub fn parent_joint(&self, child: usize) -> Option<&Joint> {
        self.joints.iter().find(|j| j.child == child)
    }

    /// Joints whose parent is link `parent`.
    pub fn child_joints(&self, parent: usize) -> impl Iterator<Item = &Joint> {
        self.joints.iter().filter(move |j| j.parent == parent)
    }

    /// Pose of every link in the root frame at zero joint displacement.
    pub fn link_poses(&self) -> Vec<Isometry3<f64>> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        let mut stack = vec![self.root];
        while let Some(l) = stack.pop() {
            for j in self.child_joints(l) {
                poses[j.child] = poses[l] * j.origin;
                stack.push(j.child);
            }
        }
        poses
    }

    /// Joints a scene may drive as actuators (prismatic ones).
    pub fn drivable_joints(&self) -> impl Iterator<Item = &Joint> {
        self.joints
            .iter()
            .filter(|j| j.kind == JointKind::Prismatic)
    }

    /// Total mass of all links, kg.
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.inertial.mass).sum()
    }
}
