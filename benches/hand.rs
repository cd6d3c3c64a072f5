//! Hand kinematics benchmarks on the shared Shadow hand: forward kinematics (target ≤ 3 µs)
//! and the Jacobians of all contact candidates.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::hand::{HandLoadOptions, HandModel};
use nalgebra::{DMatrix, Isometry3, Vector3};

fn shadow() -> Option<HandModel> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/hands/shadow_dexgraspnet/shadow_hand_wrist_free.xml");
    if !path.exists() {
        eprintln!("note: {} absent; hand benchmarks skipped", path.display());
        return None;
    }
    Some(HandModel::load(&path, &HandLoadOptions::default()).expect("Shadow hand loads"))
}

fn bench_hand(c: &mut Criterion) {
    let Some(hand) = shadow() else {
        return;
    };
    let root = Isometry3::new(Vector3::new(0.1, 0.0, 0.2), Vector3::new(0.3, -0.2, 0.1));
    let q: Vec<f64> = hand
        .joint_limits()
        .iter()
        .map(|[lo, hi]| 0.5 * (lo + hi))
        .collect();

    let mut poses = Vec::with_capacity(hand.links.len());
    c.bench_function("shadow forward_kinematics", |b| {
        b.iter(|| {
            hand.forward_kinematics(black_box(&root), black_box(&q), &mut poses)
                .unwrap();
            black_box(&poses);
        })
    });

    let mut state = hand.new_state();
    c.bench_function("shadow update_state (FK + joint axes)", |b| {
        b.iter(|| {
            hand.update_state(black_box(&root), black_box(&q), &mut state)
                .unwrap();
        })
    });

    hand.update_state(&root, &q, &mut state).unwrap();
    let mut jac = DMatrix::zeros(0, 0);
    let name = format!(
        "shadow jacobians of all {} contact candidates",
        hand.contact_candidates.len()
    );
    c.bench_function(&name, |b| {
        b.iter(|| {
            let points = hand.contact_candidates.iter().map(|c| (c.link, c.point));
            hand.point_jacobians(black_box(&state), points, &mut jac);
            black_box(&jac);
        })
    });

    // The sparse path synthesis uses: Σ Jᵢᵀ fᵢ over all candidates, no matrix formed.
    let worlds: Vec<_> = hand
        .contact_candidates
        .iter()
        .map(|c| state.link_poses[c.link] * c.point)
        .collect();
    let force = Vector3::new(0.1, -0.2, 0.3);
    let mut grad = vec![0.0; hand.jacobian_cols()];
    let name = format!(
        "shadow J^T f summed over all {} contact candidates",
        hand.contact_candidates.len()
    );
    c.bench_function(&name, |b| {
        b.iter(|| {
            grad.fill(0.0);
            for (c, w) in hand.contact_candidates.iter().zip(&worlds) {
                hand.add_jacobian_transpose(&state, c.link, w, black_box(&force), &mut grad);
            }
            black_box(&grad);
        })
    });
}

criterion_group!(benches, bench_hand);
criterion_main!(benches);
