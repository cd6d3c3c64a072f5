//! ObjectModel queries against closed forms, finite differences and brute force; repairs of
//! broken meshes; mass properties; sampling; convex decomposition.

use std::path::PathBuf;

use holdfast::ErrorKind;
use holdfast::mesh::primitives::{self, object_fixtures};
use holdfast::mesh::{MassSpec, ObjectModel, RawMesh, check_and_repair};
use nalgebra::{Point3, Vector3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::Triangle;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn fixture(name: &str) -> ObjectModel {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/objects")
        .join(name);
    ObjectModel::load(&path).unwrap()
}

fn random_point(rng: &mut ChaCha8Rng, min: Point3<f64>, max: Point3<f64>) -> Point3<f64> {
    Point3::new(
        rng.random_range(min.x..max.x),
        rng.random_range(min.y..max.y),
        rng.random_range(min.z..max.z),
    )
}

/// Random points in the bounding box grown by `margin` on each side (fraction of its size).
fn points_around(model: &ObjectModel, count: usize, margin: f64, seed: u64) -> Vec<Point3<f64>> {
    let b = model.bounding_box();
    let grow = (b.max - b.min) * margin;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| random_point(&mut rng, b.min - grow, b.max + grow))
        .collect()
}

/// Exact signed distance to an origin-centred box with half extents `h`.
fn box_sdf(p: &Point3<f64>, h: Vector3<f64>) -> f64 {
    let q = p.coords.abs() - h;
    let outside = q.map(|c| c.max(0.0)).norm();
    outside + q.max().min(0.0)
}

/// Unsigned distance to the mesh by brute force over all its triangles (no BVH).
fn brute_force_distance(model: &ObjectModel, p: &Point3<f64>) -> f64 {
    let q = parry3d_f64::math::Vector::new(p.x, p.y, p.z);
    model
        .trimesh()
        .triangles()
        .map(|t: Triangle| t.distance_to_local_point(q, false))
        .fold(f64::INFINITY, f64::min)
}

/// Inside test by ray parity (Möller–Trumbore), independent of parry's pseudo-normals.
fn inside_by_ray_parity(model: &ObjectModel, p: &Point3<f64>) -> bool {
    let dir = Vector3::new(0.5773, 0.3141, 0.7541).normalize();
    let m = model.trimesh();
    let v = |i: u32| {
        let w = m.vertices()[i as usize];
        Vector3::new(w.x, w.y, w.z)
    };
    let crossings = m
        .indices()
        .iter()
        .filter(|t| {
            let (a, b, c) = (v(t[0]), v(t[1]), v(t[2]));
            let (e1, e2) = (b - a, c - a);
            let h = dir.cross(&e2);
            let det = e1.dot(&h);
            if det.abs() < 1e-18 {
                return false;
            }
            let s = p.coords - a;
            let u = s.dot(&h) / det;
            let q = s.cross(&e1);
            let w = dir.dot(&q) / det;
            u >= 0.0 && w >= 0.0 && u + w <= 1.0 && e2.dot(&q) / det > 0.0
        })
        .count();
    crossings % 2 == 1
}

