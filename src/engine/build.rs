//! Description → Rapier world.
//!
//! Links joined by fixed joints form one rigid body. A driven prismatic
//! joint's tip link is merged into its parent's body too: the tip's stroke
//! (µm) does not change the contact geometry, so its motion enters only as
//! the contact's surface velocity (see [`super::hooks`]); this keeps the tip's
//! own inertia (a few mg) out of the stiff contact problem. A floating joint
//! (or a root that is not `world`) makes a free dynamic body; a root named
//! `world` is fixed. Revolute, continuous and undriven prismatic joints make
//! their child a body of its own, joined to the parent by a Rapier joint
//! (with the URDF limits). The bodies' masses and inertias come from the URDF
//! `<inertial>` elements (colliders carry no density).

use super::EngineSetup;
use crate::model::{read_stl, DeviceDescription, Geometry, JointKind, Shape};
use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use rapier3d_f64::dynamics::{
    GenericJointBuilder, ImpulseJointSet, JointAxesMask, JointAxis, RigidBodyBuilder,
    RigidBodyHandle, RigidBodySet,
};
use rapier3d_f64::geometry::{ColliderBuilder, ColliderHandle, ColliderSet, SharedShape};
use rapier3d_f64::math::{Pose, Vector};
use rapier3d_f64::parry::mass_properties::MassProperties;
use rapier3d_f64::pipeline::ActiveHooks;
use thiserror::Error;

/// Why a description cannot be simulated.
#[derive(Debug, Error)]
pub enum BuildError {
    /// Something in the model or the scene's references to it.
    #[error("{file}: {problem}")]
    Model {
        /// The URDF file.
        file: String,
        /// What is wrong.
        problem: String,
    },
}

/// A collider whose surface moves with an actuator.
#[derive(Clone, Debug)]
pub struct DrivenCollider {
    /// The collider.
    pub collider: ColliderHandle,
    /// Index into [`EngineSetup::actuators`].
    pub actuator: usize,
    /// Body carrying the collider.
    pub body: RigidBodyHandle,
    /// Actuator axis in that body's frame (unit).
    pub axis: Vector3<f64>,
    /// Collider name (URDF collision name or link name).
    pub name: String,
}

/// The built world.
#[derive(Clone)]
pub struct World {
    /// Rigid bodies.
    pub bodies: RigidBodySet,
    /// Colliders.
    pub colliders: ColliderSet,
    /// Articulations (revolute, continuous, undriven prismatic joints).
    pub joints: ImpulseJointSet,
    /// The moving (dynamic) body whose motion is the device's output.
    pub moving: RigidBodyHandle,
    /// Driven tip colliders.
    pub driven: Vec<DrivenCollider>,
    /// Centre of mass of the moving body as placed, world frame, m.
    pub initial_com: Vector,
    /// Every body, in creation order (the order of [`LinkPlacement::body`]).
    pub body_handles: Vec<RigidBodyHandle>,
    /// Where each link (indexed like the description's links) sits.
    pub links: Vec<LinkPlacement>,
}

/// A link's place in the built world: its body and its frame in that body.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkPlacement {
    /// Index into [`World::body_handles`].
    pub body: usize,
    /// Link frame in the body frame.
    pub in_body: Isometry3<f64>,
    /// Whether the body is fixed (the link never moves).
    pub fixed: bool,
    /// The actuator driving the link (a tip), if any: its spheres are worn
    /// by that actuator's `radius_scale`.
    pub actuator: Option<usize>,
}

/// Pose of a geometry element in its link frame as built: the URDF pose,
/// except groove flanks (`groove_left`, `groove_right` boxes), which are
/// rebuilt at the scene's contact angle when it has one. Collisions and
/// visuals go through here, so the viewer shows the flanks the solver uses.
pub fn geometry_pose(setup: &EngineSetup, name: &str, g: &Geometry) -> Isometry3<f64> {
    let side = match name {
        "groove_left" => -1.0,
        "groove_right" => 1.0,
        _ => return g.pose,
    };
    match (setup.world.contact_angle, &g.shape) {
        (Some(gamma), Shape::Cuboid(h)) => flank_pose(gamma, side, h.x, h.z),
        _ => g.pose,
    }
}

fn to_pose(iso: &Isometry3<f64>) -> Pose {
    Pose::from(*iso)
}

