//! Object query benchmarks on a 10 000-triangle torus (household scale).
//!
//! `cargo bench --bench mesh -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::math::to_parry_point;
use holdfast::mesh::ObjectModel;
use holdfast::mesh::primitives::{TORUS_MAJOR_RADIUS, TORUS_MINOR_RADIUS, torus};
use nalgebra::Point3;
use parry3d_f64::query::{PointQuery, PointQueryWithLocation};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model_and_points() -> (ObjectModel, Vec<Point3<f64>>) {
    let mesh = torus(TORUS_MAJOR_RADIUS, TORUS_MINOR_RADIUS, 100, 50);
    assert_eq!(mesh.triangles.len(), 10_000);
    let model = ObjectModel::from_raw(&mesh).expect("torus is valid");
    // Query points uniform in the bounding box scaled 2× about its centre.
    let b = model.bounding_box();
    let (c, half) = (b.center(), b.max - b.center());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let points = (0..4096)
        .map(|_| c + half.map(|h| rng.random_range(-2.0 * h..2.0 * h)))
        .collect();
    (model, points)
}

fn bench_queries(c: &mut Criterion) {
    let (model, points) = model_and_points();
    let mut i = 0;
    c.bench_function("signed_distance_10k_triangles", |b| {
        b.iter(|| {
            i = (i + 1) % points.len();
            black_box(model.signed_distance(black_box(&points[i])))
        })
    });
    c.bench_function("query_closest_point_normal_10k_triangles", |b| {
        b.iter(|| {
            i = (i + 1) % points.len();
            black_box(model.query(black_box(&points[i])))
        })
    });
    // Contact-like queries: 3 mm off the surface, where synthesis evaluates hand points. Far
    // inside, near the medial axis, many triangles are almost equally close and the BVH must
    // visit them all; that is parry's cost (see the raw projection below), not ours.
    let near: Vec<Point3<f64>> = model
        .sample_surface(4096, 3)
        .iter()
        .map(|s| s.point + s.normal.into_inner() * 0.003)
        .collect();
    c.bench_function("signed_distance_10k_triangles_near_surface", |b| {
        b.iter(|| {
            i = (i + 1) % near.len();
            black_box(model.signed_distance(black_box(&near[i])))
        })
    });
    let raw_points: Vec<_> = points.iter().map(to_parry_point).collect();
    // What signed_distance and query cost before the seed grid: parry's unbounded search.
    c.bench_function("parry_unbounded_projection_with_location_reference", |b| {
        b.iter(|| {
            i = (i + 1) % raw_points.len();
            black_box(
                model
                    .trimesh()
                    .project_local_point_and_get_location(black_box(raw_points[i]), false),
            )
        })
    });
    let raw_near: Vec<_> = near.iter().map(to_parry_point).collect();
    c.bench_function(
        "parry_unbounded_projection_with_location_near_surface_reference",
        |b| {
            b.iter(|| {
                i = (i + 1) % raw_near.len();
                black_box(
                    model
                        .trimesh()
                        .project_local_point_and_get_location(black_box(raw_near[i]), false),
                )
            })
        },
    );
    c.bench_function("parry_trimesh_projection_reference", |b| {
        b.iter(|| {
            i = (i + 1) % raw_points.len();
            black_box(
                model
                    .trimesh()
                    .project_local_point(black_box(raw_points[i]), false),
            )
        })
    });
    let mut group = c.benchmark_group("sampling");
    group.sample_size(10);
    group.bench_function("farthest_point_2000_from_20000", |b| {
        b.iter(|| black_box(model.sample_surface_farthest_point(2000, black_box(1))))
    });
    let torus_mesh = torus(TORUS_MAJOR_RADIUS, TORUS_MINOR_RADIUS, 100, 50);
    group.bench_function("object_model_from_raw_10k_triangles", |b| {
        b.iter(|| {
            black_box(ObjectModel::from_raw(black_box(&torus_mesh)).map(|m| m.query_grid_bytes()))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_queries);
criterion_main!(benches);
