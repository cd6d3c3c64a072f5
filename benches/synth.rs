//! Synthesis energy benchmarks: energy + analytic gradient per evaluation for Allegro and
//! Shadow on the sphere fixture with 2 000 object samples (issue 4 target: ≤ 30 µs for Shadow),
//! at a configuration produced by a short synthesis run (hand near the surface).

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::synth::{EnergyModel, EnergyParams, EnergyScratch, SynthParams, synthesize};

fn bench_energy(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let object = ObjectModel::load(&root.join("fixtures/objects/sphere.obj")).unwrap();
    for (name, path) in [
        ("allegro", "../shared/hands/allegro_right/right_hand.xml"),
        (
            "shadow",
            "../shared/hands/shadow_dexgraspnet/shadow_hand_wrist_free.xml",
        ),
    ] {
        let path = root.join(path);
        if !path.exists() {
            eprintln!("note: {} absent; skipped", path.display());
            continue;
        }
        let hand = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
        let mut params = SynthParams {
            count: 1,
            ..SynthParams::default()
        };
        params.sampler.steps = 300;
        let out = synthesize(&hand, &object, &params, &|_, _| {}, &AtomicBool::new(false)).unwrap();
        let grasp = &out.grasps[0];
        let (root_pose, q) = grasp.configuration(&hand).unwrap();
        let config = holdfast::synth::HandConfig {
            translation: root_pose.translation.vector,
            rotation: root_pose.rotation,
            q,
        };
        let contacts: Vec<usize> = (0..4).collect();
        let model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let mut scratch = EnergyScratch::default();
        let mut grad = vec![0.0; model.coordinates()];
        c.bench_function(&format!("{name} energy + gradient (2000 samples)"), |b| {
            b.iter(|| {
                black_box(model.evaluate(
                    black_box(&config),
                    &contacts,
                    &mut scratch,
                    Some(&mut grad),
                ));
            })
        });
    }
}

criterion_group!(benches, bench_energy);
criterion_main!(benches);