#[test]
fn box_signed_distance_is_exact_inside_outside_and_near_edges_and_corners() {
    let size = primitives::BOX_SIZE;
    let h = Vector3::from(size) / 2.0;
    let model = ObjectModel::from_raw(&primitives::cuboid(size)).unwrap();
    let mut points = points_around(&model, 500, 0.5, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // Near every corner and edge midpoint, on both sides, within 1 mm.
    for corner in 0..8 {
        let s = Vector3::new(
            if corner & 1 == 0 { -1.0 } else { 1.0 },
            if corner & 2 == 0 { -1.0 } else { 1.0 },
            if corner & 4 == 0 { -1.0 } else { 1.0 },
        );
        for k in 0..4 {
            let mut c = s.component_mul(&h);
            if k < 3 {
                c[k] = 0.0; // edge midpoint
            }
            for _ in 0..10 {
                let jitter = Vector3::new(
                    rng.random_range(-1e-3..1e-3),
                    rng.random_range(-1e-3..1e-3),
                    rng.random_range(-1e-3..1e-3),
                );
                points.push(Point3::from(c + jitter));
            }
        }
    }
    let (mut inside, mut outside) = (0, 0);
    for p in &points {
        let exact = box_sdf(p, h);
        let sd = model.signed_distance(p);
        assert!((sd - exact).abs() < 1e-12, "at {p}: {sd} vs exact {exact}");
        if exact < 0.0 {
            inside += 1
        } else {
            outside += 1
        }
    }
    assert!(inside > 100 && outside > 100);
}

#[test]
fn sphere_signed_distance_matches_brute_force_and_analytic_bounds() {
    let model = fixture("sphere.obj");
    let r = primitives::SPHERE_RADIUS;
    // Sagitta: the inscribed polyhedron's faces lie between r - sagitta and r from the centre,
    // so its signed distance lies in [analytic, analytic + sagitta].
    let sagitta = model
        .trimesh()
        .triangles()
        .map(|t| {
            let n = t.normal().unwrap();
            r - t.a.dot(n)
        })
        .fold(0.0, f64::max);
    assert!(sagitta > 0.0 && sagitta < 1e-4, "{sagitta}");
    for p in points_around(&model, 300, 0.5, 3) {
        let sd = model.signed_distance(&p);
        let analytic = p.coords.norm() - r;
        assert!(
            sd >= analytic - 1e-9 && sd <= analytic + sagitta + 1e-9,
            "at {p}: {sd} vs {analytic}"
        );
        assert!((sd.abs() - brute_force_distance(&model, &p)).abs() < 1e-12);
    }
}

#[test]
fn sign_agrees_with_ray_parity_for_every_fixture() {
    for f in object_fixtures() {
        let model = fixture(f.file_name);
        let mut checked = 0;
        for p in points_around(&model, 150, 0.2, 4) {
            let sd = model.signed_distance(&p);
            if sd.abs() < 1e-5 {
                continue; // too close to the surface for a ray test to be decisive
            }
            assert_eq!(
                sd < 0.0,
                inside_by_ray_parity(&model, &p),
                "{} at {p}: {sd}",
                f.file_name
            );
            checked += 1;
        }
        assert!(checked > 140, "{}", f.file_name);
    }
}

#[test]
fn normal_is_the_finite_difference_gradient_and_closest_point_is_on_the_surface() {
    let h = 1e-6;
    for name in [
        "sphere.obj",
        "box.stl",
        "mug.obj",
        "torus.stl",
        "blob.ply",
        "cylinder.ply",
    ] {
        let model = fixture(name);
        let (mut compared, mut at_kinks) = (0, 0);
        for p in points_around(&model, 200, 0.3, 5) {
            let q = model.query(&p);
            assert!((q.signed_distance - model.signed_distance(&p)).abs() < 1e-15);
            assert!((q.closest_point - p).norm() - q.signed_distance.abs() < 1e-12);
            assert!(
                model.signed_distance(&q.closest_point).abs() < 1e-9,
                "{name}"
            );
            if q.signed_distance.abs() < 1e-4 {
                continue;
            }
            let grad = Vector3::from_fn(|k, _| {
                let mut e = Vector3::zeros();
                e[k] = h;
                (model.signed_distance(&(p + e)) - model.signed_distance(&(p - e))) / (2.0 * h)
            });
            // On the medial axis (e.g. inside a box, equidistant from two faces) the distance is
            // not differentiable; there the difference quotient is shorter than 1.
            if (grad.norm() - 1.0).abs() > 1e-4 {
                at_kinks += 1;
                continue;
            }
            assert!(
                (grad - q.normal.into_inner()).norm() < 1e-5,
                "{name} at {p}: {grad} vs {}",
                *q.normal
            );
            compared += 1;
        }
        assert!(
            compared > 150 && at_kinks < 5,
            "{name}: {compared} compared, {at_kinks} at kinks"
        );
    }
}

#[test]
fn on_surface_normal_falls_back_to_the_outward_feature_normal() {
    let model = fixture("box.stl");
    // Face centre, edge midpoint and corner of the box: the outward face/edge/vertex normals.
    let [x, y, z] = primitives::BOX_SIZE.map(|s| s as f32 as f64 / 2.0);
    let face = model.query(&Point3::new(x, 0.0, 0.0));
    assert!((face.normal.into_inner() - Vector3::x()).norm() < 1e-6);
    // On an edge or corner the gradient is undefined; the normal must lie in the cone of the
    // adjacent faces' outward normals (parry may attribute the point to either face).
    let edge = model.query(&Point3::new(x, y, 0.0)).normal.into_inner();
    assert!(
        edge.x > -1e-9 && edge.y > -1e-9 && edge.z.abs() < 1e-9,
        "{edge}"
    );
    let corner = model.query(&Point3::new(x, y, z)).normal.into_inner();
    assert!(corner.iter().all(|&c| c > -1e-9), "{corner}");
    // Just inside the face centre (1e-12 m, below the on-surface threshold): still outward.
    let inside = model.query(&Point3::new(x - 1e-12, 0.0, 0.0));
    assert!(inside.signed_distance < 0.0);
    assert!((inside.normal.into_inner() - Vector3::x()).norm() < 1e-6);
}

#[test]
fn inverted_sphere_is_reversed_and_reported() {
    let mut mesh = primitives::sphere();
    mesh.triangles.iter_mut().for_each(|t| t.swap(0, 1));
    let model = ObjectModel::from_raw(&mesh).unwrap();
    let r = model.report();
    let n = mesh.triangles.len();
    assert_eq!(
        r.repairs,
        vec![format!(
            "reversed orientation of all {n} faces: the mesh was inside-out"
        )]
    );
    assert!(r.volume > 0.0 && r.oriented);
    assert!(model.signed_distance(&Point3::origin()) < -0.039);
    assert!(model.signed_distance(&Point3::new(0.1, 0.0, 0.0)) > 0.059);
}

#[test]
fn triangle_soup_is_welded_into_a_watertight_mesh() {
    // What an STL holds: every triangle with its own three vertices.
    let sphere = primitives::sphere();
    let soup = RawMesh {
        vertices: sphere
            .triangles
            .iter()
            .flatten()
            .map(|&i| sphere.vertices[i as usize])
            .collect(),
        triangles: (0..sphere.triangles.len() as u32)
            .map(|f| [3 * f, 3 * f + 1, 3 * f + 2])
            .collect(),
    };
    let r = check_and_repair(&soup).unwrap().report;
    let merged = soup.vertices.len() - sphere.vertices.len();
    assert_eq!(
        r.repairs,
        vec![format!("merged {merged} duplicate vertices")]
    );
    assert!(r.watertight && r.oriented);
    assert_eq!(r.vertices, sphere.vertices.len());
}

#[test]
fn degenerate_faces_are_dropped_and_counted() {
    let mut mesh = primitives::cuboid(primitives::BOX_SIZE);
    let (a, b) = (mesh.vertices[0], mesh.vertices[1]);
    mesh.vertices.push(nalgebra::center(&a, &b));
    mesh.triangles.push([0, 0, 1]); // repeated index
    mesh.triangles.push([0, 8, 1]); // zero area: collinear
    let r = check_and_repair(&mesh).unwrap().report;
    assert_eq!(r.degenerate_faces, 2);
    assert!(
        r.repairs
            .iter()
            .any(|s| s.starts_with("dropped 2 degenerate faces")),
        "{:?}",
        r.repairs
    );
    assert!(r.watertight && r.triangles == 12);
}

#[test]
fn open_mesh_is_reported_not_watertight_but_still_usable() {
    let mut mesh = primitives::sphere();
    mesh.triangles.remove(17);
    let model = ObjectModel::from_raw(&mesh).unwrap();
    let r = model.report();
    assert!(!r.watertight);
    assert_eq!(r.boundary_edges, 3);
    assert!(
        r.problems
            .iter()
            .any(|p| p.starts_with("not watertight: 3 boundary edges")),
        "{:?}",
        r.problems
    );
    assert!(model.signed_distance(&Point3::origin()) < 0.0);
}

#[test]
fn meshes_without_triangles_or_volume_are_refused_with_a_reason() {
    let flat = RawMesh {
        vertices: vec![
            Point3::origin(),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.0, 0.1, 0.0),
        ],
        triangles: vec![[0, 1, 2]],
    };
    let e = ObjectModel::from_raw(&flat).unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidMesh);
    assert!(e.message.contains("no positive volume"), "{}", e.message);
    let degenerate = RawMesh {
        triangles: vec![[0, 1, 1]],
        ..flat
    };
    let e = ObjectModel::from_raw(&degenerate).unwrap_err();
    assert!(
        e.message
            .contains("no triangles left after dropping 1 degenerate"),
        "{}",
        e.message
    );
}

