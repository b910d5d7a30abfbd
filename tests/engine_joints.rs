//! Articulated joints in the engine: a URDF compound pendulum swings with
//! the period of rigid-body mechanics, and revolute limits hold.

use piezostep::engine::{run_engine, EngineSetup, SolverSettings, WorldSettings};
use piezostep::model::parse_urdf;
use piezostep::rom::GRAVITY;
use std::path::Path;

const L: f64 = 0.2; // pivot to centre of mass, m
const M: f64 = 0.5; // kg
const THETA0: f64 = 0.1; // initial angle, rad

fn pendulum(joint: &str, limits: &str) -> EngineSetup {
    // A 2 cm cube bob (I_xx = m a²/6) hanging L below a pivot about x,
    // released at THETA0 (the joint origin is rotated by it).
    let i = M * 0.02f64.powi(2) / 6.0;
    let urdf = format!(
        r#"<robot name="pendulum">
  <link name="world"/>
  <link name="bob"><inertial><origin xyz="0 0 -{L}"/><mass value="{M}"/>
    <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial></link>
  <joint name="pivot" type="{joint}"><parent link="world"/><child link="bob"/>
    <origin xyz="0 0 1" rpy="{THETA0} 0 0"/><axis xyz="1 0 0"/>{limits}</joint>
</robot>"#
    );
    EngineSetup {
        description: parse_urdf(&urdf, Path::new("pendulum.urdf")).unwrap(),
        actuators: vec![],
        track: false,
        world: WorldSettings {
            mu_k: 0.4,
            mu_s: 0.6,
            gravity: [0.0, 0.0, -GRAVITY],
            contact_angle: None,
            payload: None,
            com_offset: [0.0, 0.0],
            sphere_height: None,
            preload: None,
            settle_time: 0.0,
            release: false,
            duration: 3.0,
            solver: SolverSettings {
                dt: 1e-4,
                iterations: 4,
                contact_frequency: 3000.0,
                contact_damping: 1.0,
                prediction_distance: 1e-4,
                min_dt: None,
                filter_pairs: true,
            },
        },
    }
}

#[test]
fn compound_pendulum_period() {
    // T = 2π √((I + m L²)/(m g L)) × (1 + θ₀²/16) for amplitude θ₀.
    // Measured from downward crossings of the mean y position; 0.5 %.
    let run = run_engine(&pendulum("continuous", ""), 1000, |_| {}).unwrap();
    let y: Vec<f64> = run.records.iter().map(|r| r.position[1]).collect();
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let crossings: Vec<f64> = (1..y.len())
        .filter(|&k| y[k - 1] > mean && y[k] <= mean)
        .map(|k| run.records[k].t)
        .collect();
    assert!(crossings.len() >= 3, "{crossings:?}");
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let i = M * 0.02f64.powi(2) / 6.0;
    let expect = 2.0
        * std::f64::consts::PI
        * ((i + M * L * L) / (M * GRAVITY * L)).sqrt()
        * (1.0 + THETA0 * THETA0 / 16.0);
    assert!(
        (period - expect).abs() < 0.005 * expect,
        "T = {period} vs {expect}"
    );
}

#[test]
fn revolute_limits_hold_the_swing() {
    // Released at 0.1 rad against limits of ±0.05 rad about the initial
    // frame (−0.15…−0.05 rad from vertical): the bob cannot pass the
    // vertical, so its y stays on one side of the pivot.
    let run = run_engine(
        &pendulum(
            "revolute",
            r#"<limit lower="-0.15" upper="0.0" effort="1" velocity="1"/>"#,
        ),
        1000,
        |_| {},
    )
    .unwrap();
    let max_angle_past = run
        .records
        .iter()
        .map(|r| -(r.position[1] / L).asin()) // negative y: the bob swung past vertical
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        max_angle_past < 0.05 + 0.005,
        "swung {max_angle_past} rad past the vertical"
    );
    let min_y = run
        .records
        .iter()
        .map(|r| r.position[1])
        .fold(f64::INFINITY, f64::min);
    let max_y = run
        .records
        .iter()
        .map(|r| r.position[1])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        max_y > 0.0 && min_y > -0.06 * L,
        "y range [{min_y}, {max_y}]"
    );
}

