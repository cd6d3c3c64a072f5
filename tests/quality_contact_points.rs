//! Force-closure contact points on the fixture sphere and box: k = 3 and 4 give force-closure
//! sets at μ = 0.6 with every point on the surface, deterministically from the seed.

use std::path::PathBuf;

use holdfast::ErrorKind;
use holdfast::mesh::ObjectModel;
use holdfast::quality::{
    Contact, ContactPointsParams, QualityParams, WrenchScaling, evaluate_contacts,
    force_closure_contact_points,
};
use nalgebra::{Point3, Vector3};

fn fixture(name: &str) -> ObjectModel {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/objects")
        .join(name);
    ObjectModel::load(&path).unwrap()
}

fn check_force_closure_points(name: &str) {
    let object = fixture(name);
    let params = ContactPointsParams::default();
    for count in [3, 4] {
        let result = force_closure_contact_points(&object, count, 1, &params).unwrap();
        assert_eq!(result.contacts.len(), count);
        let q = &result.quality;
        assert!(
            q.force_closure && q.margin > 0.0,
            "{name}, k = {count}: {result:#?}"
        );
        assert!(result.max_surface_distance < 1e-4, "{name}, k = {count}");
        for c in &result.contacts {
            let p = Point3::from(c.point);
            assert!(object.signed_distance(&p).abs() < 1e-4);
            // The normal points into the object: a short step along it goes inside.
            let inside = p + Vector3::from(c.normal) * 1e-3;
            assert!(object.signed_distance(&inside) < 0.0, "{name}: {c:?}");
            assert!((Vector3::from(c.normal).norm() - 1.0).abs() < 1e-9);
        }
        // The reported metrics are those of the returned contacts.
        let contacts: Vec<_> = result
            .contacts
            .iter()
            .map(|c| Contact {
                point: Point3::from(c.point),
                normal: Vector3::from(c.normal),
            })
            .collect();
        let again = evaluate_contacts(
            &contacts,
            &QualityParams {
                mu: params.mu,
                scaling: WrenchScaling {
                    torque_origin: object.center_of_mass(),
                    characteristic_length: object.characteristic_length(),
                },
                ..QualityParams::default()
            },
        )
        .unwrap();
        assert!((again.margin - q.margin).abs() < 1e-9);
        // Same seed, same answer.
        let repeat = force_closure_contact_points(&object, count, 1, &params).unwrap();
        assert_eq!(repeat, result);
    }
}

#[test]
fn sphere_contact_points_are_force_closure() {
    check_force_closure_points("sphere.obj");
}

#[test]
fn box_contact_points_are_force_closure() {
    check_force_closure_points("box.stl");
}

#[test]
fn non_convex_fixtures_reach_closure_too() {
    // A mug (handle, open cavity) and a torus: concave regions and a hole must not trap the
    // search or the projection.
    for name in ["mug.obj", "torus.stl"] {
        let object = fixture(name);
        let result =
            force_closure_contact_points(&object, 4, 2, &ContactPointsParams::default()).unwrap();
        assert!(result.quality.force_closure, "{name}: {result:#?}");
        assert!(result.max_surface_distance < 1e-4);
    }
}

#[test]
fn descent_lowers_the_estimate_of_the_best_start() {
    // One restart and one iteration against the same start and many iterations.
    let object = fixture("sphere.obj");
    let short = ContactPointsParams {
        restarts: 1,
        iterations: 1,
        ..ContactPointsParams::default()
    };
    let long = ContactPointsParams {
        iterations: 200,
        ..short
    };
    let start = force_closure_contact_points(&object, 3, 4, &short).unwrap();
    let end = force_closure_contact_points(&object, 3, 4, &long).unwrap();
    assert!(end.quality.fc_estimate < start.quality.fc_estimate);
    // Facet normals of the 5120-face sphere deviate from radial by up to ~2°, which bounds how
    // far |Σ n|² can fall; the descent must still cut the estimate several-fold.
    assert!(
        end.quality.fc_estimate < 0.2 * start.quality.fc_estimate,
        "{} -> {}",
        start.quality.fc_estimate,
        end.quality.fc_estimate
    );
}

#[test]
fn invalid_settings_are_errors() {
    let object = fixture("sphere.obj");
    let err =
        force_closure_contact_points(&object, 0, 1, &ContactPointsParams::default()).unwrap_err();
    assert_eq!(err.kind, ErrorKind::InvalidArgument);
    assert!(err.message.contains("count"));
    let err = force_closure_contact_points(
        &object,
        3,
        1,
        &ContactPointsParams {
            mu: -1.0,
            ..ContactPointsParams::default()
        },
    )
    .unwrap_err();
    assert!(err.message.contains("friction coefficient"));
}
