//! The issue-4 evaluation and tuning tool: 64 grasps for each of the three-finger fixture,
//! Allegro and Shadow on the sphere, box, cylinder and mug fixtures, one JSON line per
//! (hand, object) holding [`summarize_run`]'s summary (the same counting as `holdfast bench`).
//!
//! What `holdfast bench` does not do, and this does:
//! - `SYNTH_PARAMS`: a JSON `SynthParams` overriding the defaults (tuning runs);
//! - per-case diagnosis of the failures: how many grasps put two or more contacts on one link,
//!   which links the contacts sit on, and which self-collision pairs penetrate (deepest
//!   keypoint depth above the filter's threshold), counted over all grasps;
//! - `SYNTH_DEBUG`: per grasp on stderr, each contact's link, distance and facing cosine.
//!
//! `cargo run --release --example synth_eval [-- COUNT [STEPS] [HAND_FILTER] [OBJECT_FILTER]]`

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use holdfast::grasp::GraspRecord;
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::synth::{SynthParams, summarize_run, synthesize};
use nalgebra::{Isometry3, Point3, Vector3};

/// Link poses of a grasp.
fn link_poses(hand: &HandModel, grasp: &GraspRecord) -> Vec<Isometry3<f64>> {
    let (root_pose, q) = grasp.configuration(hand).expect("own grasp");
    let mut poses = Vec::new();
    hand.forward_kinematics(&root_pose, &q, &mut poses)
        .expect("dof");
    poses
}

/// The deepest penetration keypoint of link `from` inside link `into` (m, 0 if none).
fn keypoint_depth(hand: &HandModel, poses: &[Isometry3<f64>], from: usize, into: usize) -> f64 {
    let to_into = poses[into].inverse() * poses[from];
    hand.penetration_keypoints
        .iter()
        .filter(|k| k.link == from)
        .map(|k| {
            let p = to_into * k.point;
            hand.links[into]
                .shapes
                .iter()
                .map(|s| s.signed_distance(&p))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, |deepest: f64, sd| deepest.max(-sd))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let count: usize = args.first().map_or(64, |a| a.parse().expect("COUNT"));
    let steps: Option<usize> = args.get(1).and_then(|a| a.parse().ok());
    let hand_filter = args.get(2).cloned().unwrap_or_default();
    let object_filter = args.get(3).cloned().unwrap_or_default();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let hands = [
        (
            "three_finger",
            root.join("fixtures/hands/three_finger.urdf"),
        ),
        (
            "allegro",
            root.join("../shared/hands/allegro_right/right_hand.xml"),
        ),
        (
            "shadow",
            root.join("../shared/hands/shadow_dexgraspnet/shadow_hand_wrist_free.xml"),
        ),
    ];
    let objects = ["sphere.obj", "box.stl", "cylinder.ply", "mug.obj"];
    for (hand_name, hand_path) in &hands {
        if !hand_name.contains(hand_filter.as_str()) {
            continue;
        }
        if !hand_path.exists() {
            eprintln!("note: {} absent; skipped", hand_path.display());
            continue;
        }
        let hand = HandModel::load(hand_path, &HandLoadOptions::default()).expect("hand loads");
        for object_name in objects {
            if !object_name.contains(object_filter.as_str()) {
                continue;
            }
            let object = ObjectModel::load(&root.join("fixtures/objects").join(object_name))
                .expect("object loads");
            let mut params: SynthParams = std::env::var("SYNTH_PARAMS")
                .map(|j| serde_json::from_str(&j).expect("SYNTH_PARAMS is a SynthParams JSON"))
                .unwrap_or_default();
            params.count = count;
            if let Some(s) = steps {
                params.sampler.steps = s;
            }
            let out = synthesize(&hand, &object, &params, &|_, _| {}, &AtomicBool::new(false))
                .expect("synthesis runs");
            let summary = summarize_run(&hand, &params.filter, &out);

            // Diagnosis: contacts sharing a link, contact links, penetrating self pairs.
            let mut shared_link = 0usize;
            let mut contact_links: BTreeMap<&str, usize> = BTreeMap::new();
            let mut self_pairs: BTreeMap<String, usize> = BTreeMap::new();
            for g in &out.grasps {
                let mut links: Vec<&str> = g.contacts.iter().map(|c| c.link.as_str()).collect();
                for l in &links {
                    *contact_links.entry(l).or_default() += 1;
                }
                links.sort_unstable();
                links.dedup();
                if links.len() < g.contacts.len() {
                    shared_link += 1;
                }
                let poses = link_poses(&hand, g);
                for &(a, b) in &hand.self_collision_pairs {
                    let depth = keypoint_depth(&hand, &poses, a, b)
                        .max(keypoint_depth(&hand, &poses, b, a));
                    if depth > params.filter.max_self_penetration {
                        let name = format!("{}~{}", hand.links[a].name, hand.links[b].name);
                        *self_pairs.entry(name).or_default() += 1;
                    }
                }
            }
            let report = serde_json::json!({
                "hand": hand_name,
                "object": object_name,
                "summary": summary,
                "diagnosis": {
                    "grasps_with_two_contacts_on_one_link": shared_link,
                    "contacts_per_link": contact_links,
                    "self_penetrating_pairs": self_pairs,
                },
                "warnings": out.warnings,
            });
            if std::env::var("SYNTH_DEBUG").is_ok() {
                // Per contact: distance (mm) and the cosine between the hand surface normal
                // and the object's outward normal (−1: the candidate faces the object).
                for (g, m) in out.grasps.iter().zip(&out.metrics) {
                    let poses = link_poses(&hand, g);
                    let contacts: Vec<String> = g
                        .contacts
                        .iter()
                        .map(|c| {
                            let link = hand.link_index(&c.link).expect("own link");
                            let local = poses[link].inverse() * Point3::from(c.point);
                            let n = poses[link].rotation
                                * hand.link_surface_normal(link, &local).expect("shapes");
                            let facing = n.dot(&Vector3::from(c.normal));
                            format!("{}:{:.1}mm/{:+.2}", c.link, 1e3 * c.distance, facing)
                        })
                        .collect();
                    eprintln!(
                        "pass={} fc={:.3} pen={:.2}mm {}",
                        g.passed_filter == Some(true),
                        m.force_closure,
                        1e3 * m.max_penetration,
                        contacts.join(" ")
                    );
                }
            }
            println!("{report}");
        }
    }
}
