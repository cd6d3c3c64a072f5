//! Loading the shared reference hands and the fixture hands: dof, collision geometry,
//! candidates, warnings, couplings, self-collision pairs, the report and user candidates.

use std::path::{Path, PathBuf};

use holdfast::hand::{Coupling, HandLoadOptions, HandModel, load_contact_points_json};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A shared reference hand, or `None` (with a note) when ../shared is absent.
fn shared(rel: &str) -> Option<PathBuf> {
    let p = repo().join("../shared/hands").join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("note: {} absent; test skipped", p.display());
        None
    }
}

fn load(path: &Path) -> HandModel {
    HandModel::load(path, &HandLoadOptions::default())
        .unwrap_or_else(|e| panic!("{} failed to load: {e:?}", path.display()))
}

fn fixture_paths() -> Vec<PathBuf> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(repo().join("fixtures/hands"))
        .expect("fixtures/hands exists")
        .map(|e| e.unwrap().path())
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("urdf" | "xml")))
        .collect();
    paths.sort();
    paths
}

fn links_named<'a>(hand: &'a HandModel, part: &'a str) -> impl Iterator<Item = usize> + 'a {
    (0..hand.links.len()).filter(move |&l| hand.links[l].name.contains(part))
}

fn candidate_count(hand: &HandModel, link: usize) -> usize {
    hand.contact_candidates
        .iter()
        .filter(|c| c.link == link)
        .count()
}

#[test]
fn shadow_hand_has_22_dof_tendons_and_wrist_warnings() {
    let Some(path) = shared("shadow_dexgraspnet/shadow_hand_wrist_free.xml") else {
        return;
    };
    let hand = load(&path);
    assert_eq!(hand.dof(), 22);
    assert_eq!(hand.links[hand.root].name, "robot0:palm");
    for part in ["proximal", "middle", "distal"] {
        let links: Vec<usize> = links_named(&hand, part).collect();
        assert_eq!(links.len(), 5, "{part}");
        for l in links {
            assert!(!hand.links[l].shapes.is_empty(), "{}", hand.links[l].name);
            if part == "distal" {
                assert_eq!(candidate_count(&hand, l), 16, "{}", hand.links[l].name);
            }
        }
    }
    for wrist in ["robot0:WRJ1", "robot0:WRJ0"] {
        assert!(
            hand.warnings
                .iter()
                .any(|w| w.contains("actuator") && w.contains(wrist)),
            "{:?}",
            hand.warnings
        );
        assert!(
            hand.warnings
                .iter()
                .any(|w| w.contains("sensor") && w.contains(wrist))
        );
    }
    let tendons: Vec<_> = hand
        .couplings
        .iter()
        .filter_map(|c| match c {
            Coupling::FixedTendon { terms, range, .. } => Some((terms, range)),
            _ => None,
        })
        .collect();
    assert_eq!(tendons.len(), 4);
    for (terms, range) in tendons {
        assert_eq!(terms.len(), 2);
        assert_eq!(*range, Some([-0.001, 0.001]));
        let j0 = &hand.dof_joint(terms[0].0).name;
        assert!(j0.ends_with("J0"), "{j0}");
    }
}

