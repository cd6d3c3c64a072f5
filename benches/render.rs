//! Picture timings: one grasp's scene (the five-finger fixture hand on the mug, its
//! canonical pose) drawn as a PNG of four views at the service's tile sizes (96 for report
//! thumbnails, 256 by default) and written as binary glTF.
//!
//! Run: `cargo bench --bench render -- --warm-up-time 1 --measurement-time 3`.

use std::collections::BTreeMap;
use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use holdfast::grasp::{GraspRecord, RootPose};
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::render::{Scene, glb, raster};
use nalgebra::{Isometry3, Vector3};

fn mug_scene() -> Scene {
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
    let hand = HandModel::load(
        format!("{fixtures}/hands/five_finger.xml"),
        &HandLoadOptions::default(),
    )
    .expect("the fixture hand loads");
    let object = ObjectModel::load(format!("{fixtures}/objects/mug.obj").as_ref())
        .expect("the fixture mug loads");
    let grasp = GraspRecord {
        root: RootPose::from_isometry(&Isometry3::translation(0.0, -0.12, 0.0)),
        joints: BTreeMap::new(),
        contacts: Vec::new(),
        energy: BTreeMap::new(),
        passed_filter: None,
        pregrasp_joints: None,
        squeeze_joints: None,
        object_scale: None,
    };
    let scene = Scene::of_grasp(&hand, &object, &grasp, None).expect("a scene");
    assert!(scene.approach.dot(&Vector3::y()) > 0.5);
    scene
}

fn pictures(c: &mut Criterion) {
    let scene = mug_scene();
    let triangles: usize = scene.meshes.iter().map(|m| m.triangles.len()).sum();
    let mut group = c.benchmark_group(format!("render_{triangles}_triangles"));
    for tile in [96, 256] {
        group.bench_with_input(BenchmarkId::new("png", tile), &tile, |b, &tile| {
            b.iter(|| raster::render_png(black_box(&scene), tile).unwrap())
        });
    }
    group.bench_function("glb", |b| {
        b.iter(|| glb::scene_glb(black_box(&scene)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, pictures);
criterion_main!(benches);
