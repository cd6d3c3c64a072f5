//! Object query benchmarks on a 10 000-triangle torus (household scale).
//!
//! `cargo bench --bench mesh -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::mesh::ObjectModel;
use holdfast::mesh::primitives::{TORUS_MAJOR_RADIUS, TORUS_MINOR_RADIUS, torus};
use nalgebra::Point3;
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
    let mut group = c.benchmark_group("sampling");
    group.sample_size(10);
    group.bench_function("farthest_point_2000_from_20000", |b| {
        b.iter(|| black_box(model.sample_surface_farthest_point(2000, black_box(1))))
    });
    group.finish();
}

criterion_group!(benches, bench_queries);
criterion_main!(benches);