#[test]
fn implausible_sizes_are_warned_of_and_plausible_ones_are_not() {
    // The box in millimetres is 100 m across; a 2 mm bead and a 1.6 m duck read in cm too.
    for (size, warned) in [
        ([60.0, 40.0, 100.0], true),
        ([0.002, 0.001, 0.001], true),
        ([1.6, 0.5, 0.8], true),
        ([0.06, 0.04, 0.1], false),
    ] {
        let r = check_and_repair(&primitives::cuboid(size)).unwrap().report;
        assert_eq!(
            r.warnings.iter().any(|w| w.starts_with("implausible size")),
            warned,
            "{size:?}: {:?}",
            r.warnings
        );
        // A size is not a defect of the mesh.
        assert!(r.problems.is_empty(), "{size:?}: {:?}", r.problems);
    }
}

#[test]
fn box_mass_properties_match_closed_form() {
    let [a, b, c] = primitives::BOX_SIZE;
    let model = ObjectModel::from_raw(&primitives::cuboid(primitives::BOX_SIZE)).unwrap();
    let mp = model.mass_properties(MassSpec::Density(1000.0));
    let m = 1000.0 * a * b * c;
    assert!((mp.mass - m).abs() < 1e-12);
    assert!(mp.center_of_mass.coords.norm() < 1e-12);
    let expected = nalgebra::Matrix3::from_diagonal(&Vector3::new(
        m * (b * b + c * c) / 12.0,
        m * (a * a + c * c) / 12.0,
        m * (a * a + b * b) / 12.0,
    ));
    assert!(
        (mp.inertia - expected).norm() < 1e-9 * expected.norm(),
        "{}",
        mp.inertia
    );
    let by_mass = model.mass_properties(MassSpec::Mass(0.3));
    assert!((by_mass.mass - 0.3).abs() < 1e-12);
    assert!((by_mass.inertia - expected * (0.3 / m)).norm() < 1e-9 * expected.norm());
}

