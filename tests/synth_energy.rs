//! The synthesis energy's analytic gradient equals central finite differences of the energy
//! (relative error < 1e-4) for every term separately, on every fixture hand and both shared
//! hands, at random configurations near and inside the object (so every term is active).

use std::path::PathBuf;

use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::synth::{
    EnergyModel, EnergyParams, EnergyScratch, EnergyWeights, HandConfig, InitParams, MarginTerm,
    chain_rng, init,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::RngExt;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn hands() -> Vec<HandModel> {
    hands_with(&HandLoadOptions::default())
}

fn hands_with(opts: &HandLoadOptions) -> Vec<HandModel> {
    let mut paths = vec![
        root().join("fixtures/hands/three_finger.urdf"),
        root().join("fixtures/hands/parallel_jaw.urdf"),
        root().join("fixtures/hands/five_finger.xml"),
    ];
    for shared in [
        "../shared/hands/allegro_right/right_hand.xml",
        "../shared/hands/shadow_dexgraspnet/shadow_hand_wrist_free.xml",
    ] {
        let p = root().join(shared);
        if p.exists() {
            paths.push(p);
        } else {
            eprintln!("note: {} absent; skipped", p.display());
        }
    }
    paths
        .iter()
        .map(|p| HandModel::load(p, opts).expect("hand loads"))
        .collect()
}

const TERMS: [&str; 6] = [
    "force_closure",
    "distance",
    "penetration",
    "self_penetration",
    "joints",
    "prior",
];

/// Every energy weight 0.
fn no_weights() -> EnergyWeights {
    EnergyWeights {
        force_closure: 0.0,
        distance: 0.0,
        penetration: 0.0,
        self_penetration: 0.0,
        joints: 0.0,
        prior: 0.0,
    }
}

fn one_hot(term: &str) -> EnergyWeights {
    let mut w = no_weights();
    match term {
        "force_closure" => w.force_closure = 1.0,
        "distance" => w.distance = 1.0,
        "penetration" => w.penetration = 1.0,
        "self_penetration" => w.self_penetration = 1.0,
        "joints" => w.joints = 1.0,
        _ => w.prior = 1.0,
    }
    w
}

/// Random configurations: an initial pose pushed towards the object, joints anywhere in
/// (and a little beyond) their limits.
fn configurations(model: &EnergyModel<'_>, count: usize) -> Vec<HandConfig> {
    let hand = model.hand;
    let allowed: Vec<usize> = (0..hand.contact_candidates.len()).collect();
    let approach = init::approach(hand, &model.space, &allowed).unwrap();
    let hull = init::hull_points(model.object, count, 7).unwrap();
    (0..count)
        .map(|i| {
            let mut rng = chain_rng(11, i);
            let mut c = init::initial_config(
                hand,
                model.object,
                &model.space,
                &approach,
                &hull[i],
                &InitParams::default(),
                &mut rng,
            );
            // Move the grasp centre from its backed-off start to just inside the hull.
            let (point, normal) = hull[i];
            let target = point - normal * (approach.reach * 0.5 * rng.random::<f64>());
            let centre = c.rotation * approach.centre.coords + c.translation;
            c.translation += target.coords - centre;
            for (k, q) in c.q.iter_mut().enumerate() {
                let [lo, hi] = model.space.limits[k];
                let (lo, hi) = (lo.max(-3.0), hi.min(3.0));
                *q = lo - 0.1 + (hi - lo + 0.2) * rng.random::<f64>();
            }
            model.space.apply_couplings(&mut c.q);
            c
        })
        .collect()
}

fn perturbed(c: &HandConfig, model: &EnergyModel<'_>, k: usize, h: f64) -> HandConfig {
    let mut c = c.clone();
    match k {
        0..3 => c.translation[k] += h,
        3..6 => {
            c.rotation = UnitQuaternion::from_scaled_axis(Vector3::ith(k - 3, h)) * c.rotation;
        }
        _ => {
            c.q[k - 6] += h;
            model.space.apply_couplings(&mut c.q);
        }
    }
    c
}

/// Central differences (step `h`) of `value` over the free coordinates of H at `c`, and
/// `(|grad − fd|, |fd|, fd)`.
fn against_central_differences(
    model: &EnergyModel<'_>,
    c: &HandConfig,
    h: f64,
    grad: &[f64],
    mut value: impl FnMut(&HandConfig) -> f64,
) -> (f64, f64, Vec<f64>) {
    let mut fd = vec![0.0; model.coordinates()];
    for (k, slot) in fd.iter_mut().enumerate() {
        if k >= 6 && !model.space.free[k - 6] {
            continue;
        }
        let plus = value(&perturbed(c, model, k, h));
        let minus = value(&perturbed(c, model, k, -h));
        *slot = (plus - minus) / (2.0 * h);
    }
    let error = grad
        .iter()
        .zip(&fd)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let scale = fd.iter().map(|v| v * v).sum::<f64>().sqrt();
    (error, scale, fd)
}

#[test]
fn energy_gradient_matches_finite_differences_for_every_term_and_hand() {
    let object = ObjectModel::load(&root().join("fixtures/objects/sphere.obj")).unwrap();
    let mut scratch = EnergyScratch::default();
    for hand in hands() {
        let mut model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let n = model.coordinates();
        let configs = configurations(&model, 4);
        let mut rng = chain_rng(5, 0);
        let contacts: Vec<usize> = (0..4)
            .map(|_| rng.random_range(0..hand.contact_candidates.len()))
            .collect();
        for term in TERMS {
            model.weights = one_hot(term);
            let mut active = 0;
            for (ci, c) in configs.iter().enumerate() {
                let mut grad = vec![0.0; n];
                let e = model.evaluate(c, &contacts, &mut scratch, Some(&mut grad));
                if e.total != 0.0 {
                    active += 1;
                }
                // Small enough that few of the energy's kinks (relu at the surface, medial planes of
                // boxes, the deepest of several links) fall within ±h of a sample.
                let h = 1e-7;
                let (error, scale, fd) = against_central_differences(&model, c, h, &grad, |c| {
                    model.evaluate(c, &contacts, &mut scratch, None).total
                });
                assert!(
                    // 1e-8: the central difference's round-off floor (ε·|E|/h) for |E| ≲ 100.
                    error <= 1e-4 * scale + 1e-8,
                    "hand '{}', term {term}, config {ci}: |analytic − fd| = {error:.3e}, |fd| = {scale:.3e}\nanalytic {grad:?}\nfd {fd:?}",
                    hand.name
                );
            }
            assert!(
                active > 0 || (term == "self_penetration" && hand.self_collision_pairs.len() < 2),
                "hand '{}': term {term} is zero at every test configuration, so the check proves nothing",
                hand.name
            );
        }
    }
}

/// The margin refinement's shortfall penalty w·(target − s*) has the gradient over H that
/// central differences give, on every hand: the margin programme's dual gradient chained
/// through the object's normal field and the hand's point Jacobians (every energy weight 0,
/// so only the penalty moves; the target above μ keeps it active wherever s* > −1).
#[test]
fn margin_shortfall_gradient_matches_finite_differences_on_every_hand() {
    let object = ObjectModel::load(&root().join("fixtures/objects/sphere.obj")).unwrap();
    let mut scratch = EnergyScratch::default();
    let term = MarginTerm {
        friction: 0.6,
        target: 1.0,
        weight: 1.0,
    };
    for hand in hands() {
        let mut model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        model.weights = no_weights();
        let n = model.coordinates();
        let configs = configurations(&model, 6);
        let model = &model;
        let mut penalty_of = |c: &HandConfig, contacts: &[usize], grad: Option<&mut [f64]>| {
            let mut zero = vec![0.0; n];
            model.evaluate(c, contacts, &mut scratch, Some(&mut zero));
            let mut grad = grad;
            if let Some(g) = grad.as_deref_mut() {
                g.copy_from_slice(&zero);
            }
            model.margin_shortfall(c, contacts, &term, &mut scratch, grad)
        };
        let mut rng = chain_rng(9, 1);
        let mut active = 0;
        for (ci, c) in configs.iter().enumerate() {
            let contacts: Vec<usize> = (0..4)
                .map(|_| rng.random_range(0..hand.contact_candidates.len()))
                .collect();
            let mut grad = vec![0.0; n];
            let (margin, _) = penalty_of(c, &contacts, Some(&mut grad));
            if margin.is_nan() || margin <= -0.9 {
                continue;
            }
            active += 1;
            let h = 1e-6;
            let (error, scale, fd) = against_central_differences(model, c, h, &grad, |c| {
                penalty_of(c, &contacts, None).1
            });
            assert!(
                // s* is solved to about 1e-9, so the differences carry ~1e-9/h of noise.
                error <= 2e-3 * scale + 1e-2,
                "hand '{}', config {ci}: |analytic − fd| = {error:.3e}, |fd| = {scale:.3e}\nanalytic {grad:?}\nfd {fd:?}",
                hand.name
            );
        }
        assert!(
            active >= 2,
            "hand '{}': only {active} configurations with s* > −1",
            hand.name
        );
    }
}

/// The pruned object-sample penetration (grid cells, link bounding capsules, link boxes)
/// equals a scan of every object sample against every link: hands loaded without
/// penetration keypoints, so the term holds only the object samples' depths in the hand.
#[test]
fn pruned_penetration_equals_a_brute_force_scan() {
    let object = ObjectModel::load(&root().join("fixtures/objects/mug.obj")).unwrap();
    let opts = HandLoadOptions {
        keypoints_per_link: 0,
        ..HandLoadOptions::default()
    };
    let mut scratch = EnergyScratch::default();
    let mut poses = Vec::new();
    let mut checked = 0;
    for hand in hands_with(&opts) {
        let mut model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        model.weights = one_hot("penetration");
        for config in configurations(&model, 8) {
            let pruned = model.evaluate(&config, &[], &mut scratch, None).penetration;
            hand.forward_kinematics(&config.root_pose(), &config.q, &mut poses)
                .unwrap();
            let brute: f64 = model
                .object_samples()
                .iter()
                .map(|s| {
                    (0..hand.links.len())
                        .filter_map(|l| hand.link_signed_distance(l, &(poses[l].inverse() * s)))
                        .map(|sd| -sd)
                        .fold(0.0, f64::max)
                })
                .sum();
            assert!(
                (pruned - brute).abs() <= 1e-9 * brute.max(1e-6),
                "{}: pruned {pruned} vs brute force {brute}",
                hand.name
            );
            checked += usize::from(brute > 0.0);
        }
    }
    assert!(
        checked > 4,
        "too few penetrating configurations ({checked})"
    );
}

/// A scratch that carries sample lists from earlier evaluations (of nearby configurations,
/// and of another model in between) gives bit-identical energies and gradients to a fresh
/// one: the kept lists are an optimisation, never an approximation.
#[test]
fn kept_sample_lists_give_bit_identical_energies() {
    let mug = ObjectModel::load(&root().join("fixtures/objects/mug.obj")).unwrap();
    let sphere = ObjectModel::load(&root().join("fixtures/objects/sphere.obj")).unwrap();
    let mut kept = EnergyScratch::default();
    let mut penetrating = 0;
    for hand in hands() {
        let mug_model = EnergyModel::new(&hand, &mug, &EnergyParams::default()).unwrap();
        let sphere_model = EnergyModel::new(&hand, &sphere, &EnergyParams::default()).unwrap();
        let n = mug_model.coordinates();
        for (i, start) in configurations(&mug_model, 3).into_iter().enumerate() {
            let mut config = start;
            let mut rng = chain_rng(23, i);
            for step in 0..40 {
                // Sampler-sized moves (about a millimetre, a few milliradians), now and then
                // a larger one.
                let size = if step % 10 == 9 { 0.01 } else { 0.001 };
                let delta: Vec<f64> = (0..n)
                    .map(|_| size * (2.0 * rng.random::<f64>() - 1.0))
                    .collect();
                config.step(&delta);
                mug_model.space.project(&mut config.q);
                let model = if step % 7 == 6 {
                    &sphere_model
                } else {
                    &mug_model
                };
                let (mut grad_kept, mut grad_fresh) = (vec![0.0; n], vec![0.0; n]);
                let with_kept = model.evaluate(&config, &[], &mut kept, Some(&mut grad_kept));
                let fresh = model.evaluate(
                    &config,
                    &[],
                    &mut EnergyScratch::default(),
                    Some(&mut grad_fresh),
                );
                assert_eq!(with_kept, fresh, "{} step {step}", hand.name);
                assert_eq!(grad_kept, grad_fresh, "{} step {step}", hand.name);
                penetrating += usize::from(fresh.penetration > 0.0);
            }
        }
    }
    assert!(
        penetrating > 20,
        "too few penetrating steps ({penetrating})"
    );
}

/// A contact switch's evaluation (force closure and distance only, the rest reused from the
/// configuration's full evaluation with other contacts) equals a full evaluation bit for bit.
#[test]
fn contact_switch_evaluation_equals_a_full_evaluation() {
    let object = ObjectModel::load(&root().join("fixtures/objects/mug.obj")).unwrap();
    let mut scratch = EnergyScratch::default();
    let mut checked = 0;
    for hand in hands() {
        let model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let n = model.coordinates();
        let candidates = hand.contact_candidates.len();
        for (i, config) in configurations(&model, 4).into_iter().enumerate() {
            let before: Vec<usize> = (0..4).map(|k| (i * 7 + k * 13) % candidates).collect();
            let mut after = before.clone();
            after[i % 4] = (before[i % 4] + 5) % candidates;
            let mut grad = vec![0.0; n];
            model.evaluate(&config, &before, &mut scratch, Some(&mut grad));
            let part = scratch.configuration_terms().clone();
            let (mut switched_grad, mut full_grad) = (vec![0.0; n], vec![0.0; n]);
            let switched = model.evaluate_contacts_of(
                &config,
                &after,
                &part,
                &mut scratch,
                Some(&mut switched_grad),
            );
            let full = model.evaluate(&config, &after, &mut scratch, Some(&mut full_grad));
            assert_eq!(switched, full, "{}", hand.name);
            assert_eq!(switched_grad, full_grad, "{}", hand.name);
            checked += usize::from(full.penetration > 0.0 && full.force_closure > 0.0);
        }
    }
    assert!(
        checked > 3,
        "too few configurations with every term active ({checked})"
    );
}
