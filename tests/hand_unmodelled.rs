//! Nothing a description says is dropped in silence: what the hand model does not keep is a
//! warning that names it and where it is; what would change the mechanism is refused unless
//! unsupported parts may be dropped. And actuation as the file states it: actuators on
//! joints and tendons, their gains, ranges and the joints' springs.

use std::path::PathBuf;

use holdfast::hand::{HandLoadOptions, HandModel, Transmission};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/hands")
}

fn allowed() -> HandLoadOptions {
    HandLoadOptions {
        allow_unsupported: true,
        ..HandLoadOptions::default()
    }
}

/// A one-finger MJCF with `extra` inside its `<mujoco>` and `body_extra` inside the finger.
fn mjcf(extra: &str, body_extra: &str) -> String {
    format!(
        "<mujoco model=\"probe\">\n\
         <worldbody>\n\
         <body name=\"palm\"><geom type=\"box\" size=\"0.02 0.02 0.01\"/>\n\
         <body name=\"finger\" pos=\"0 0 0.02\">\n\
         <joint name=\"hinge\" axis=\"1 0 0\" range=\"0 1\"/>\n\
         <geom type=\"capsule\" fromto=\"0 0 0 0 0 0.04\" size=\"0.008\"/>\n\
         {body_extra}\n\
         </body></body>\n\
         </worldbody>\n\
         {extra}\n\
         </mujoco>"
    )
}

fn load_mjcf(text: &str, opts: &HandLoadOptions) -> holdfast::error::Result<HandModel> {
    HandModel::from_mjcf_str(text, fixtures(), opts)
}

fn warning_about<'a>(hand: &'a HandModel, what: &str) -> &'a str {
    hand.warnings
        .iter()
        .find(|w| w.contains(what))
        .unwrap_or_else(|| panic!("no warning about {what}: {:?}", hand.warnings))
}

/// The fixture hands use only what the model keeps: they load without a warning.
#[test]
fn the_fixture_hands_load_without_warnings() {
    for name in [
        "five_finger.xml",
        "linkage_gripper.xml",
        "three_finger.urdf",
        "parallel_jaw.urdf",
    ] {
        let hand = HandModel::load(fixtures().join(name), &HandLoadOptions::default()).unwrap();
        assert!(hand.warnings.is_empty(), "{name}: {:?}", hand.warnings);
    }
}

/// Sensors, sites, cameras, options and contact attributes are named, with their line, and
/// what was done instead; repeated ones are counted in one warning.
#[test]
fn harmless_unmodelled_mjcf_is_named_with_where_it_is() {
    let text = mjcf(
        "<option timestep=\"0.001\"/>\n<sensor><jointpos joint=\"hinge\"/></sensor>",
        "<site name=\"tip\" pos=\"0 0 0.04\"/><site name=\"mid\"/><camera name=\"eye\"/>\
         <geom type=\"sphere\" size=\"0.01\" solref=\"0.01 1\"/>",
    );
    let hand = load_mjcf(&text, &HandLoadOptions::default()).unwrap();
    assert!(
        warning_about(&hand, "<sensor>").contains("line 11"),
        "{:?}",
        hand.warnings
    );
    assert!(warning_about(&hand, "<option>").contains("protocol"));
    let sites = warning_about(&hand, "<site>");
    assert!(
        sites.contains("2 times") && sites.contains("'tip'"),
        "{sites}"
    );
    assert!(warning_about(&hand, "<camera>").contains("'eye'"));
    let solref = warning_about(&hand, "attribute 'solref' of <geom>");
    assert!(
        solref.contains("line 7") && solref.contains("ignored"),
        "{solref}"
    );
}

/// A spatial tendon, a tendon equality and a site actuator change how the hand moves or is
/// driven: refused with their names, or loaded without them on request.
#[test]
fn mechanism_changing_mjcf_is_refused_unless_allowed() {
    for (extra, named) in [
        (
            "<tendon><spatial name=\"cable\"><site site=\"tip\"/></spatial></tendon>",
            "<spatial>",
        ),
        (
            "<tendon><fixed name=\"t\"><joint joint=\"hinge\" coef=\"1\"/></fixed></tendon>\
             <equality><tendon tendon1=\"t\"/></equality>",
            "<tendon> in <equality>",
        ),
        (
            "<actuator><motor name=\"pull\" site=\"tip\"/></actuator>",
            "actuator 'pull'",
        ),
    ] {
        let text = mjcf(extra, "<site name=\"tip\"/>");
        let message = load_mjcf(&text, &HandLoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains(named), "{named}: {message}");
        let hand = load_mjcf(&text, &allowed()).unwrap();
        assert!(
            warning_about(&hand, named).contains("dropped (allow_unsupported)"),
            "{:?}",
            hand.warnings
        );
    }
}

