//! Writes `fixtures/quality/q1_reference.json`: 1 000 deterministic random contact sets of the
//! kinds grasp synthesis scores (2–6 contacts; 8-edge cones mostly, some 4, 6 and 12; μ in
//! 0.2–1.0; closure and open sets, thin and near-degenerate ones) with the Ferrari–Canny ε and
//! hull volume Qhull gives them, with joggled input as Q1 computed them before its own hull
//! (`epsilon_qj`, `volume_qj`) and with merged facets, the exact hull's (`epsilon_qt`,
//! `volume_qt`). `tests/quality_hull_reference.rs` holds the hull to them.
//!
//! Inputs are stored, not wrenches: contacts, μ, edges, L and the torque origin are a tenth of
//! the size, and every coordinate is rounded to 1e-8 before use so that the JSON holds exactly
//! the values hulled (f64 printed round-trip exact).
//!
//! `cargo run --example q1_reference --features qhull-reference [-- OUT]` (needs libclang).

use std::fmt::Write as _;

use holdfast::quality::qhull_reference::{QhullMode, ferrari_canny};
use holdfast::quality::{Contact, WrenchScaling};
use nalgebra::{Point3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How many sets the fixture holds.
const SET_COUNT: usize = 1000;

/// One generated set: what it is, the inputs of `ferrari_canny`.
struct Case {
    kind: &'static str,
    mu: f64,
    edges: usize,
    length: f64,
    origin: [f64; 3],
    contacts: Vec<[f64; 6]>,
}

/// `x` to the nearest multiple of 1e-8, as the shortest decimal that reads back to it.
fn round8(x: f64) -> f64 {
    (x * 1e8).round() / 1e8
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if (0.1..=1.0).contains(&n) {
            return v / n;
        }
    }
}

fn tilt(rng: &mut ChaCha8Rng, size: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-size..size),
        rng.random_range(-size..size),
        rng.random_range(-size..size),
    )
}

fn contact(point: Vector3<f64>, normal: Vector3<f64>) -> [f64; 6] {
    let n = normal.normalize();
    [point.x, point.y, point.z, n.x, n.y, n.z].map(round8)
}

/// Contacts on a sphere of radius `radius`, inward normals tilted by up to `tilt_size`.
fn sphere_contacts(
    rng: &mut ChaCha8Rng,
    count: usize,
    radius: f64,
    tilt_size: f64,
) -> Vec<[f64; 6]> {
    (0..count)
        .map(|_| {
            let d = unit(rng);
            let t = tilt(rng, tilt_size);
            contact(d * radius, -d + t)
        })
        .collect()
}

fn contact_count(rng: &mut ChaCha8Rng) -> usize {
    // Synthesis scores 3–5 contacts mostly.
    match rng.random_range(0..20) {
        0 => 2,
        1..=6 => 3,
        7..=12 => 4,
        13..=16 => 5,
        _ => 6,
    }
}

