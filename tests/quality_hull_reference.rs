//! The Ferrari–Canny ε and hull volume of 1 000 random contact sets against the values Qhull
//! gave them (`fixtures/quality/q1_reference.json`, written by `examples/q1_reference.rs`):
//! with merged facets (`Qt`, the exact hull's facets) and with joggled input (`QJ`, as Q1
//! computed them before its own hull).
//!
//! Where the origin is outside the hull, Qhull's joggled hull has facets that the joggle alone
//! tilted across the exact hull's ridges, and they can set ε: in 140 of these sets its ε is not
//! the exact hull's, and another joggle (`QJ1e-9`) gives yet other values in 206. Those values
//! cannot be reproduced; ours are held to the exact ones there, and to the joggled ones
//! everywhere else (in particular wherever ε > 0, where tilted facets cannot set ε).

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
    epsilon_qj: f64,
    volume_qj: f64,
    epsilon_qt: f64,
    volume_qt: f64,
}

/// ε agrees to 1e-9 relative to the larger of |ε| and the wrenches' scale, 1 (every cone edge
/// force has unit normal part, so the wrench coordinates are of order 1 N per N): where ε is
/// near 0 (sets at the edge of closure) its relative error means nothing.
const EPSILON_TOLERANCE: f64 = 1e-9;

/// The volume agrees with the exact hull's to 1e-9 relative.
const VOLUME_TOLERANCE: f64 = 1e-9;

fn epsilon_error(ours: f64, reference: f64) -> f64 {
    (ours - reference).abs() / reference.abs().max(1.0)
}

#[test]
fn epsilon_and_volume_match_qhull_on_the_reference_sets() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/quality/q1_reference.json"
    );
    let fixture: Fixture = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(fixture.sets.len(), 1000);
    // Largest deviations of ε: from Qt; from QJ where QJ is Qt's; from QJ where ε > 0. Then of the volume, from Qt and from QJ.
    let mut worst = [0.0_f64; 5];
    let (mut closure, mut flat, mut joggle_stable, mut as_joggled) = (0, 0, 0, 0);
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
        let context = format!(
            "set {index} ({}): ours {q1:?}, Qt ({:e}, {:e}), QJ ({:e}, {:e})",
            set.kind, set.epsilon_qt, set.volume_qt, set.epsilon_qj, set.volume_qj
        );
        if set.volume_qt == 0.0 {
            // Flat hulls are decided before any hull is built, alike for all three.
            assert_eq!(set.volume_qj, 0.0, "{context}");
            assert_eq!((q1.epsilon, q1.hull_volume), (0.0, 0.0), "{context}");
            flat += 1;
            as_joggled += 1;
            continue;
        }

        let from_exact = epsilon_error(q1.epsilon, set.epsilon_qt);
        assert!(from_exact <= EPSILON_TOLERANCE, "{context}");
        worst[0] = worst[0].max(from_exact);
        // No farther from the joggled ε than the exact hull's ε is.
        let joggle_error = epsilon_error(set.epsilon_qt, set.epsilon_qj);
        let from_joggled = epsilon_error(q1.epsilon, set.epsilon_qj);
        assert!(
            from_joggled <= joggle_error + EPSILON_TOLERANCE,
            "{context}"
        );
        as_joggled += usize::from(from_joggled <= EPSILON_TOLERANCE);
        // Where QJ is Qt's to a tenth of the tolerance (elsewhere the joggle moved it by as
        // much as the tolerance itself, near-degenerate sets with the origin outside):
        if joggle_error <= 0.1 * EPSILON_TOLERANCE {
            assert!(from_joggled <= EPSILON_TOLERANCE, "{context}");
            worst[1] = worst[1].max(from_joggled);
            joggle_stable += 1;
        }
        if set.epsilon_qj > 0.0 {
            // Closure: tilted facets cannot set ε, and the joggled ε is the exact one.
            assert!(from_joggled <= EPSILON_TOLERANCE, "{context}");
            worst[2] = worst[2].max(from_joggled);
            closure += 1;
        }

        let volume_from_exact = (q1.hull_volume - set.volume_qt).abs() / set.volume_qt;
        assert!(volume_from_exact <= VOLUME_TOLERANCE, "{context}");
        // Qhull's joggle moves the volume by up to ~1e-3 relative on the thinnest hulls
        // (near-duplicate contacts); ours is no farther from it than the exact volume is.
        let volume_joggle_error = (set.volume_qt - set.volume_qj).abs() / set.volume_qt;
        let volume_from_joggled = (q1.hull_volume - set.volume_qj).abs() / set.volume_qt;
        assert!(
            volume_from_joggled <= volume_joggle_error + VOLUME_TOLERANCE,
            "{context}"
        );
        worst[3] = worst[3].max(volume_from_exact);
        worst[4] = worst[4].max(volume_from_joggled);
    }
    // The sets cover both verdicts and the flat case, and the joggled ε is the exact one in
    // most of them (918 hulls − 140).
    assert!(
        closure >= 400 && flat >= 50,
        "ε > 0: {closure}, flat: {flat}"
    );
    assert!(joggle_stable >= 600, "QJ as Qt in {joggle_stable}");
    eprintln!(
        "{} hulls, {flat} flat. ε: largest deviation {:e} from Qt; from QJ {:e} in the \
         {joggle_stable} where QJ is Qt's, {:e} in the {closure} with ε > 0; within the \
         tolerance of QJ in {as_joggled} of {}. Volume: {:e} from Qt, {:e} from QJ",
        fixture.sets.len() - flat,
        worst[0],
        worst[1],
        worst[2],
        fixture.sets.len(),
        worst[3],
        worst[4]
    );
}
