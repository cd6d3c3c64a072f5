//! Bad hand descriptions give errors of the right kind naming the problem, never panics;
//! the root-link cut; property test: the loaders never panic on arbitrary or mutated input.

use holdfast::ErrorKind;
use holdfast::hand::{HandLoadOptions, HandModel};
use proptest::prelude::*;

fn opts() -> HandLoadOptions {
    HandLoadOptions::default()
}

fn urdf_err(text: &str) -> holdfast::HoldfastError {
    HandModel::from_urdf_str(text, ".", &opts()).unwrap_err()
}

fn mjcf_err(text: &str) -> holdfast::HoldfastError {
    HandModel::from_mjcf_str(text, ".", &opts()).unwrap_err()
}

const LIMIT: &str = r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#;

fn urdf(links: &[&str], joints: &[(&str, &str, &str)]) -> String {
    let mut s = String::from(r#"<robot name="r">"#);
    for l in links {
        s += &format!(
            r#"<link name="{l}"><collision><geometry><box size="0.01 0.01 0.01"/></geometry></collision></link>"#
        );
    }
    for (name, parent, child) in joints {
        s += &format!(
            r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>{LIMIT}</joint>"#
        );
    }
    s + "</robot>"
}

#[test]
fn urdf_joint_with_missing_parent_link_names_joint_and_link() {
    let e = urdf_err(&urdf(&["palm", "finger"], &[("j1", "ghost", "finger")]));
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(
        e.message.contains("'j1'") && e.message.contains("'ghost'"),
        "{}",
        e.message
    );
    let e = urdf_err(&urdf(&["palm"], &[("j2", "palm", "nowhere")]));
    assert!(
        e.message.contains("'j2'") && e.message.contains("'nowhere'"),
        "{}",
        e.message
    );
}

#[test]
fn urdf_cycles_two_parents_and_multiple_roots_are_errors() {
    let e = urdf_err(&urdf(
        &["palm", "a", "b"],
        &[("ab", "a", "b"), ("ba", "b", "a")],
    ));
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(
        e.message.contains("cycle") && e.message.contains("a → b") || e.message.contains("b → a"),
        "{}",
        e.message
    );
    let e = urdf_err(&urdf(
        &["palm", "a", "b"],
        &[("pa", "palm", "a"), ("pb", "palm", "b"), ("ab", "a", "b")],
    ));
    assert!(
        e.message.contains("two parents") && e.message.contains("'b'"),
        "{}",
        e.message
    );
    let e = urdf_err(&urdf(&["left", "right"], &[]));
    assert!(
        e.message.contains("root") && e.message.contains("left") && e.message.contains("right"),
        "{}",
        e.message
    );
}

#[test]
fn empty_inputs_are_empty_input_errors() {
    assert_eq!(urdf_err("").kind, ErrorKind::EmptyInput);
    assert_eq!(mjcf_err("  \n").kind, ErrorKind::EmptyInput);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.urdf");
    std::fs::write(&path, "").unwrap();
    let e = HandModel::load(&path, &opts()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::EmptyInput);
    assert_eq!(e.file.as_deref(), Some(path.as_path()));
}

#[test]
fn mjcf_unknown_geom_type_names_the_geom() {
    let e = mjcf_err(
        r#"<mujoco><worldbody><body name="palm">
             <geom name="good" type="sphere" size="0.01"/>
             <geom name="fruit" type="banana" size="0.01"/>
           </body></worldbody></mujoco>"#,
    );
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(
        e.message.contains("'fruit'") && e.message.contains("banana"),
        "{}",
        e.message
    );
    assert!(e.message.contains("palm"), "{}", e.message);
}

#[test]
fn mjcf_include_cycle_is_an_invalid_hand_error() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.xml");
    let b = dir.path().join("b.xml");
    std::fs::write(&a, r#"<mujoco><include file="b.xml"/><worldbody><body name="p"><geom size="0.01"/></body></worldbody></mujoco>"#).unwrap();
    std::fs::write(&b, r#"<mujoco><include file="a.xml"/></mujoco>"#).unwrap();
    let e = HandModel::load(&a, &opts()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidHand, "{e:?}");
    assert!(e.message.contains("cycle"), "{}", e.message);
    assert!(e.file.is_some());
}

#[test]
fn missing_collision_mesh_names_link_and_path() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"<robot name="r"><link name="palm"><collision><geometry>
        <mesh filename="package://my_hand/meshes/palm.stl"/></geometry></collision></link></robot>"#;
    let e = HandModel::from_urdf_str(text, dir.path(), &opts()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::MissingFile);
    assert!(e.message.contains("'palm'"), "{}", e.message);
    let tried = dir.path().join("meshes/palm.stl");
    assert!(
        e.message.contains(&tried.display().to_string()),
        "{}",
        e.message
    );
    // A missing visual mesh is only a warning.
    let text = r#"<robot name="r"><link name="palm">
        <visual><geometry><mesh filename="palm.stl"/></geometry></visual>
        <collision><geometry><sphere radius="0.02"/></geometry></collision></link></robot>"#;
    let hand = HandModel::from_urdf_str(text, dir.path(), &opts()).unwrap();
    assert!(
        hand.warnings.iter().any(|w| w.contains("palm.stl")),
        "{:?}",
        hand.warnings
    );
    // MJCF: a collision mesh file that is missing names the geom and the path.
    let xml = r#"<mujoco><asset><mesh name="m" file="gone.stl"/></asset><worldbody>
        <body name="palm"><geom name="shell" type="mesh" mesh="m"/></body></worldbody></mujoco>"#;
    let e = HandModel::from_mjcf_str(xml, dir.path(), &opts()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::MissingFile);
    assert!(
        e.message.contains("'shell'") && e.message.contains("gone.stl"),
        "{}",
        e.message
    );
}

#[test]
fn root_link_cuts_the_hand_out_of_an_arm() {
    let text = urdf(
        &["base", "forearm", "palm", "finger"],
        &[
            ("elbow", "base", "forearm"),
            ("wrist", "forearm", "palm"),
            ("knuckle", "palm", "finger"),
        ],
    );
    let hand = HandModel::from_urdf_str(
        &text,
        ".",
        &HandLoadOptions {
            root_link: Some("palm".into()),
            ..opts()
        },
    )
    .unwrap();
    assert_eq!(hand.links[hand.root].name, "palm");
    assert_eq!(hand.links.len(), 2);
    assert_eq!(hand.dof(), 1);
    assert_eq!(hand.dof_joint(0).name, "knuckle");
    let e = HandModel::from_urdf_str(
        &text,
        ".",
        &HandLoadOptions {
            root_link: Some("gripper".into()),
            ..opts()
        },
    )
    .unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(e.message.contains("'gripper'"), "{}", e.message);
}

#[test]
fn hands_without_collision_geometry_or_with_bad_joints_are_errors() {
    let e = urdf_err(r#"<robot name="r"><link name="palm"/></robot>"#);
    assert!(e.message.contains("no collision geometry"), "{}", e.message);
    let e = mjcf_err(
        r#"<mujoco><worldbody><body name="p"><geom size="0.01"/>
        <body name="c"><joint name="ball" type="ball"/><geom size="0.01"/></body></body></worldbody></mujoco>"#,
    );
    assert!(e.message.contains("'ball'"), "{}", e.message);
    let e = mjcf_err(
        r#"<mujoco><worldbody><body name="p"><geom name="neg" type="box" size="-1 1 1"/></body></worldbody></mujoco>"#,
    );
    assert!(e.message.contains("'neg'"), "{}", e.message);
    // A fixed gripper (no movable joint) is fine.
    let hand = HandModel::from_urdf_str(&urdf(&["palm"], &[]), ".", &opts()).unwrap();
    assert_eq!(hand.dof(), 0);
}

#[test]
fn couplings_naming_unknown_joints_are_warnings() {
    let xml = r#"<mujoco><worldbody><body name="p"><geom size="0.01"/>
        <body name="c"><joint name="j" range="0 1"/><geom size="0.01"/></body></body></worldbody>
        <tendon><fixed name="t"><joint joint="j" coef="1"/><joint joint="ghost" coef="1"/></fixed></tendon>
        <actuator><position name="a" joint="phantom"/></actuator></mujoco>"#;
    let hand = HandModel::from_mjcf_str(xml, ".", &opts()).unwrap();
    assert!(hand.couplings.is_empty());
    assert!(
        hand.warnings.iter().any(|w| w.contains("'ghost'")),
        "{:?}",
        hand.warnings
    );
    assert!(
        hand.warnings.iter().any(|w| w.contains("'phantom'")),
        "{:?}",
        hand.warnings
    );
}

#[test]
fn mimic_cycles_are_errors() {
    let text = format!(
        r#"<robot name="r">
        <link name="p"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>
        <link name="a"/><link name="b"/>
        <joint name="ja" type="revolute"><parent link="p"/><child link="a"/>{LIMIT}<mimic joint="jb"/></joint>
        <joint name="jb" type="revolute"><parent link="p"/><child link="b"/>{LIMIT}<mimic joint="ja"/></joint>
        </robot>"#
    );
    let e = urdf_err(&text);
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(e.message.contains("cycle"), "{}", e.message);
}

fn valid_files() -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hands");
    ["parallel_jaw.urdf", "three_finger.urdf", "five_finger.xml"]
        .iter()
        .map(|f| std::fs::read_to_string(dir.join(f)).unwrap())
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn loaders_never_panic_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = HandModel::from_urdf_str(&text, ".", &opts());
        let _ = HandModel::from_mjcf_str(&text, ".", &opts());
    }

    #[test]
    fn loaders_never_panic_on_mutated_valid_files(
        file in 0usize..3,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), 0usize..3, any::<char>()), 1..6),
    ) {
        let mut text: Vec<char> = valid_files()[file].chars().collect();
        for (at, op, c) in edits {
            let i = at.index(text.len().max(1)).min(text.len());
            match op {
                0 if i < text.len() => { text.remove(i); }
                1 => text.insert(i, c),
                _ if i < text.len() => text[i] = c,
                _ => {}
            }
        }
        let text: String = text.into_iter().collect();
        if let Ok(hand) = HandModel::from_urdf_str(&text, ".", &opts()) {
            let mut poses = Vec::new();
            hand.forward_kinematics(&nalgebra::Isometry3::identity(), &hand.canonical_pose(), &mut poses).unwrap();
        }
        if let Ok(hand) = HandModel::from_mjcf_str(&text, ".", &opts()) {
            let _ = hand.report();
        }
    }
}