fn generate(rng: &mut ChaCha8Rng) -> Case {
    let edges = match rng.random_range(0..10) {
        0 => 4,
        1 => 6,
        2 => 12,
        _ => 8,
    };
    let mut mu = round8(rng.random_range(0.2..1.0));
    let radius = round8(rng.random_range(0.02..0.1));
    let mut length = round8(radius * rng.random_range(0.8..1.5));
    let origin = if rng.random_bool(0.5) {
        [0.0; 3]
    } else {
        let o = tilt(rng, 0.1 * radius);
        [o.x, o.y, o.z].map(round8)
    };
    let pick = rng.random_range(0..100);
    let (kind, contacts) = match pick {
        0..=34 => {
            let count = contact_count(rng);
            ("sphere", sphere_contacts(rng, count, radius, 0.3))
        }
        35..=44 => {
            // An ellipsoid (a bottle, a bar): normals from the implicit gradient.
            let axes = Vector3::new(
                radius,
                radius * rng.random_range(0.3..1.0),
                radius * rng.random_range(0.5..3.0),
            );
            let count = contact_count(rng);
            let contacts = (0..count)
                .map(|_| {
                    let d = unit(rng);
                    let p = d.component_mul(&axes);
                    let gradient = p.component_div(&axes.component_mul(&axes));
                    contact(p, -gradient.normalize() + tilt(rng, 0.1))
                })
                .collect();
            ("ellipsoid", contacts)
        }
        45..=59 => {
            // A box: contacts on its faces, normals along the axes (exactly, or tilted a little),
            // so coplanar contacts and parallel normals are common.
            let half = Vector3::new(
                radius,
                radius * rng.random_range(0.3..1.0),
                radius * rng.random_range(0.5..2.0),
            );
            length = round8(half.norm());
            let exact = rng.random_bool(0.5);
            let count = contact_count(rng);
            let contacts = (0..count)
                .map(|_| {
                    let axis = rng.random_range(0..3);
                    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    let mut p = Vector3::new(
                        rng.random_range(-half.x..half.x),
                        rng.random_range(-half.y..half.y),
                        rng.random_range(-half.z..half.z),
                    ) * 0.9;
                    p[axis] = sign * half[axis];
                    let mut n = Vector3::zeros();
                    n[axis] = -sign;
                    if !exact {
                        n += tilt(rng, 0.1);
                    }
                    contact(p, n)
                })
                .collect();
            ("box", contacts)
        }
        60..=69 => {
            // Clustered on a cap (early in a synthesis chain): torque about the cap's axis is
            // weak, the hull thin, the origin mostly outside.
            let axis = unit(rng);
            let rotation = Rotation3::rotation_between(&Vector3::z(), &axis)
                .unwrap_or_else(|| Rotation3::new(Vector3::x() * std::f64::consts::PI));
            let half_angle = rng.random_range(0.05..0.6);
            let count = contact_count(rng).max(3);
            let contacts = (0..count)
                .map(|_| {
                    let polar = half_angle * rng.random_range(0.0..1.0f64).sqrt();
                    let phi = rng.random_range(0.0..std::f64::consts::TAU);
                    let d = rotation
                        * Vector3::new(
                            polar.sin() * phi.cos(),
                            polar.sin() * phi.sin(),
                            polar.cos(),
                        );
                    contact(d * radius, -d + tilt(rng, 0.1))
                })
                .collect();
            ("cap", contacts)
        }
        70..=79 => {
            // Three (or four) contacts at latitude θ with μ near tan θ: the polyhedral cones
            // reach closure near μ cos(π/edges) = tan θ, so ε is near 0 of either sign.
            mu = round8(rng.random_range(0.25..0.95));
            let theta = (mu / (std::f64::consts::PI / edges as f64).cos()).atan()
                * rng.random_range(0.97..1.03);
            let rotation = Rotation3::new(tilt(rng, std::f64::consts::PI));
            let jitter = if rng.random_bool(0.5) { 1e-9 } else { 0.02 };
            let mut contacts: Vec<_> = (0..3)
                .map(|k| {
                    let phi = std::f64::consts::TAU * k as f64 / 3.0;
                    let d = rotation
                        * (Vector3::new(
                            theta.cos() * phi.cos(),
                            theta.cos() * phi.sin(),
                            theta.sin(),
                        ) + tilt(rng, jitter))
                        .normalize();
                    contact(d * radius, -d)
                })
                .collect();
            if rng.random_bool(0.3) {
                let d = rotation * -Vector3::z();
                contacts.push(contact(d * radius, -d + tilt(rng, 0.05)));
            }
            ("latitude", contacts)
        }
        80..=87 => {
            // A contact doubled within 1e-6 to 1e-3 of the radius (two fingertips on one spot):
            // nearly coincident cone planes.
            let count = contact_count(rng).max(3);
            let mut contacts = sphere_contacts(rng, count - 1, radius, 0.3);
            let source = contacts[rng.random_range(0..contacts.len())];
            let offset = 10f64.powf(rng.random_range(-6.0..-3.0));
            let p = Vector3::new(source[0], source[1], source[2]) + tilt(rng, offset * radius);
            let n = Vector3::new(source[3], source[4], source[5]) + tilt(rng, offset);
            contacts.push(contact(p, n));
            ("near_duplicate", contacts)
        }
        88..=94 => {
            // Contacts within 1e-6 to 1e-2 of the radius of a great circle, normals within as
            // much of its plane.
            let axis = unit(rng);
            let spread = 10f64.powf(rng.random_range(-6.0..-2.0));
            let count = contact_count(rng).max(3);
            let contacts = (0..count)
                .map(|_| {
                    let d = unit(rng);
                    let d = (d - axis * d.dot(&axis) + tilt(rng, spread)).normalize();
                    contact(d * radius, -d + axis * rng.random_range(-spread..spread))
                })
                .collect();
            ("near_coplanar", contacts)
        }
        _ => {
            // Two contacts (never closure; the hull is flat in 6-D) or coincident points.
            if rng.random_bool(0.5) {
                ("two_contacts", sphere_contacts(rng, 2, radius, 0.3))
            } else {
                let p = unit(rng) * radius;
                let count = contact_count(rng).max(3);
                let contacts = (0..count)
                    .map(|_| contact(p, -p + tilt(rng, 0.5)))
                    .collect();
                ("coincident", contacts)
            }
        }
    };
    Case {
        kind,
        mu,
        edges,
        length,
        origin,
        contacts,
    }
}

