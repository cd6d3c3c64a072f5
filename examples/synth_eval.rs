//! The issue-4 evaluation: 64 grasps at default settings for each of the three-finger fixture,
//! Allegro and Shadow on the sphere, box, cylinder and mug fixtures. Prints one JSON line per
//! (hand, object) with the pass rate, medians of max penetration and contact distance, grasps
//! per second, and the spread of passing grasps (root position standard deviation, joint
//! standard deviation as a fraction of range, mean pairwise root distance).
//!
//! `cargo run --release --example synth_eval [-- COUNT [STEPS] [HAND_FILTER] [OBJECT_FILTER]]`

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::synth::{SynthParams, synthesize};

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn std_dev(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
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
        let hand = HandModel::load(hand_path, &HandLoadOptions::default()).expect("hand loads");
        for object_name in objects {
            if !object_name.contains(object_filter.as_str()) {
                continue;
            }
            let object = ObjectModel::load(&root.join("fixtures/objects").join(object_name))
                .expect("object loads");
            // SYNTH_PARAMS: a JSON SynthParams overriding the defaults (for tuning runs).
            let mut params: SynthParams = std::env::var("SYNTH_PARAMS")
                .map(|j| serde_json::from_str(&j).expect("SYNTH_PARAMS is a SynthParams JSON"))
                .unwrap_or_default();
            params.count = count;
            if let Some(s) = steps {
                params.sampler.steps = s;
            }
            let out = synthesize(&hand, &object, &params, &|_, _| {}, &AtomicBool::new(false))
                .expect("synthesis runs");
            let pass: Vec<usize> = (0..out.grasps.len())
                .filter(|&i| out.grasps[i].passed_filter == Some(true))
                .collect();
            let m = &out.metrics;
            let root_std: Vec<f64> = (0..3)
                .map(|a| {
                    std_dev(
                        &pass
                            .iter()
                            .map(|&i| out.grasps[i].root.position[a])
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            let limits = hand.joint_limits();
            let joint_std: f64 = if pass.len() > 1 {
                (0..hand.dof())
                    .map(|k| {
                        let name = &hand.dof_joint(k).name;
                        let v: Vec<f64> =
                            pass.iter().map(|&i| out.grasps[i].joints[name]).collect();
                        std_dev(&v) / (limits[k][1] - limits[k][0]).max(1e-9)
                    })
                    .sum::<f64>()
                    / hand.dof() as f64
            } else {
                f64::NAN
            };
            let mut pair = Vec::new();
            for (a, &i) in pass.iter().enumerate() {
                for &j in &pass[a + 1..] {
                    let (p, q) = (out.grasps[i].root.position, out.grasps[j].root.position);
                    pair.push(
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                            .sqrt(),
                    );
                }
            }
            // Why grasps fail: how many exceed each filter threshold (a grasp may exceed several).
            let f = &params.filter;
            let exceed = |pred: &dyn Fn(&holdfast::synth::GraspMetrics) -> bool| {
                m.iter().filter(|x| pred(x)).count()
            };
            let failures = serde_json::json!({
                "force_closure": exceed(&|x| x.force_closure > f.max_force_closure),
                "contact_distance": exceed(&|x| x.max_contact_distance > f.max_contact_distance),
                "penetration": exceed(&|x| x.max_penetration > f.max_penetration),
                "self_penetration": exceed(&|x| x.max_self_penetration > f.max_self_penetration),
                "joints": exceed(&|x| x.joint_violation > f.max_joint_violation),
            });
            let report = serde_json::json!({
                "failures": failures,
                "hand": hand_name,
                "object": object_name,
                "requested": out.stats.requested,
                "passed": out.stats.passed_filter,
                "pass_rate": out.stats.passed_filter as f64 / out.stats.requested as f64,
                "median_max_penetration_mm": 1e3 * median(m.iter().map(|x| x.max_penetration).collect()),
                "median_contact_distance_mm": 1e3 * median(m.iter().map(|x| x.mean_contact_distance).collect()),
                "median_max_contact_distance_mm": 1e3 * median(m.iter().map(|x| x.max_contact_distance).collect()),
                "median_fc": median(m.iter().map(|x| x.force_closure).collect()),
                "median_self_penetration_mm": 1e3 * median(m.iter().map(|x| x.max_self_penetration).collect()),
                "median_acceptance": median(m.iter().map(|x| x.acceptance).collect()),
                "seconds": out.stats.seconds,
                "chains_per_second": out.grasps.len() as f64 / out.stats.seconds,
                "passing_grasps_per_second": out.stats.grasps_per_second,
                "passing_root_std_mm": root_std.iter().map(|s| 1e3 * s).collect::<Vec<_>>(),
                "passing_mean_pairwise_root_distance_mm": 1e3 * pair.iter().sum::<f64>() / pair.len().max(1) as f64,
                "passing_joint_std_fraction_of_range": joint_std,
                "warnings": out.warnings,
            });
            if std::env::var("SYNTH_DEBUG").is_ok() {
                // Per contact: distance (mm) and the cosine between the hand surface normal
                // and the object's outward normal (−1: the candidate faces the object).
                for (g, m) in out.grasps.iter().zip(m) {
                    let (root_pose, q) = g.configuration(&hand).expect("own grasp");
                    let mut poses = Vec::new();
                    hand.forward_kinematics(&root_pose, &q, &mut poses)
                        .expect("dof");
                    let contacts: Vec<String> = g
                        .contacts
                        .iter()
                        .map(|c| {
                            let link = hand.link_index(&c.link).expect("own link");
                            let x = nalgebra::Point3::from(c.point);
                            let local = poses[link].inverse() * x;
                            let n = poses[link].rotation
                                * hand.link_surface_normal(link, &local).expect("shapes");
                            let facing = n.dot(&nalgebra::Vector3::from(c.normal));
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