/// ASCII STL of an axis-aligned cube of side `a` centred at the origin.
fn cube_stl(a: f64) -> String {
    let h = a / 2.0;
    let v = |x: f64, y: f64, z: f64| format!("vertex {} {} {}", x * h, y * h, z * h);
    // Two triangles per face, outward winding.
    let faces: [([f64; 3], [[f64; 3]; 4]); 6] = [
        (
            [0., 0., 1.],
            [[-1., -1., 1.], [1., -1., 1.], [1., 1., 1.], [-1., 1., 1.]],
        ),
        (
            [0., 0., -1.],
            [
                [-1., -1., -1.],
                [-1., 1., -1.],
                [1., 1., -1.],
                [1., -1., -1.],
            ],
        ),
        (
            [1., 0., 0.],
            [[1., -1., -1.], [1., 1., -1.], [1., 1., 1.], [1., -1., 1.]],
        ),
        (
            [-1., 0., 0.],
            [
                [-1., -1., -1.],
                [-1., -1., 1.],
                [-1., 1., 1.],
                [-1., 1., -1.],
            ],
        ),
        (
            [0., 1., 0.],
            [[-1., 1., -1.], [-1., 1., 1.], [1., 1., 1.], [1., 1., -1.]],
        ),
        (
            [0., -1., 0.],
            [
                [-1., -1., -1.],
                [1., -1., -1.],
                [1., -1., 1.],
                [-1., -1., 1.],
            ],
        ),
    ];
    let mut s = String::from("solid cube\n");
    for (n, q) in faces {
        for tri in [[0, 1, 2], [0, 2, 3]] {
            s += &format!("facet normal {} {} {}\nouter loop\n", n[0], n[1], n[2]);
            for &k in &tri {
                s += &format!("{}\n", v(q[k][0], q[k][1], q[k][2]));
            }
            s += "endloop\nendfacet\n";
        }
    }
    s + "endsolid cube\n"
}

fn resting_block(geometry: &str, dir: &Path) -> Result<f64, String> {
    let urdf = format!(
        r#"<robot name="block"><link name="block"><inertial><mass value="0.01"/>
  <inertia ixx="1.6e-7" ixy="0" ixz="0" iyy="1.6e-7" iyz="0" izz="1.6e-7"/></inertial>
  <collision><geometry>{geometry}</geometry></collision></link></robot>"#
    );
    let file = dir.join("block.urdf");
    std::fs::write(&file, &urdf).unwrap();
    let description = piezostep::model::load_urdf(&file).map_err(|e| e.to_string())?;
    let mut setup = pendulum("continuous", "");
    setup.description = description;
    setup.track = true;
    setup.world.duration = 0.05;
    setup.world.settle_time = 0.02;
    setup.world.solver.dt = 1e-5;
    let run = run_engine(&setup, 100, |_| {}).map_err(|e| e.to_string())?;
    Ok(run.records.last().unwrap().position[2])
}

#[test]
fn stl_mesh_rests_like_the_equivalent_box() {
    // A 10 mm cube as an STL mesh (stl_io, convex hull on a moving body) and
    // as a URDF <box>: both rest with the centre 5 mm above the track, less
    // the same contact-spring sinking; equal to 1 nm.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cube.stl"), cube_stl(0.01)).unwrap();
    let mesh = resting_block(r#"<mesh filename="cube.stl"/>"#, dir.path()).unwrap();
    let boxed = resting_block(r#"<box size="0.01 0.01 0.01"/>"#, dir.path()).unwrap();
    assert!((mesh - boxed).abs() < 1e-9, "mesh {mesh} vs box {boxed}");
    assert!((boxed - 0.005).abs() < 1e-6, "rest height {boxed}");
    std::fs::write(dir.path().join("cube.stl"), "not an stl").unwrap();
    let err = resting_block(r#"<mesh filename="cube.stl"/>"#, dir.path()).unwrap_err();
    assert!(
        err.contains("block.urdf") && err.contains("cube.stl") && err.contains("STL"),
        "{err}"
    );
}

#[test]
fn a_free_body_without_mass_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let err = resting_block_massless(dir.path());
    assert!(
        err.contains("block.urdf") && err.contains("mass 0 kg") && err.contains("> 0"),
        "{err}"
    );
}

fn resting_block_massless(dir: &Path) -> String {
    let urdf = r#"<robot name="block"><link name="block"><collision><geometry><box size="0.01 0.01 0.01"/></geometry></collision></link></robot>"#;
    let file = dir.join("block.urdf");
    std::fs::write(&file, urdf).unwrap();
    let mut setup = pendulum("continuous", "");
    setup.description = piezostep::model::load_urdf(&file).unwrap();
    setup.track = true;
    run_engine(&setup, 100, |_| {})
        .err()
        .map(|e| e.to_string())
        .expect("must fail")
}