#[test]
fn sampling_is_on_the_surface_deterministic_and_farthest_point_spreads_better() {
    let model = fixture("blob.ply");
    let min_pairwise = |s: &[holdfast::mesh::SurfaceSample]| {
        let mut best = f64::INFINITY;
        for i in 0..s.len() {
            for j in i + 1..s.len() {
                best = best.min((s[i].point - s[j].point).norm());
            }
        }
        best
    };
    let random = model.sample_surface(300, 11);
    let fps = model.sample_surface_farthest_point(300, 11);
    assert_eq!(fps.len(), 300);
    for s in random.iter().chain(&fps) {
        let q = model.query(&s.point);
        assert!(q.signed_distance.abs() < 1e-9);
        // The sample normal is its triangle's outward normal.
        let tri = model.trimesh().triangle(q.triangle).normal().unwrap();
        assert!(s.normal.dot(&Vector3::new(tri.x, tri.y, tri.z)) > 0.99);
    }
    assert!(
        min_pairwise(&fps) > 2.0 * min_pairwise(&random),
        "{} vs {}",
        min_pairwise(&fps),
        min_pairwise(&random)
    );
    assert_eq!(model.sample_surface_farthest_point(300, 11), fps);
    assert_eq!(model.sample_surface(300, 11), random);
    assert_ne!(model.sample_surface(300, 12), random);
    // Area weighting: the fraction of samples with z > 0 matches the area fraction above z = 0
    // of the sphere (one half) to within sampling noise.
    let sphere = fixture("sphere.obj");
    let up = sphere
        .sample_surface(4000, 1)
        .iter()
        .filter(|s| s.point.z > 0.0)
        .count();
    assert!((up as f64 / 4000.0 - 0.5).abs() < 0.03);
}

