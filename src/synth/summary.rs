//! What a synthesis run achieved, in numbers: filter pass rate, medians of the quality
//! measurements, why grasps failed, throughput and the diversity of the passing grasps. Shared
//! by `holdfast bench` and the evaluation example so that every report counts the same way.

use serde::{Deserialize, Serialize};

use super::{FilterParams, GraspMetrics, SynthOutput};
use crate::hand::HandModel;

/// How many grasps exceeded each filter threshold (a grasp may exceed several).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FilterFailures {
    /// Force-closure estimate above its threshold.
    pub force_closure: usize,
    /// Largest contact distance above its threshold.
    pub contact_distance: usize,
    /// Hand–object penetration above its threshold.
    pub penetration: usize,
    /// Self-penetration above its threshold.
    pub self_penetration: usize,
    /// Joint-limit or tendon violation above its threshold.
    pub joints: usize,
    /// Force-closure margin of the contacts the squeeze presses below its minimum (or none).
    pub squeeze_margin: usize,
    /// The squeeze's predicted rotation under the trials' loads above its maximum (or none
    /// predicted for a grasp with a squeeze).
    #[serde(default)]
    pub load_rotation: usize,
}

/// Spread of the filter-passing grasps: different chains must not collapse to one grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Diversity {
    /// Standard deviation of the root position along x, y, z (m).
    pub root_std_m: [f64; 3],
    /// Mean distance between the root positions of two passing grasps (m); 0 with fewer than two.
    pub mean_pairwise_root_distance_m: f64,
    /// Mean over the degrees of freedom of the joint value's standard deviation divided by the
    /// joint's range (dimensionless, 0–0.5).
    pub joint_std_fraction_of_range: f64,
}

/// Summary of one synthesis run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Grasps requested.
    pub requested: usize,
    /// Chains that finished (fewer than requested only when cancelled).
    pub finished: usize,
    /// Grasps that passed the filter.
    pub passed_filter: usize,
    /// `passed_filter / requested` (0–1).
    pub pass_rate: f64,
    /// Wall-clock time (s).
    pub seconds: f64,
    /// Finished grasps (chains) per second of wall-clock time (1/s).
    pub chains_per_second: f64,
    /// Annealing-plus-refinement runs over all grasps (more than `finished` when failing
    /// grasps were restarted).
    pub runs: usize,
    /// Passing grasps that needed more than one annealing run (rescued by a restart).
    #[serde(default)]
    pub passed_after_restart: usize,
    /// Passing grasps that are the margin refinement's result (rescued by it, when it
    /// refines failing grasps only).
    #[serde(default)]
    pub passed_by_margin_refinement: usize,
    /// Filter-passing grasps per second of wall-clock time (1/s).
    pub passing_grasps_per_second: f64,
    /// Median over all grasps of the deepest hand–object penetration (m).
    pub median_max_penetration_m: f64,
    /// Median over all grasps of the mean contact distance to the surface (m).
    pub median_mean_contact_distance_m: f64,
    /// Median over all grasps of the largest contact distance (m).
    pub median_max_contact_distance_m: f64,
    /// Median over all grasps of the force-closure estimate (dimensionless).
    pub median_force_closure: f64,
    /// Why grasps failed the filter.
    pub failures: FilterFailures,
    /// Spread of the passing grasps.
    pub diversity: Diversity,
}

