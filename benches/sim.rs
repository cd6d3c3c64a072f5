//! Validation throughput: one grasp through `six_axis_gravity` (pre-check, squeeze, release,
//! six trials of at most 1 s) for the three fixture grasps, single-threaded, in v1, v2 and v3
//! (same grasps, same binary: the speed-ups of v2's integration parameters and of v3's
//! equilibrium end).

#[path = "../tests/sim_common/mod.rs"]
mod sim_common;

use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::sim::{ProtocolParams, validate_grasps};
use sim_common::*;

fn bench_validation(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let cases = [
        (
            "parallel_jaw/box",
            hand("parallel_jaw.urdf"),
            object("box.stl"),
        ),
        (
            "three_finger/cylinder",
            hand("three_finger.urdf"),
            object("cylinder.ply"),
        ),
        (
            "five_finger/sphere",
            hand("five_finger.xml"),
            object("sphere.obj"),
        ),
    ];
    let mut group = c.benchmark_group("validate_grasp");
    group.sample_size(10);
    for version in [
        "six_axis_gravity/v1",
        "six_axis_gravity/v2",
        "six_axis_gravity/v3",
    ] {
        let params = ProtocolParams::named(version).unwrap();
        for (name, h, o) in &cases {
            let g = match *name {
                "parallel_jaw/box" => grasp(&jaw_root(0.0), &[("left_finger_joint", 0.02)]),
                "three_finger/cylinder" => three_finger_cylinder_grasp(h, o),
                _ => five_finger_sphere_grasp(h, o),
            };
            let cancel = AtomicBool::new(false);
            let once = || {
                pool.install(|| {
                    validate_grasps(h, o, std::slice::from_ref(&g), &params, &|_, _| {}, &cancel)
                        .unwrap()
                })
            };
            let out = once();
            let id = format!("{}/{name}", &version[version.len() - 2..]);
            assert!(out.results[0].success, "{id} holds");
            eprintln!("{id}: {} steps per grasp", out.summary.total_steps);
            group.bench_function(id, |b| b.iter(once));
        }
    }
    group.finish();
}

criterion_group!(benches, bench_validation);
criterion_main!(benches);