fn vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// A collider to create: body index, name, shape, pose in the body frame,
/// and the actuator driving it (if any).
struct Piece {
    body: usize,
    name: String,
    shape: SharedShape,
    local: Isometry3<f64>,
    actuator: Option<usize>,
}

/// Which body each link belongs to and which actuator drives it, and the
/// articulations between bodies.
struct Plan {
    bodies: Vec<BodyPlan>,
    body_of: Vec<usize>,
    actuator_of: Vec<Option<usize>>,
    joints: Vec<JointPlan>,
}

/// A revolute, continuous or (undriven) prismatic joint between two bodies.
struct JointPlan {
    parent: usize,
    child: usize,
    kind: JointKind,
    /// Joint frame in the parent body's frame, x axis along the joint axis.
    frame_parent: Isometry3<f64>,
    /// Joint frame in the child body's frame.
    frame_child: Isometry3<f64>,
    limits: Option<(f64, f64)>,
}

/// A rotation taking the x axis to `axis` (Rapier's joints act along local x).
fn x_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

struct BodyPlan {
    fixed: bool,
    /// Pose of the body frame in the world at rest.
    pose: Isometry3<f64>,
    links: Vec<usize>,
}

/// Assign links to bodies and check the joints the engine supports.
fn plan_bodies(d: &DeviceDescription, setup: &EngineSetup) -> Result<Plan, BuildError> {
    let err = |problem: String| BuildError::Model {
        file: d.file.display().to_string(),
        problem,
    };
    for a in &setup.actuators {
        match d.joint(&a.joint) {
            None => {
                return Err(err(format!(
                    "actuator joint '{}' does not exist (see piezostep inspect)",
                    a.joint
                )))
            }
            Some(j) if j.kind != JointKind::Prismatic => {
                return Err(err(format!(
                    "actuator joint '{}' is {:?}, not prismatic",
                    a.joint, j.kind
                )))
            }
            _ => {}
        }
    }
    let poses = d.link_poses();
    let mut plans = vec![BodyPlan {
        fixed: d.links[d.root].name == "world",
        pose: Isometry3::identity(),
        links: vec![d.root],
    }];
    let mut body_of = vec![0usize; d.links.len()];
    let mut actuator_of: Vec<Option<usize>> = vec![None; d.links.len()];
    let mut joints = Vec::new();
    let mut stack = vec![d.root];
    while let Some(l) = stack.pop() {
        for j in d.child_joints(l) {
            let driven = setup.actuators.iter().position(|a| a.joint == j.name);
            let body = match (j.kind, driven) {
                (JointKind::Fixed, _) => body_of[l],
                (JointKind::Prismatic, Some(a)) => {
                    actuator_of[j.child] = Some(a);
                    body_of[l]
                }
                (JointKind::Floating, _) => {
                    plans.push(BodyPlan {
                        fixed: false,
                        pose: poses[j.child],
                        links: vec![],
                    });
                    plans.len() - 1
                }
                (kind, _) => {
                    // Articulated: its own body, joined to the parent's.
                    plans.push(BodyPlan {
                        fixed: false,
                        pose: poses[j.child],
                        links: vec![],
                    });
                    let child = plans.len() - 1;
                    let parent = body_of[l];
                    let align =
                        Isometry3::from_parts(Vector3::zeros().into(), x_to(&j.axis.into_inner()));
                    joints.push(JointPlan {
                        parent,
                        child,
                        kind,
                        frame_parent: plans[parent].pose.inverse() * poses[l] * j.origin * align,
                        frame_child: align,
                        limits: if kind == JointKind::Continuous {
                            None
                        } else {
                            j.limits
                        },
                    });
                    child
                }
            };
            if actuator_of[l].is_some() && actuator_of[j.child].is_none() {
                actuator_of[j.child] = actuator_of[l];
            }
            body_of[j.child] = body;
            plans[body].links.push(j.child);
            stack.push(j.child);
        }
    }
    Ok(Plan {
        bodies: plans,
        body_of,
        actuator_of,
        joints,
    })
}