/// URDF: a simple transmission and Gazebo settings are warnings; a differential
/// transmission and an unexpanded xacro macro are refused unless allowed.
#[test]
fn urdf_transmissions_gazebo_and_xacro_are_never_silent() {
    let robot = |extra: &str| {
        format!(
            "<robot name=\"probe\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">\n\
             <link name=\"base\"><collision><geometry><box size=\"0.02 0.02 0.02\"/></geometry></collision></link>\n\
             <link name=\"tip\"><collision><geometry><sphere radius=\"0.01\"/></geometry></collision></link>\n\
             <joint name=\"j\" type=\"revolute\"><parent link=\"base\"/><child link=\"tip\"/>\n\
             <axis xyz=\"1 0 0\"/><limit lower=\"0\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>\n\
             {extra}\n</robot>"
        )
    };
    let load =
        |text: &str, opts: &HandLoadOptions| HandModel::from_urdf_str(text, fixtures(), opts);
    let simple = robot(
        "<transmission name=\"t\"><type>transmission_interface/SimpleTransmission</type>\
         <joint name=\"j\"/></transmission><gazebo reference=\"tip\"><mu1>1</mu1></gazebo>",
    );
    let hand = load(&simple, &HandLoadOptions::default()).unwrap();
    assert!(warning_about(&hand, "<transmission>").contains("line 6"));
    assert!(warning_about(&hand, "<gazebo>").contains("ignored"));
    for (extra, named) in [
        (
            "<transmission name=\"d\"><type>transmission_interface/DifferentialTransmission</type>\
             </transmission>",
            "<transmission>",
        ),
        ("<xacro:macro name=\"finger\"/>", "xacro"),
    ] {
        let text = robot(extra);
        let message = load(&text, &HandLoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains(named), "{named}: {message}");
        assert!(load(&text, &allowed()).is_ok(), "{named}");
    }
}

/// The linkage gripper is driven as its file says: one position servo on the tendon over
/// both drivers (gain kp, bias [0, −kp, −kv], its ranges), which drives one degree of
/// freedom; each driver may feel half the tendon's 1 N·m; the rockers carry springs.
#[test]
fn actuators_and_springs_are_kept_as_the_file_states_them() {
    let hand = HandModel::load(
        fixtures().join("linkage_gripper.xml"),
        &HandLoadOptions::default(),
    )
    .unwrap();
    assert_eq!(hand.actuators.len(), 1);
    let grip = &hand.actuators[0];
    assert_eq!(grip.kind, "position");
    assert_eq!((grip.gain, grip.bias), (2.0, [0.0, -2.0, -0.1]));
    assert_eq!(grip.ctrl_range, Some([0.0, 0.9]));
    assert_eq!(grip.force_range, Some([-1.0, 1.0]));
    let Transmission::Tendon { name, terms } = &grip.transmission else {
        panic!("{:?}", grip.transmission)
    };
    assert_eq!(name.as_deref(), Some("split"));
    assert_eq!(terms.len(), 2);
    let report = hand.report();
    assert_eq!(report.actuated_dof, Some(1));
    assert_eq!(report.actuators[0]["tendon"], "split");
    for side in ["left", "right"] {
        let driver = &hand.joints[hand.joint_index(&format!("{side}_driver_joint")).unwrap()];
        assert_eq!(driver.effort, Some(0.5), "{side}");
        let rocker = &hand.joints[hand.joint_index(&format!("{side}_rocker_joint")).unwrap()];
        let spring = rocker.spring.expect("the rockers have springs");
        assert_eq!((spring.stiffness, spring.reference), (0.05, 0.0));
    }
    assert_eq!(report.springs.len(), 2);
    // The URDF hands declare no actuators: the protocol drives their joints.
    let jaw = HandModel::load(
        fixtures().join("parallel_jaw.urdf"),
        &HandLoadOptions::default(),
    )
    .unwrap();
    assert_eq!(jaw.report().actuated_dof, None);
}

/// The underactuated tendon gripper: six hinges and no loop (six degrees of freedom), one
/// motor on the flexor tendon over all of them (one actuated), a spring on every joint, and
/// each joint's effort the motor's 30 N on its pulley radius.
#[test]
fn an_underactuated_tendon_gripper_has_six_freedoms_and_one_actuator() {
    let hand = HandModel::load(
        fixtures().join("tendon_gripper.xml"),
        &HandLoadOptions::default(),
    )
    .unwrap();
    let report = hand.report();
    assert_eq!((report.dof, report.actuated_dof), (6, Some(1)));
    assert_eq!(report.springs.len(), 6);
    let flexor = &hand.actuators[0];
    assert_eq!(
        (flexor.kind, flexor.gain, flexor.bias),
        ("motor", 1.0, [0.0; 3])
    );
    let Transmission::Tendon { terms, .. } = &flexor.transmission else {
        panic!("{:?}", flexor.transmission)
    };
    assert_eq!(terms.len(), 6);
    for (joint, radius) in [("proximal", 0.012), ("middle", 0.009), ("distal", 0.006)] {
        for side in ["left", "right"] {
            let j = &hand.joints[hand.joint_index(&format!("{side}_{joint}_joint")).unwrap()];
            let effort = j.effort.unwrap();
            assert!(
                (effort - 30.0 * radius).abs() < 1e-12,
                "{side} {joint}: {effort}"
            );
        }
    }
}