fn main() {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixtures/quality/q1_reference.json".to_owned());
    let mut rng = ChaCha8Rng::seed_from_u64(0x51_2021);
    let mut json = String::from(
        "{\"description\": \"Ferrari-Canny epsilon and 6-D hull volume from Qhull 2020.2 (qhull \
         crate 0.4) of 1000 random contact sets, with joggled input (QJ, as Q1 before its own hull) \
         and merged facets (Qt, the exact hull's); written by examples/q1_reference.rs\
         . contacts: [px, py, pz, nx, ny, nz] (m, normals into the object); length: L (m); \
         origin: torque origin (m).\",\n\"sets\": [\n",
    );
    let (mut positive, mut flat) = (0, 0);
    for index in 0..SET_COUNT {
        let case = generate(&mut rng);
        let contacts: Vec<Contact> = case
            .contacts
            .iter()
            .map(|c| Contact {
                point: Point3::new(c[0], c[1], c[2]),
                normal: Vector3::new(c[3], c[4], c[5]),
            })
            .collect();
        let scaling = WrenchScaling {
            torque_origin: Point3::from(case.origin),
            characteristic_length: case.length,
        };
        let qhull = |mode| {
            ferrari_canny(&contacts, case.mu, case.edges, &scaling, mode)
                .unwrap_or_else(|e| panic!("set {index}: {e}"))
        };
        let (q1, exact) = (qhull(QhullMode::Joggled), qhull(QhullMode::Merged));
        positive += usize::from(q1.epsilon > 0.0);
        flat += usize::from(q1.hull_volume == 0.0);
        let record = serde_json::json!({
            "kind": case.kind,
            "mu": case.mu,
            "edges": case.edges,
            "length": case.length,
            "origin": case.origin,
            "contacts": case.contacts,
            "epsilon_qj": q1.epsilon,
            "volume_qj": q1.hull_volume,
            "epsilon_qt": exact.epsilon,
            "volume_qt": exact.hull_volume,
        });
        let separator = if index + 1 == SET_COUNT { "" } else { "," };
        writeln!(json, "{record}{separator}").unwrap();
    }
    json.push_str("]}\n");
    std::fs::create_dir_all(std::path::Path::new(&out).parent().unwrap()).unwrap();
    std::fs::write(&out, json).unwrap();
    eprintln!("{SET_COUNT} sets to {out}: ε > 0 in {positive}, flat (volume 0) in {flat}");
}