/// Summarises `output`, a run of `hand` filtered with `filter`. Medians of an empty run are NaN
/// (serialised as `null`).
pub fn summarize_run(hand: &HandModel, filter: &FilterParams, output: &SynthOutput) -> RunSummary {
    let metrics = &output.metrics;
    let median_of =
        |measure: fn(&GraspMetrics) -> f64| median(metrics.iter().map(measure).collect());
    let exceeding =
        |exceeds: &dyn Fn(&GraspMetrics) -> bool| metrics.iter().filter(|m| exceeds(m)).count();
    let failures = FilterFailures {
        force_closure: exceeding(&|m| m.force_closure > filter.max_force_closure),
        contact_distance: exceeding(&|m| m.max_contact_distance > filter.max_contact_distance),
        penetration: exceeding(&|m| m.max_penetration > filter.max_penetration),
        self_penetration: exceeding(&|m| m.max_self_penetration > filter.max_self_penetration),
        joints: exceeding(&|m| m.joint_violation > filter.max_joint_violation),
        squeeze_margin: exceeding(&|m| {
            filter
                .min_squeeze_margin
                .is_some_and(|min| m.squeeze_margin.is_none_or(|s| s < min))
        }),
        load_rotation: exceeding(&|m| m.squeeze_grip_n.is_some() && !filter.passes_load(m)),
    };
    let passing = |which: &dyn Fn(&GraspMetrics) -> bool| {
        metrics
            .iter()
            .zip(&output.grasps)
            .filter(|(m, g)| g.passed_filter == Some(true) && which(m))
            .count()
    };
    let seconds = output.stats.seconds.max(1e-9);
    RunSummary {
        requested: output.stats.requested,
        finished: output.grasps.len(),
        passed_filter: output.stats.passed_filter,
        pass_rate: output.stats.passed_filter as f64 / output.stats.requested.max(1) as f64,
        seconds: output.stats.seconds,
        chains_per_second: output.grasps.len() as f64 / seconds,
        runs: metrics.iter().map(|m| m.runs).sum(),
        passed_after_restart: passing(&|m| m.runs > 1),
        passed_by_margin_refinement: passing(&|m| m.margin_refined),
        passing_grasps_per_second: output.stats.passed_filter as f64 / seconds,
        median_max_penetration_m: median_of(|m| m.max_penetration),
        median_mean_contact_distance_m: median_of(|m| m.mean_contact_distance),
        median_max_contact_distance_m: median_of(|m| m.max_contact_distance),
        median_force_closure: median_of(|m| m.force_closure),
        failures,
        diversity: diversity(hand, output),
    }
}

fn diversity(hand: &HandModel, output: &SynthOutput) -> Diversity {
    let passing: Vec<_> = output
        .grasps
        .iter()
        .filter(|g| g.passed_filter == Some(true))
        .collect();
    let root_std_m =
        std::array::from_fn(|axis| std_dev(passing.iter().map(|g| g.root.position[axis])));
    let mut pair_sum = 0.0;
    let mut pairs = 0usize;
    for (k, a) in passing.iter().enumerate() {
        for b in &passing[k + 1..] {
            let d: f64 = (0..3)
                .map(|axis| (a.root.position[axis] - b.root.position[axis]).powi(2))
                .sum();
            pair_sum += d.sqrt();
            pairs += 1;
        }
    }
    let limits = hand.joint_limits();
    let joint_std_fraction_of_range = if hand.dof() == 0 || passing.is_empty() {
        0.0
    } else {
        (0..hand.dof())
            .map(|k| {
                let name = &hand.dof_joint(k).name;
                let values = passing
                    .iter()
                    .map(|g| g.joints.get(name).copied().unwrap_or(f64::NAN));
                std_dev(values) / (limits[k][1] - limits[k][0]).max(1e-9)
            })
            .sum::<f64>()
            / hand.dof() as f64
    };
    Diversity {
        root_std_m,
        mean_pairwise_root_distance_m: if pairs == 0 {
            0.0
        } else {
            pair_sum / pairs as f64
        },
        joint_std_fraction_of_range,
    }
}

/// The upper median (NaN for no values).
fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Population standard deviation (0 for fewer than two values).
fn std_dev(values: impl Iterator<Item = f64>) -> f64 {
    let values: Vec<f64> = values.collect();
    if values.len() < 2 {
        return 0.0;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_spread_of_known_values() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert!(median(Vec::new()).is_nan());
        // Population standard deviation of 2, 4, 4, 4, 5, 5, 7, 9 is exactly 2.
        let s = std_dev([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0].into_iter());
        assert!((s - 2.0).abs() < 1e-12, "{s}");
        assert_eq!(std_dev([1.0].into_iter()), 0.0);
    }
}
