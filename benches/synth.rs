//! Synthesis energy benchmarks: energy + analytic gradient per evaluation for Allegro and
//! Shadow on the sphere fixture with 2 000 object samples (issue 4 target: ≤ 30 µs for Shadow),
//! with the links' lists of nearby object samples kept (late-chain steps) and regathered on
//! every evaluation (early-chain steps).
//!
//! Each hand is measured at a FIXED stored configuration (a filter-passing grasp of a default
//! run, seed 7, stored below as its grasp record), not at one a sampler run produces, so that
//! figures before and after a change to the sampler compare. The record's contact points are
//! mapped back to the nearest contact candidates of their links.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use holdfast::grasp::GraspRecord;
use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::mesh::ObjectModel;
use holdfast::synth::{EnergyModel, EnergyParams, EnergyScratch, HandConfig};

/// Allegro on the sphere: a filter-passing grasp (contacts th_tip, rf_tip, mf_base ×2).
const ALLEGRO_GRASP: &str = r#"{"root":{"position":[0.021725723392155265,0.04828900267077555,0.007097074265515919],"quat_wxyz":[-0.26755351276816336,0.37334199441727844,-0.7717409729867906,0.43982581054701714]},"joints":{"ffj0":7.272128608929198e-06,"ffj1":0.7070000000000001,"ffj2":0.7675000000000001,"ffj3":0.6954829533807094,"mfj0":0.30504270325200566,"mfj1":0.11771057653862546,"mfj2":0.7675170336191431,"mfj3":0.6954829960970879,"rfj0":0.08063064697258447,"rfj1":0.8368332876324471,"rfj2":0.7742592312962704,"rfj3":1.1923895604507362,"thj0":1.0189847134326735,"thj1":0.5285187497669391,"thj2":0.8396326928365466,"thj3":0.6596001168683252},"contacts":[{"link":"th_tip","point":[-0.03309858998195027,-0.006812834642126474,-0.02141912919579642],"normal":[-0.8068929978301957,-0.17304244895636772,-0.5647831450315978],"distance":1.9957702142260406e-05},{"link":"rf_tip","point":[-0.0004169341430517032,-0.03568622334543102,0.018247543536026426],"normal":[0.0,-0.8960683818593367,0.4439160450265231],"distance":0.00012258424136612426},{"link":"mf_base","point":[0.02922002451931027,0.026556056150784893,0.0069300504859713796],"normal":[0.7234951950862185,0.6715472761492275,0.15993423205714197],"distance":0.00011881880223638038},{"link":"mf_base","point":[0.020789502732456708,0.03517042089326165,0.006082087577669558],"normal":[0.5213532476051708,0.8430485177974468,0.1321362473020536],"distance":0.0013295526330492486}]}"#;

/// Shadow on the sphere: a filter-passing grasp (contacts thdistal ×2, rfmiddle, mfdistal).
const SHADOW_GRASP: &str = r#"{"root":{"position":[0.03400454381969485,0.10752789018645811,0.06328195277543594],"quat_wxyz":[-0.5017358086398328,-0.5122621078823442,-0.5705170498739006,0.4004485072511278]},"joints":{"robot0:FFJ0":0.7703603050785,"robot0:FFJ1":0.633444874148184,"robot0:FFJ2":0.17668183080289449,"robot0:FFJ3":-0.045115131636021946,"robot0:LFJ0":0.7855,"robot0:LFJ1":0.8026768842579279,"robot0:LFJ2":0.5726899395680504,"robot0:LFJ3":0.0006525131511108544,"robot0:LFJ4":0.49846831471620456,"robot0:MFJ0":0.6167932683214451,"robot0:MFJ1":0.630398251803995,"robot0:MFJ2":0.4932440961532235,"robot0:MFJ3":0.03556669113088522,"robot0:RFJ0":0.642905193723994,"robot0:RFJ1":0.5563647740284599,"robot0:RFJ2":0.7906523851256215,"robot0:RFJ3":0.25062969388627604,"robot0:THJ0":-0.4935661330513219,"robot0:THJ1":0.1329282148460225,"robot0:THJ2":0.1384434041511484,"robot0:THJ3":0.5408839752649964,"robot0:THJ4":0.016776358053151037},"contacts":[{"link":"robot0:thdistal","point":[-0.007531744082383408,0.023521315884992337,-0.03181494839772961],"normal":[-0.18738307638465537,0.6014070405930658,-0.7766576814850367],"distance":0.0003029811676295225},{"link":"robot0:rfmiddle","point":[0.004361838134961285,-0.026188808076642162,0.031457670332475804],"normal":[0.12140042046618435,-0.6236245759955961,0.772239811279467],"distance":0.0011908493122603002},{"link":"robot0:mfdistal","point":[-0.001987749242058256,-0.03559174627902842,0.01823721286686202],"normal":[-0.08043356192969911,-0.8936674358171092,0.44146229315239854],"distance":6.067808039251071e-05},{"link":"robot0:thdistal","point":[-0.0005668735237210204,0.037149516762406444,-0.02410508756084805],"normal":[-0.0036487503306061406,0.8283839177069144,-0.560148883338679],"distance":0.004312441043353977}]}"#;

