//! URDF loading: the shipped models against MODEL §1, and clear errors for
//! malformed or inconsistent files.

mod common;
use common::plan_of;

use piezostep::model::{load_urdf, parse_urdf, JointKind};
use std::path::{Path, PathBuf};

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
}

#[test]
fn shipped_models_carry_the_model_masses_and_joints() {
    let t = load_urdf(&model("tripod_stepper.urdf")).unwrap();
    // M_t = 27.6 g, M_l = 2.81 g (MODEL §1A), to the 9 digits written.
    assert!((t.total_mass() - 0.0276).abs() < 1e-9);
    for i in 1..=3 {
        let leg = t.link_index(&format!("leg_{i}")).unwrap();
        assert!((t.links[leg].inertial.mass - 0.00281).abs() < 1e-12);
        let j = t.joint(&format!("tip_{i}_deflection")).unwrap();
        assert_eq!(j.kind, JointKind::Prismatic);
        assert!((j.axis.y - 1.0).abs() < 1e-12, "tip deflection along y");
    }
    let s = load_urdf(&model("dual_stack_stage.urdf")).unwrap();
    let stage = s.link_index("stage").unwrap();
    assert!((s.links[stage].inertial.mass - 0.006).abs() < 1e-12);
    assert_eq!(s.links[s.root].name, "world");
    assert_eq!(s.drivable_joints().count(), 2);
    // Stroke 0–17 µm: ±8.5 µm about rest.
    let (lo, hi) = s.joint("stack_1_extension").unwrap().limits.unwrap();
    assert!((hi - lo - 17e-6).abs() < 1e-12);
}

const GOOD: &str = r#"<robot name="r">
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"#;

fn expect(text: &str, needles: &[&str]) {
    let err = parse_urdf(text, Path::new("bad.urdf"))
        .expect_err("must be rejected")
        .to_string();
    assert!(err.starts_with("bad.urdf"), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' missing from: {err}");
    }
}

#[test]
fn good_urdf_parses() {
    let d = parse_urdf(GOOD, Path::new("good.urdf")).unwrap();
    assert_eq!(d.links.len(), 2);
    assert_eq!(d.links[d.root].name, "a");
}

#[test]
fn malformed_and_inconsistent_urdf_is_rejected_with_the_element_named() {
    expect("<robot name=\"r\"><link name=\"a\">", &["not a valid URDF"]);
    expect(
        &GOOD.replace("<parent link=\"a\"/>", "<parent link=\"nope\"/>"),
        &["joint 'j'", "parent link 'nope' does not exist"],
    );
    expect(
        &GOOD.replace("<mass value=\"1\"/>", "<mass value=\"-2\"/>"),
        &["link 'a' <mass>", "-2", "≥ 0 kg"],
    );
    expect(
        &GOOD.replacen("ixx=\"1\"", "ixx=\"-1\"", 1),
        &["link 'a' <inertia>", "positive definite"],
    );
    expect(
        &GOOD.replacen("izz=\"1\"", "izz=\"5\"", 1),
        &["link 'a' <inertia>", "triangle inequality"],
    );
    expect(
        &GOOD.replace(
            "<sphere radius=\"0.1\"/>",
            "<mesh filename=\"missing.stl\"/>",
        ),
        &["link 'a'", "mesh 'missing.stl' not found"],
    );
    expect(
        &GOOD.replace("<sphere radius=\"0.1\"/>", "<sphere radius=\"0\"/>"),
        &["radius = 0", "> 0 m"],
    );
    expect(
        &GOOD.replace("<axis xyz=\"0 1 0\"/>", "<axis xyz=\"0 0 0\"/>"),
        &["joint 'j' <axis>", "non-zero"],
    );
    expect(
        &GOOD.replace("lower=\"-1\" upper=\"1\"", "lower=\"1\" upper=\"-1\""),
        &["joint 'j' <limit>", "lower ≤ upper"],
    );
    expect(
        &GOOD.replace("type=\"prismatic\"", "type=\"planar\""),
        &["joint 'j'", "not supported"],
    );
    expect(
        &GOOD.replace("<link name=\"b\">", "<link name=\"a\">"),
        &["link 'a'", "defined twice"],
    );
    // Two joints into the same child.
    let two_parents = GOOD.replace(
        "</robot>",
        "<link name=\"c\"/><joint name=\"k\" type=\"fixed\"><parent link=\"c\"/><child link=\"b\"/></joint></robot>",
    );
    expect(&two_parents, &["link 'b'", "child of joints"]);
    // A loop: a → b → a (no root left).
    let looped = GOOD.replace("</robot>", "<joint name=\"back\" type=\"fixed\"><parent link=\"b\"/><child link=\"a\"/></joint></robot>");
    expect(&looped, &["loop"]);
    // Two roots.
    expect(
        &GOOD.replace("</robot>", "<link name=\"orphan\"/></robot>"),
        &["no parent", "exactly one root"],
    );
}

#[test]
fn scenes_referring_to_missing_joints_or_files_fail_clearly() {
    use common::{scene, scene_path};
    use piezostep::engine::build::build_world;
    use piezostep::job::engine::engine_setup;
    let sc = scene(
        "tripod.toml",
        &["engine.actuators=[\"tip_1_deflection\", \"tip_9_deflection\", \"tip_3_deflection\"]"],
    );
    let setup = engine_setup(&plan_of(&sc, &scene_path("tripod.toml"))).unwrap();
    let err = build_world(&setup)
        .err()
        .expect("unknown joint")
        .to_string();
    assert!(
        err.contains("tripod_stepper.urdf") && err.contains("'tip_9_deflection' does not exist"),
        "{err}"
    );
    let sc = scene("tripod.toml", &["engine.model=\"../models/none.urdf\""]);
    let err = engine_setup(&plan_of(&sc, &scene_path("tripod.toml")))
        .err()
        .map(|e| e.to_string())
        .expect("missing file");
    assert!(
        err.contains("none.urdf") && err.contains("cannot read"),
        "{err}"
    );
}