/// Mass properties of a body from its links' inertials, in the body frame.
fn body_mass(d: &DeviceDescription, plan: &BodyPlan, poses: &[Isometry3<f64>]) -> MassProperties {
    let mut total = MassProperties::default();
    for &l in &plan.links {
        let inertial = &d.links[l].inertial;
        if inertial.mass <= 0.0 {
            continue;
        }
        let frame = plan.pose.inverse() * poses[l] * inertial.frame;
        let r = frame.rotation.to_rotation_matrix();
        let inertia: Matrix3<f64> = r.matrix() * inertial.inertia * r.matrix().transpose();
        let m = rapier3d_f64::math::Matrix::from_cols_array(&[
            inertia[(0, 0)],
            inertia[(1, 0)],
            inertia[(2, 0)],
            inertia[(0, 1)],
            inertia[(1, 1)],
            inertia[(2, 1)],
            inertia[(0, 2)],
            inertia[(1, 2)],
            inertia[(2, 2)],
        ]);
        total += MassProperties::with_inertia_matrix(
            vector(&frame.translation.vector),
            inertial.mass,
            m,
        );
    }
    total
}

/// Pose of a groove flank (outward normal at `gamma` from horizontal, the
/// apex line along y through the link origin) for a flank box of half width
/// `hw` and half thickness `ht`; `side` is −1 (left) or +1 (right).
pub fn flank_pose(gamma: f64, side: f64, hw: f64, ht: f64) -> Isometry3<f64> {
    let up = Vector3::new(side * gamma.sin(), 0.0, gamma.cos());
    let normal = Vector3::new(side * gamma.cos(), 0.0, -gamma.sin());
    let centre = up * hw - normal * ht;
    let beta = -side * (std::f64::consts::FRAC_PI_2 - gamma);
    Isometry3::from_parts(
        centre.into(),
        UnitQuaternion::from_euler_angles(0.0, beta, 0.0),
    )
}

fn shape_of(
    shape: &Shape,
    radius_scale: f64,
    fixed: bool,
    file: &str,
) -> Result<(SharedShape, Isometry3<f64>), BuildError> {
    let z_to_y = Isometry3::from_parts(
        Vector3::zeros().into(),
        UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
    );
    Ok(match shape {
        Shape::Cuboid(h) => (SharedShape::cuboid(h.x, h.y, h.z), Isometry3::identity()),
        Shape::Sphere(r) => (SharedShape::ball(r * radius_scale), Isometry3::identity()),
        // URDF cylinders run along z, Rapier's along y.
        Shape::Cylinder(r, hl) => (SharedShape::cylinder(*hl, *r), z_to_y),
        Shape::Capsule(r, hl) => (SharedShape::capsule_z(*hl, *r), Isometry3::identity()),
        Shape::Mesh(path, scale) => (mesh_shape(path, scale, fixed, file)?, Isometry3::identity()),
    })
}

/// An STL mesh (stl_io): a triangle mesh on a fixed body, its convex hull on
/// a moving one (Rapier's dynamic bodies need convex pieces).
fn mesh_shape(
    path: &std::path::Path,
    scale: &Vector3<f64>,
    fixed: bool,
    file: &str,
) -> Result<SharedShape, BuildError> {
    let err = |problem: String| BuildError::Model {
        file: file.to_string(),
        problem,
    };
    let mesh = read_stl(path, scale).map_err(err)?;
    let vertices: Vec<Vector> = mesh
        .vertices
        .iter()
        .map(|v| Vector::new(v[0], v[1], v[2]))
        .collect();
    let shape = if fixed {
        SharedShape::trimesh(vertices, mesh.triangles).ok()
    } else {
        SharedShape::convex_hull(&vertices)
    };
    shape.ok_or_else(|| {
        err(format!(
            "mesh {}: degenerate (no volume or no triangles)",
            path.display()
        ))
    })
}

/// Apply `setup.sphere_height` (wear): move each tip sphere along its
/// frame's z by its height error. The list must name every tip sphere, and
/// an error must stay below the sphere's radius.
fn raise_spheres(setup: &EngineSetup, pieces: &mut [Piece], file: &str) -> Result<(), BuildError> {
    let Some(heights) = &setup.world.sphere_height else {
        return Ok(());
    };
    let mut spheres: Vec<usize> = (0..pieces.len())
        .filter(|&i| pieces[i].actuator.is_some() && pieces[i].shape.as_ball().is_some())
        .collect();
    // Stable: each tip keeps its URDF collision order.
    spheres.sort_by_key(|&i| pieces[i].actuator);
    let problem = |problem: String| BuildError::Model {
        file: file.to_string(),
        problem,
    };
    if heights.len() != spheres.len() {
        return Err(problem(format!(
            "imperfections.sphere_height has {} entries; the model has {} tip spheres (one height error each, m, grouped by actuator)",
            heights.len(),
            spheres.len()
        )));
    }
    for (k, (&i, &h)) in spheres.iter().zip(heights).enumerate() {
        let piece = &mut pieces[i];
        let radius = piece.shape.as_ball().map_or(0.0, |b| b.radius);
        if !(h.is_finite() && h.abs() < radius) {
            return Err(problem(format!(
                "imperfections.sphere_height[{k}] = {h} m on {}: allowed is a height error smaller than the sphere's radius {radius} m",
                piece.name
            )));
        }
        let up = piece.local.rotation * Vector3::z();
        piece.local =
            Isometry3::from_parts((up * h).into(), UnitQuaternion::identity()) * piece.local;
    }
    Ok(())
}