/// MJCF actuator force limits become joint efforts as MuJoCo applies them: gear × the larger
/// end of `forcerange` when the actuator is force-limited (explicitly, or by `autolimits` when
/// it has a range, also from a default class), summed over a joint's actuators, and none when
/// one of them is unlimited or the joint has no actuator.
#[test]
fn mjcf_actuator_force_limits_are_joint_efforts() {
    let chain: String = (1..=6)
        .map(|k| {
            format!(r#"<body name="b{k}" pos="0 0 0.02"><joint name="j{k}" axis="1 0 0" range="-1 1"/><geom type="sphere" size="0.005"/>"#)
        })
        .collect::<String>()
        + &"</body>".repeat(6);
    let mjcf = format!(
        r#"<mujoco><default><default class="strong"><motor forcerange="-3 3"/></default></default>
        <worldbody><body name="palm"><geom type="box" size="0.02 0.02 0.01"/>{chain}</body></worldbody>
        <actuator>
          <motor joint="j1" gear="2" forcerange="-0.5 0.3"/>
          <position joint="j2" forcerange="-1 1" forcelimited="false"/>
          <position joint="j3" forcerange="-0.4 0.4"/><motor joint="j3" forcerange="-0.1 0.1"/>
          <position joint="j4" forcerange="-0.4 0.4"/><motor joint="j4"/>
          <motor joint="j5" class="strong"/>
        </actuator></mujoco>"#
    );
    let hand =
        HandModel::from_mjcf_str(&mjcf, repo().join("fixtures"), &HandLoadOptions::default())
            .unwrap();
    let effort = |name: &str| hand.joints.iter().find(|j| j.name == name).unwrap().effort;
    assert_eq!(effort("j1"), Some(1.0));
    assert_eq!(effort("j2"), None);
    assert!((effort("j3").unwrap() - 0.5).abs() < 1e-15);
    assert_eq!(effort("j4"), None);
    assert_eq!(effort("j5"), Some(3.0));
    assert_eq!(effort("j6"), None);

    let Some(path) = shared("shadow_dexgraspnet/shadow_hand_wrist_free.xml") else {
        return;
    };
    let shadow = load(&path);
    let effort = |name: &str| {
        shadow
            .joints
            .iter()
            .find(|j| j.name == name)
            .unwrap()
            .effort
    };
    assert_eq!(effort("robot0:FFJ1"), Some(0.7245));
    assert_eq!(effort("robot0:THJ4"), Some(2.3722));
    // the distal joints move through their tendons, with no actuator of their own
    assert_eq!(effort("robot0:FFJ0"), None);
}

#[test]
fn allegro_hand_has_16_dof_despite_missing_visual_meshes() {
    let Some(path) = shared("allegro_right/right_hand.xml") else {
        return;
    };
    let hand = load(&path);
    assert_eq!(hand.dof(), 16);
    assert!(
        hand.warnings
            .iter()
            .any(|w| w.contains("visual mesh") && w.contains(".stl")),
        "{:?}",
        hand.warnings
    );
    for finger in ["ff", "mf", "rf", "th"] {
        for part in ["base", "proximal", "medial", "distal", "tip"] {
            let l = hand.link_index(&format!("{finger}_{part}")).unwrap();
            assert!(!hand.links[l].shapes.is_empty(), "{finger}_{part}");
            if matches!(part, "distal" | "tip") {
                assert_eq!(candidate_count(&hand, l), 16, "{finger}_{part}");
            }
        }
    }
    // <exclude body1="palm" body2="th_proximal"/>: not adjacent, excluded by the file.
    let palm = hand.link_index("palm").unwrap();
    let th_proximal = hand.link_index("th_proximal").unwrap();
    let pair = (palm.min(th_proximal), palm.max(th_proximal));
    assert!(!hand.self_collision_pairs.contains(&pair));
    // Non-adjacent fingertips may collide; a welded tip never collides with its distal link.
    let ff_tip = hand.link_index("ff_tip").unwrap();
    let mf_tip = hand.link_index("mf_tip").unwrap();
    let ff_distal = hand.link_index("ff_distal").unwrap();
    assert!(
        hand.self_collision_pairs
            .contains(&(ff_tip.min(mf_tip), ff_tip.max(mf_tip)))
    );
    assert!(
        !hand
            .self_collision_pairs
            .iter()
            .any(|&(a, b)| (a, b) == (ff_distal.min(ff_tip), ff_distal.max(ff_tip)))
    );
}

#[test]
fn every_fixture_hand_loads_with_geometry_and_candidates() {
    let paths = fixture_paths();
    assert!(paths.len() >= 3, "{paths:?}");
    for path in paths {
        let hand = load(&path);
        assert!(hand.dof() > 0, "{}", path.display());
        for (l, link) in hand.links.iter().enumerate() {
            if !link.shapes.is_empty() {
                assert_eq!(
                    candidate_count(&hand, l),
                    16,
                    "{} {}",
                    path.display(),
                    link.name
                );
            }
        }
    }
}

#[test]
fn canonical_pose_is_within_limits_for_every_hand() {
    let mut paths = fixture_paths();
    paths.extend(shared("shadow_dexgraspnet/shadow_hand_wrist_free.xml"));
    paths.extend(shared("allegro_right/right_hand.xml"));
    for path in paths {
        let hand = load(&path);
        let q = hand.canonical_pose();
        for (k, [lo, hi]) in hand.joint_limits().into_iter().enumerate() {
            assert!(
                lo <= q[k] && q[k] <= hi,
                "{} {}",
                path.display(),
                hand.dof_joint(k).name
            );
        }
        // Coupling followers agree with their leaders where the limits allow it.
        for c in &hand.couplings {
            if let Some((f, v)) = c.follower_value(&q) {
                let [lo, hi] = hand.joint_limits()[f];
                assert!((q[f] - v.clamp(lo, hi)).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn report_has_exactly_the_inspect_hand_keys() {
    let hand = load(&repo().join("fixtures/hands/parallel_jaw.urdf"));
    let json = serde_json::to_value(hand.report()).unwrap();
    let mut keys: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "actuated_dof",
            "actuators",
            "contact_candidates",
            "couplings",
            "dof",
            "format",
            "joints",
            "links",
            "loops",
            "movable_joints",
            "name",
            "self_collision_pairs",
            "springs",
            "warnings"
        ]
    );
    assert_eq!(json["format"], "urdf");
    // Two joints, one a mimic of the other: one degree of freedom.
    assert_eq!(json["movable_joints"], 2);
    assert_eq!(json["dof"], 1);
    assert_eq!(json["couplings"][0]["type"], "mimic");
    assert_eq!(json["couplings"][0]["follower"], "right_finger_joint");
    assert_eq!(json["contact_candidates"]["total"], 48);
    let joint = &json["joints"][0];
    for key in ["name", "type", "axis", "limits", "parent", "child"] {
        assert!(joint.get(key).is_some(), "{key}");
    }
    assert_eq!(joint["type"], "prismatic");
    assert_eq!(joint["limits"], serde_json::json!([0.0, 0.05]));
}

/// DexGraspNet's hand-placed Shadow contact points lie on our collision surface, and our
/// automatic candidates cover every link they use.
#[test]
fn dexgraspnet_contact_points_lie_on_shadow_collision_surface() {
    let (Some(path), Some(points)) = (
        shared("shadow_dexgraspnet/shadow_hand_wrist_free.xml"),
        shared("shadow_dexgraspnet/contact_points.json"),
    ) else {
        return;
    };
    let mut hand = load(&path);
    let theirs = load_contact_points_json(points).unwrap();
    let mut used = 0;
    for (name, pts) in &theirs {
        let link = hand.resolve_link_name(name).unwrap();
        for p in pts {
            let d = hand.link_signed_distance(link, p).unwrap();
            assert!(d.abs() < 2e-3, "{name} {p:?}: {d}");
        }
        if !pts.is_empty() {
            used += 1;
            assert!(candidate_count(&hand, link) > 0, "{name}");
        }
    }
    assert_eq!(used, 14);
    hand.set_contact_candidates(&theirs).unwrap();
    assert_eq!(hand.contact_candidates.len(), 140);
    for c in &hand.contact_candidates {
        // Normals point out: stepping along them leaves the surface.
        let out = hand
            .link_signed_distance(c.link, &(c.point + c.normal * 1e-3))
            .unwrap();
        let here = hand.link_signed_distance(c.link, &c.point).unwrap();
        assert!(out > here + 9e-4, "{out} {here}");
    }
}

#[test]
fn automatic_candidates_are_on_the_outer_surface_and_deterministic() {
    let path = repo().join("fixtures/hands/five_finger.xml");
    let a = load(&path);
    let b = load(&path);
    assert_eq!(a.contact_candidates, b.contact_candidates);
    for c in &a.contact_candidates {
        assert!(a.link_signed_distance(c.link, &c.point).unwrap().abs() < 1e-9);
        assert!((c.normal.norm() - 1.0).abs() < 1e-12);
    }
    // Farthest-point spread: candidates of one link are not clustered.
    let link = a.contact_candidates[0].link;
    let pts: Vec<_> = a
        .contact_candidates
        .iter()
        .filter(|c| c.link == link)
        .collect();
    let min_gap = pts
        .iter()
        .enumerate()
        .flat_map(|(i, p)| pts[i + 1..].iter().map(move |q| (p.point - q.point).norm()))
        .fold(f64::INFINITY, f64::min);
    assert!(min_gap > 2e-3, "{min_gap}");
    let other = HandModel::load(
        &path,
        &HandLoadOptions {
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert_ne!(a.contact_candidates, other.contact_candidates);
}

/// Mesh collision geometry becomes the scaled convex hull of the file's vertices, found
/// through `package://`, relative paths, MJCF `meshdir` and `mesh_dir`.
#[test]
fn mesh_collision_geometry_is_the_scaled_convex_hull() {
    use holdfast::hand::ShapeKind;
    let objects = repo().join("fixtures/objects");
    let raw = holdfast::mesh::read_mesh_file(&objects.join("box.stl")).unwrap();
    let extent = |pts: &mut dyn Iterator<Item = nalgebra::Point3<f64>>| {
        let pts: Vec<_> = pts.collect();
        (0..3)
            .map(|a| {
                let (lo, hi) = pts
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                        (lo.min(p[a]), hi.max(p[a]))
                    });
                hi - lo
            })
            .collect::<Vec<f64>>()
    };
    let raw_extent = extent(&mut raw.vertices.iter().copied());
    let hull_extent = |hand: &HandModel| match &hand.links[0].shapes[0].kind {
        ShapeKind::ConvexMesh { vertices, .. } => extent(&mut vertices.iter().copied()),
        other => panic!("{other:?}"),
    };
    let urdf = r#"<robot name="m"><link name="palm"><collision><geometry>
        <mesh filename="package://holdfast/objects/box.stl" scale="2 1 0.5"/>
        </geometry></collision></link></robot>"#;
    let hand = HandModel::from_urdf_str(urdf, repo().join("fixtures"), &HandLoadOptions::default())
        .unwrap();
    let got = hull_extent(&hand);
    for (a, s) in [2.0, 1.0, 0.5].iter().enumerate() {
        assert!(
            (got[a] - s * raw_extent[a]).abs() < 1e-9,
            "{got:?} {raw_extent:?}"
        );
    }
    assert_eq!(hand.contact_candidates.len(), 16);
    let mjcf = r#"<mujoco><compiler meshdir="objects"/><asset>
        <mesh name="b" file="box.stl" scale="0.5 0.5 0.5"/></asset>
        <worldbody><body name="palm"><geom type="mesh" mesh="b"/></body></worldbody></mujoco>"#;
    let hand = HandModel::from_mjcf_str(mjcf, repo().join("fixtures"), &HandLoadOptions::default())
        .unwrap();
    assert!((hull_extent(&hand)[0] - 0.5 * raw_extent[0]).abs() < 1e-9);
    // The mesh directory option finds meshes the file's own paths miss.
    let opts = HandLoadOptions {
        mesh_dir: Some(objects),
        ..Default::default()
    };
    let urdf = r#"<robot name="m"><link name="palm"><collision><geometry>
        <mesh filename="package://elsewhere/box.stl"/></geometry></collision></link></robot>"#;
    assert!(HandModel::from_urdf_str(urdf, "/nonexistent", &opts).is_ok());
}

/// A geometry-free link is a kinematic frame: the three-finger fixture's scissor base between
/// the palm and a proximal link makes palm and proximal adjacent (their boxes meet at the
/// joint, so flexing would count as self-penetration), while the palm and a medial link,
/// joined through the proximal link's geometry, may still collide.
#[test]
fn links_joined_through_geometry_free_frames_are_adjacent() {
    let hand =
        load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/hands/three_finger.urdf"));
    let index = |name: &str| hand.link_index(name).unwrap();
    let pair = |a: &str, b: &str| {
        let (a, b) = (index(a), index(b));
        (a.min(b), a.max(b))
    };
    assert!(hand.links[index("finger_b_base")].shapes.is_empty());
    for proximal in [
        "finger_a_proximal",
        "finger_b_proximal",
        "finger_c_proximal",
    ] {
        assert!(
            !hand.self_collision_pairs.contains(&pair("palm", proximal)),
            "palm ~ {proximal}"
        );
    }
    for medial in ["finger_a_medial", "finger_b_medial", "finger_c_medial"] {
        assert!(
            hand.self_collision_pairs.contains(&pair("palm", medial)),
            "palm ~ {medial}"
        );
    }
    // Siblings under geometry-free frames stay non-adjacent.
    assert!(
        hand.self_collision_pairs
            .contains(&pair("finger_b_proximal", "finger_c_proximal"))
    );
}
