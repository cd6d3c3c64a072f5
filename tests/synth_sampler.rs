//! Synthesis runs end to end (small, fast settings): determinism across thread counts,
//! the sampler lowering the energy, grasp-type restrictions, cancellation, progress, and
//! clear errors for bad requests.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use holdfast::ErrorKind;
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::math::from_parry_point;
use holdfast::mesh::{ObjectModel, RawMesh};
use holdfast::synth::{SynthOutput, SynthParams, synthesize, synthesize_chains};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn three_finger(opts: &HandLoadOptions) -> HandModel {
    HandModel::load(root().join("fixtures/hands/three_finger.urdf"), opts).unwrap()
}

fn sphere() -> ObjectModel {
    ObjectModel::load(&root().join("fixtures/objects/sphere.obj")).unwrap()
}

fn small(count: usize, steps: usize) -> SynthParams {
    let mut p = SynthParams {
        count,
        seed: 3,
        ..SynthParams::default()
    };
    p.sampler.steps = steps;
    p.sampler.refine_steps = steps / 4;
    p.energy.object_samples = 300;
    p
}

fn run(hand: &HandModel, object: &ObjectModel, params: &SynthParams) -> SynthOutput {
    synthesize(hand, object, params, &|_, _| {}, &AtomicBool::new(false)).unwrap()
}

#[test]
fn same_seed_gives_identical_grasps_with_one_and_two_threads() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    // Two annealing attempts per grasp: the kept one must not depend on the thread count.
    let mut params = small(4, 40);
    params.sampler.attempts = 2;
    let with_threads = |n: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        let out = pool.install(|| run(&hand, &object, &params));
        serde_json::to_string(&out.grasps).unwrap()
    };
    let one = with_threads(1);
    let two = with_threads(2);
    assert_eq!(one, two, "grasps differ between 1 and 2 threads");
    let other =
        serde_json::to_string(&run(&hand, &object, &SynthParams { seed: 4, ..params }).grasps)
            .unwrap();
    assert_ne!(one, other, "a different seed must give different grasps");
}

/// A job split into ranges of chains (the chunks several workers would run) and joined in
/// order gives the one-process grasps and metrics, byte for byte; a range outside the job is
/// refused by name.
#[test]
fn chains_synthesized_in_ranges_join_into_the_whole_jobs_grasps() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let params = small(7, 60);
    let whole = run(&hand, &object, &params);
    let mut grasps = Vec::new();
    let mut metrics = Vec::new();
    for chains in [0..3, 3..4, 4..7] {
        let part = synthesize_chains(
            &hand,
            &object,
            &params,
            chains.clone(),
            &|_, _| {},
            &AtomicBool::new(false),
        )
        .unwrap();
        assert_eq!(part.stats.requested, chains.len());
        grasps.extend(part.grasps);
        metrics.extend(part.metrics);
    }
    assert_eq!(
        serde_json::to_string(&grasps).unwrap(),
        serde_json::to_string(&whole.grasps).unwrap()
    );
    assert_eq!(
        serde_json::to_string(&metrics).unwrap(),
        serde_json::to_string(&whole.metrics).unwrap()
    );
    let outside = synthesize_chains(
        &hand,
        &object,
        &params,
        5..9,
        &|_, _| {},
        &AtomicBool::new(false),
    )
    .unwrap_err();
    assert_eq!(outside.kind, ErrorKind::InvalidArgument);
    assert!(outside.message.contains("5..9"), "{}", outside.message);
}

#[test]
fn sampling_lowers_the_energy_and_records_are_complete() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let mean_total = |out: &SynthOutput| {
        out.grasps.iter().map(|g| g.energy["total"]).sum::<f64>() / out.grasps.len() as f64
    };
    let start = run(&hand, &object, &small(4, 0));
    let sampled = run(&hand, &object, &small(4, 200));
    assert!(
        mean_total(&sampled) < 0.5 * mean_total(&start),
        "sampling should at least halve the mean energy: {} → {}",
        mean_total(&start),
        mean_total(&sampled)
    );
    for g in &sampled.grasps {
        assert_eq!(g.contacts.len(), 4);
        assert!(g.passed_filter.is_some());
        for term in [
            "total",
            "force_closure",
            "distance",
            "penetration",
            "self_penetration",
            "joints",
            "prior",
        ] {
            assert!(
                g.energy[term].is_finite(),
                "energy term {term} missing or not finite"
            );
        }
        assert_eq!(g.joints.len(), hand.dof());
    }
    assert_eq!(sampled.metrics.len(), sampled.grasps.len());
    assert_eq!(sampled.stats.requested, 4);
}

#[test]
fn contact_links_restrict_the_contacts() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let links = ["finger_a_distal", "finger_b_distal"];
    let params = SynthParams {
        contacts: 2,
        contact_links: Some(links.iter().map(|s| s.to_string()).collect()),
        ..small(3, 60)
    };
    let out = run(&hand, &object, &params);
    for g in &out.grasps {
        for c in &g.contacts {
            assert!(links.contains(&c.link.as_str()), "contact on {}", c.link);
        }
    }
}