/// Build the Rapier bodies and colliders of `setup`.
pub fn build_world(setup: &EngineSetup) -> Result<World, BuildError> {
    let d = &setup.description;
    let file = d.file.display().to_string();
    let Plan {
        bodies: mut plans,
        body_of,
        actuator_of,
        joints: joint_plans,
    } = plan_bodies(d, setup)?;
    let poses = d.link_poses();
    let moving_plan = plans
        .iter()
        .position(|p| !p.fixed)
        .ok_or_else(|| BuildError::Model {
            file: file.clone(),
            problem: "no free body: nothing can move".into(),
        })?;
    // Geometry of each collider in its body frame.
    let mut pieces: Vec<Piece> = Vec::new();
    for (b, plan) in plans.iter().enumerate() {
        for &l in &plan.links {
            let link = &d.links[l];
            for g in &link.collisions {
                let scale = actuator_of[l].map_or(1.0, |a| setup.actuators[a].radius_scale);
                let (shape, fix) = shape_of(&g.shape, scale, plan.fixed, &file)?;
                let name = g.name.clone().unwrap_or_else(|| link.name.clone());
                let local = plan.pose.inverse() * poses[l] * geometry_pose(setup, &name, g);
                pieces.push(Piece {
                    body: b,
                    name,
                    shape,
                    local: local * fix,
                    actuator: actuator_of[l],
                });
            }
        }
    }
    // Mass properties in each body's frame, before the free body is placed.
    let masses: Vec<MassProperties> = plans.iter().map(|p| body_mass(d, p, &poses)).collect();
    for (p, m) in plans.iter().zip(&masses) {
        if !p.fixed && (m.mass().is_nan() || m.mass() <= 0.0) {
            let names: Vec<&str> = p.links.iter().map(|&l| d.links[l].name.as_str()).collect();
            return Err(BuildError::Model {
                file: file.clone(),
                problem: format!("moving body of links {names:?} has mass {} kg: a free body needs <inertial> mass > 0", m.mass()),
            });
        }
    }
    let axes: Vec<Vector3<f64>> = setup
        .actuators
        .iter()
        .map(|a| {
            let joint = d.joint(&a.joint).expect("checked in plan_bodies");
            let plan = &plans[body_of[joint.child]];
            (plan.pose.inverse() * poses[joint.child]).rotation * joint.axis.into_inner()
        })
        .collect();
    // Link frames in their body frames, taken before the free body is placed
    // (placing moves the body, not the links within it).
    let links: Vec<LinkPlacement> = (0..d.links.len())
        .map(|l| {
            let plan = &plans[body_of[l]];
            LinkPlacement {
                body: body_of[l],
                in_body: plan.pose.inverse() * poses[l],
                fixed: plan.fixed,
                actuator: actuator_of[l],
            }
        })
        .collect();
    raise_spheres(setup, &mut pieces, &file)?;
    place_moving_body(setup, &mut plans, moving_plan, &pieces);
    let mut bodies = RigidBodySet::new();
    let mut colliders = ColliderSet::new();
    let handles: Vec<RigidBodyHandle> = plans
        .iter()
        .zip(&masses)
        .map(|(p, mass)| {
            let builder = if p.fixed {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic().can_sleep(false)
            };
            let mut mass = *mass;
            if !p.fixed {
                let [x, y] = setup.world.com_offset;
                mass.local_com += Vector::new(x, y, 0.0);
            }
            if let (false, Some((m, offset))) = (p.fixed, setup.world.payload) {
                let com = mass.local_com + Vector::new(offset[0], offset[1], offset[2]);
                mass += MassProperties::new(com, m, Vector::ZERO);
            }
            bodies.insert(
                builder
                    .pose(to_pose(&p.pose))
                    .additional_mass_properties(mass),
            )
        })
        .collect();
    let mut driven = Vec::new();
    for Piece {
        body: b,
        name,
        shape,
        local,
        actuator,
    } in pieces
    {
        let builder = ColliderBuilder::new(shape)
            .position(to_pose(&local))
            .density(0.0)
            .friction(setup.world.mu_k)
            .restitution(0.0)
            .active_hooks(hooks_of(setup));
        let handle = colliders.insert_with_parent(builder, handles[b], &mut bodies);
        if let Some(a) = actuator {
            driven.push(DrivenCollider {
                collider: handle,
                actuator: a,
                body: handles[b],
                axis: axes[a],
                name,
            });
        }
    }
    if setup.track {
        add_track(&mut bodies, &mut colliders, setup);
    }
    let mut joints = ImpulseJointSet::new();
    for j in &joint_plans {
        let (locked, free) = match j.kind {
            JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX),
            _ => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX),
        };
        let mut builder = GenericJointBuilder::new(locked)
            .local_frame1(to_pose(&j.frame_parent))
            .local_frame2(to_pose(&j.frame_child))
            .contacts_enabled(false);
        if let Some((lo, hi)) = j.limits {
            builder = builder.limits(free, [lo, hi]);
        }
        joints.insert(handles[j.parent], handles[j.child], builder.build(), true);
    }
    let placed = to_pose(&plans[moving_plan].pose);
    Ok(World {
        body_handles: handles.clone(),
        links,
        bodies,
        colliders,
        joints,
        moving: handles[moving_plan],
        driven,
        initial_com: placed * masses[moving_plan].local_com,
    })
}