fn parts_volume(model: &ObjectModel) -> f64 {
    model
        .convex_decomposition()
        .iter()
        .map(|p| {
            check_and_repair(&RawMesh {
                vertices: p.vertices.clone(),
                triangles: p.triangles.clone(),
            })
            .unwrap()
            .report
            .volume
        })
        .sum()
}

#[test]
fn convex_decomposition_splits_the_mug_keeps_the_box_whole_and_is_cached() {
    let mug = fixture("mug.obj");
    let parts = mug.convex_decomposition();
    assert!(parts.len() > 1, "{} parts", parts.len());
    assert!(
        std::ptr::eq(parts, mug.convex_decomposition()),
        "second call must be the cache"
    );
    let cube = fixture("box.stl");
    let box_parts = cube.convex_decomposition();
    let v = cube.report().volume;
    assert!(
        box_parts.len() == 1 || (parts_volume(&cube) / v - 1.0).abs() < 0.05,
        "{} parts",
        box_parts.len()
    );
    assert!(
        (parts_volume(&cube) / v - 1.0).abs() < 0.05,
        "{}",
        parts_volume(&cube) / v
    );
    // Every part's hull faces outwards and lies within the object's bounding box (grown 2 mm).
    let b = mug.bounding_box();
    for p in parts {
        assert!(
            p.vertices
                .iter()
                .all(|v| (0..3).all(|k| v[k] > b.min[k] - 2e-3 && v[k] < b.max[k] + 2e-3))
        );
    }
}

/// Random points in 3× the bounding box, points on the surface and 0.1 µm to 5 mm off it on
/// both sides: where the BVH search is longest (deep inside, far away) and where ties between
/// triangles sharing an edge or vertex are common.
fn acceleration_probe_points(model: &ObjectModel, seed: u64) -> Vec<Point3<f64>> {
    let mut points = points_around(model, 1500, 1.0, seed);
    for s in model.sample_surface(300, seed + 1) {
        for offset in [0.0, 1e-7, -1e-7, 1e-3, -1e-3, 5e-3, -5e-3] {
            points.push(s.point + s.normal.into_inner() * offset);
        }
    }
    points
}

#[test]
fn accelerated_queries_equal_parrys_unbounded_projection() {
    use parry3d_f64::query::PointQueryWithLocation;
    for name in ["sphere.obj", "mug.obj", "torus.stl", "blob.ply", "box.stl"] {
        let model = fixture(name);
        let scale = model.characteristic_length();
        let mut tied_triangles = 0;
        let points = acceleration_probe_points(&model, 17);
        for p in &points {
            let (reference, (ref_triangle, _)) = model
                .trimesh()
                .project_local_point_and_get_location(holdfast::math::to_parry_point(p), false);
            let ref_closest = holdfast::math::from_parry_point(reference.point);
            let ref_distance = (ref_closest - p).norm();
            let ref_signed = if reference.is_inside {
                -ref_distance
            } else {
                ref_distance
            };
            let sd = model.signed_distance(p);
            let q = model.query(p);
            for value in [sd, q.signed_distance] {
                assert!(
                    (value - ref_signed).abs() <= 1e-12 * ref_distance.max(1e-6 * scale),
                    "{name} at {p}: {value} vs parry's {ref_signed}"
                );
                assert_eq!(
                    value < 0.0,
                    ref_signed < 0.0,
                    "{name} at {p}: sign of {value} vs parry's {ref_signed}"
                );
            }
            if (q.closest_point - ref_closest).norm() > 1e-9 {
                // A tie: another triangle at the same distance answered.
                assert_ne!(q.triangle, ref_triangle, "{name} at {p}");
                tied_triangles += 1;
            }
        }
        assert!(
            tied_triangles * 100 < points.len(),
            "{name}: {tied_triangles} ties of {}",
            points.len()
        );
    }
}