#[test]
fn progress_is_reported_and_cancellation_stops_the_run() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let calls = Mutex::new(Vec::new());
    let out = synthesize(
        &hand,
        &object,
        &small(3, 10),
        &|done, total| calls.lock().unwrap().push((done, total)),
        &AtomicBool::new(false),
    )
    .unwrap();
    let mut calls = calls.into_inner().unwrap();
    calls.sort();
    assert_eq!(calls, vec![(1, 3), (2, 3), (3, 3)]);
    assert!(!out.stats.cancelled);
    let cancelled = synthesize(
        &hand,
        &object,
        &small(3, 10),
        &|_, _| {},
        &AtomicBool::new(true),
    )
    .unwrap();
    assert!(cancelled.stats.cancelled);
    assert!(cancelled.grasps.is_empty());
}

#[test]
fn bad_requests_get_clear_errors() {
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let fail = |params: &SynthParams, hand: &HandModel, object: &ObjectModel| {
        synthesize(hand, object, params, &|_, _| {}, &AtomicBool::new(false)).unwrap_err()
    };
    let e = fail(&small(0, 10), &hand, &object);
    assert!(
        e.message.contains("count must be at least 1"),
        "{}",
        e.message
    );
    let e = fail(&small(10_000_000, 10), &hand, &object);
    assert!(e.message.contains("exceeds the maximum"), "{}", e.message);
    let e = fail(
        &SynthParams {
            contacts: 0,
            ..small(2, 10)
        },
        &hand,
        &object,
    );
    assert!(
        e.message.contains("contacts must be at least 1"),
        "{}",
        e.message
    );
    let e = fail(
        &SynthParams {
            contact_links: Some(vec!["no_such_link".into()]),
            ..small(2, 10)
        },
        &hand,
        &object,
    );
    assert!(e.message.contains("no_such_link"), "{}", e.message);
    let e = fail(
        &SynthParams {
            contact_candidates: Some(vec![0, 99_999]),
            ..small(2, 10)
        },
        &hand,
        &object,
    );
    assert!(e.message.contains("99999"), "{}", e.message);

    let bare = three_finger(&HandLoadOptions {
        candidates_per_link: 0,
        ..HandLoadOptions::default()
    });
    let e = fail(&small(2, 10), &bare, &object);
    assert_eq!(e.kind, ErrorKind::InvalidHand);
    assert!(e.message.contains("no contact candidates"), "{}", e.message);

    // The sphere in millimetres: 1000× too large for the hand.
    let mesh = object.trimesh();
    let huge = ObjectModel::from_raw(&RawMesh {
        vertices: mesh
            .vertices()
            .iter()
            .map(|v| from_parry_point(*v * 1000.0))
            .collect(),
        triangles: mesh.indices().to_vec(),
    })
    .unwrap();
    let e = fail(&small(2, 10), &hand, &huge);
    assert!(e.message.contains("wrong unit"), "{}", e.message);

    let mut no_attempts = small(2, 10);
    no_attempts.sampler.attempts = 0;
    let e = fail(&no_attempts, &hand, &object);
    assert!(e.message.contains("sampler.attempts"), "{}", e.message);

    let bad_json = serde_json::from_str::<SynthParams>(r#"{"count": 3, "stepz": 5}"#);
    assert!(bad_json.is_err(), "unknown fields are refused");
    let ok: SynthParams = serde_json::from_str(r#"{"count": 3, "sampler": {"steps": 7}}"#).unwrap();
    assert_eq!((ok.count, ok.sampler.steps, ok.contacts), (3, 7, 4));
}

#[test]
fn restarts_rerun_only_grasps_that_failed_the_filter() {
    // A restart continues the chain's own random stream, so a grasp that passed on its first
    // run is byte-identical with and without restarts, and only grasps that failed are rerun.
    let hand = three_finger(&HandLoadOptions::default());
    let object = sphere();
    let mut once = small(6, 300);
    once.sampler.restarts = 0;
    let mut twice = once.clone();
    twice.sampler.restarts = 1;
    let (first, second) = (run(&hand, &object, &once), run(&hand, &object, &twice));
    let mut rerun = 0;
    for (i, (a, b)) in first.grasps.iter().zip(&second.grasps).enumerate() {
        assert_eq!(first.metrics[i].runs, 1);
        if a.passed_filter == Some(true) {
            assert_eq!(second.metrics[i].runs, 1, "grasp {i} passed but was rerun");
            assert_eq!(
                serde_json::to_string(a).unwrap(),
                serde_json::to_string(b).unwrap()
            );
        } else {
            assert_eq!(
                second.metrics[i].runs, 2,
                "grasp {i} failed but was not rerun"
            );
            rerun += 1;
        }
    }
    assert!(
        rerun > 0,
        "no grasp failed its first run: the test shows nothing"
    );
    assert!(second.stats.passed_filter >= first.stats.passed_filter);
}
