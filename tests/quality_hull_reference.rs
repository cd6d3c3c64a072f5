//! The Ferrari–Canny ε and hull volume of 1 000 random contact sets against the values Qhull
//! gave them (`fixtures/quality/q1_reference.json`, written by `examples/q1_reference.rs`).

use holdfast::quality::{Contact, WrenchScaling, ferrari_canny};
use nalgebra::{Point3, Vector3};
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    sets: Vec<ReferenceSet>,
}

#[derive(Deserialize)]
struct ReferenceSet {
    kind: String,
    mu: f64,
    edges: usize,
    length: f64,
    origin: [f64; 3],
    contacts: Vec<[f64; 6]>,
    epsilon: f64,
    volume: f64,
}

/// ε agrees to 1e-9 relative to the larger of |ε| and the wrenches' scale, 1 (every cone edge
/// force has unit normal part, so the wrench coordinates are of order 1 N per N): where ε is
/// near 0 (sets at the edge of closure) its relative error is not a meaningful quantity.
const EPSILON_TOLERANCE: f64 = 1e-9;

/// The volume agrees to 1e-6 relative: Qhull's joggle (and ours) moves the vertices by
/// ~1e-11 of the coordinate range, which changes the volume by ~1e-11 relative per unit of
/// thinness; the thinnest hulls here (near-duplicate and near-coplanar contacts) are ~1e-5
/// of the range thick.
const VOLUME_TOLERANCE: f64 = 1e-6;

#[test]
fn epsilon_and_volume_match_qhull_on_the_reference_sets() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/quality/q1_reference.json"
    );
    let fixture: Fixture = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(fixture.sets.len(), 1000);
    let (mut worst_epsilon, mut worst_volume) = ((0.0, 0), (0.0, 0));
    let (mut positive, mut flat) = (0, 0);
    for (index, set) in fixture.sets.iter().enumerate() {
        let contacts: Vec<Contact> = set
            .contacts
            .iter()
            .map(|c| Contact {
                point: Point3::new(c[0], c[1], c[2]),
                normal: Vector3::new(c[3], c[4], c[5]),
            })
            .collect();
        let scaling = WrenchScaling {
            torque_origin: Point3::from(set.origin),
            characteristic_length: set.length,
        };
        let q1 = ferrari_canny(&contacts, set.mu, set.edges, &scaling)
            .unwrap_or_else(|e| panic!("set {index} ({}): {e}", set.kind));
        let epsilon_error = (q1.epsilon - set.epsilon).abs() / set.epsilon.abs().max(1.0);
        assert!(
            epsilon_error <= EPSILON_TOLERANCE,
            "set {index} ({}): ε = {:e}, Qhull {:e}",
            set.kind,
            q1.epsilon,
            set.epsilon
        );
        if set.volume == 0.0 {
            // Flat hulls are decided before any hull is built, alike for both.
            assert_eq!((q1.epsilon, q1.hull_volume), (0.0, 0.0), "set {index}");
            flat += 1;
            continue;
        }
        let volume_error = (q1.hull_volume - set.volume).abs() / set.volume;
        assert!(
            volume_error <= VOLUME_TOLERANCE,
            "set {index} ({}): volume = {:e}, Qhull {:e}",
            set.kind,
            q1.hull_volume,
            set.volume
        );
        positive += usize::from(set.epsilon > 0.0);
        if epsilon_error > worst_epsilon.0 {
            worst_epsilon = (epsilon_error, index);
        }
        if volume_error > worst_volume.0 {
            worst_volume = (volume_error, index);
        }
    }
    // The sets cover both verdicts and the flat case.
    assert!(
        positive >= 200 && flat >= 20,
        "ε > 0: {positive}, flat: {flat}"
    );
    eprintln!(
        "largest ε deviation {:e} (set {}), largest volume deviation {:e} (set {}); \
         ε > 0 in {positive}, flat {flat}",
        worst_epsilon.0, worst_epsilon.1, worst_volume.0, worst_volume.1
    );
}