/// The configuration of `record` and the candidate indices nearest its contact points.
fn stored_configuration(hand: &HandModel, record: &str) -> (HandConfig, Vec<usize>) {
    let grasp: GraspRecord = serde_json::from_str(record).expect("stored grasp record parses");
    let (root_pose, q) = grasp
        .configuration(hand)
        .expect("stored grasp fits the hand");
    let mut poses = Vec::new();
    hand.forward_kinematics(&root_pose, &q, &mut poses)
        .expect("configuration has the hand's dof");
    let contacts = grasp
        .contacts
        .iter()
        .map(|c| {
            let link = hand.link_index(&c.link).expect("stored link exists");
            let point = nalgebra::Point3::from(c.point);
            (0..hand.contact_candidates.len())
                .filter(|&i| hand.contact_candidates[i].link == link)
                .min_by(|&i, &j| {
                    let distance = |k: usize| {
                        let cand = &hand.contact_candidates[k];
                        (poses[link] * cand.point - point).norm()
                    };
                    distance(i).total_cmp(&distance(j))
                })
                .expect("stored contact link has candidates")
        })
        .collect();
    let config = HandConfig {
        translation: root_pose.translation.vector,
        rotation: root_pose.rotation,
        q,
    };
    (config, contacts)
}

fn bench_energy(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let object = ObjectModel::load(&root.join("fixtures/objects/sphere.obj")).unwrap();
    for (name, path, record) in [
        (
            "allegro",
            "../shared/hands/allegro_right/right_hand.xml",
            ALLEGRO_GRASP,
        ),
        (
            "shadow",
            "../shared/hands/shadow_dexgraspnet/shadow_hand_wrist_free.xml",
            SHADOW_GRASP,
        ),
    ] {
        let path = root.join(path);
        if !path.exists() {
            eprintln!("note: {} absent; skipped", path.display());
            continue;
        }
        let hand = HandModel::load(&path, &HandLoadOptions::default()).unwrap();
        let (config, contacts) = stored_configuration(&hand, record);
        let model = EnergyModel::new(&hand, &object, &EnergyParams::default()).unwrap();
        let mut scratch = EnergyScratch::default();
        let mut grad = vec![0.0; model.coordinates()];
        // Evaluated again and again, the configuration keeps every link's list of nearby
        // object samples valid: the steady state of late-chain steps, which move links by
        // well under the lists' margin.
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
        // Alternating with the same grasp turned 0.2 rad about the object's vertical axis
        // (links move 5-20 mm, beyond the margin), every evaluation gathers its lists again:
        // the cost of early-chain steps.
        let turn = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::z() * 0.2);
        let turned = HandConfig {
            translation: turn * config.translation,
            rotation: turn * config.rotation,
            q: config.q.clone(),
        };
        let mut flip = false;
        c.bench_function(
            &format!("{name} energy + gradient (2000 samples, lists regathered)"),
            |b| {
                b.iter(|| {
                    flip = !flip;
                    black_box(model.evaluate(
                        black_box(if flip { &turned } else { &config }),
                        &contacts,
                        &mut scratch,
                        Some(&mut grad),
                    ));
                })
            },
        );
    }
}

criterion_group!(benches, bench_energy);
criterion_main!(benches);