/// The hooks every collider runs: the tip kinematics and friction, and
/// the reach filter unless turned off (see [`super::hooks`]).
fn hooks_of(setup: &EngineSetup) -> ActiveHooks {
    if setup.world.solver.filter_pairs {
        ActiveHooks::MODIFY_SOLVER_CONTACTS | ActiveHooks::FILTER_CONTACT_PAIRS
    } else {
        ActiveHooks::MODIFY_SOLVER_CONTACTS
    }
}

/// The track: a fixed slab whose top face is the plane z = 0.
fn add_track(bodies: &mut RigidBodySet, colliders: &mut ColliderSet, setup: &EngineSetup) {
    let track = bodies.insert(RigidBodyBuilder::fixed());
    let slab = ColliderBuilder::cuboid(0.25, 0.25, 0.005)
        .translation(Vector::new(0.0, 0.0, -0.005))
        .friction(setup.world.mu_k)
        .restitution(0.0)
        .active_hooks(hooks_of(setup));
    colliders.insert_with_parent(slab, track, bodies);
}

/// Lowest point (world z) of a shape at `pose` in body frame `body`.
fn lowest_z(shape: &SharedShape, local: &Isometry3<f64>, body: &Isometry3<f64>) -> f64 {
    let pose = to_pose(&(body * local));
    shape.compute_aabb(&pose).mins.z
}

/// Put the free body where its geometry just touches what carries it: on a
/// track at z = 0 (free-standing device), or, for a groove rebuilt at
/// another contact angle, at the height where its flanks touch the spheres.
fn place_moving_body(setup: &EngineSetup, plans: &mut [BodyPlan], moving: usize, pieces: &[Piece]) {
    if setup.track {
        let low = pieces
            .iter()
            .filter(|p| p.body == moving)
            .map(|p| lowest_z(&p.shape, &p.local, &plans[moving].pose))
            .fold(f64::INFINITY, f64::min);
        plans[moving].pose.translation.vector.z -= low;
        return;
    }
    let Some(gamma) = setup.world.contact_angle else {
        return;
    };
    // Each driven sphere needs the apex at z = z_c − (d cos γ − r)/sin γ to
    // touch its flank; the highest of these keeps every sphere out of the
    // flanks (worn, smaller spheres then settle into contact).
    let x0 = plans[moving].pose.translation.vector.x;
    let heights = pieces.iter().filter_map(|p| {
        let ball = p.shape.as_ball()?;
        p.actuator?;
        let c = plans[p.body].pose * p.local.translation.vector;
        let d = (c.x - x0).abs();
        Some(c.z - (d * gamma.cos() - ball.radius) / gamma.sin())
    });
    if let Some(z) = heights.reduce(f64::max) {
        plans[moving].pose.translation.vector.z = z;
    }
}
