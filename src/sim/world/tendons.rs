//! Limited fixed tendons held in simulation as moving limits of their most distal joint.

use rapier3d_f64::prelude::*;

use crate::hand::HandModel;

use super::*;

/// A limited fixed tendon `Σ aᵢ·qᵢ ∈ [lo, hi]` held in simulation by its most distal joint:
/// before every step that joint's limits become the interval the tendon leaves it at the other
/// joints' current values, within its own limits. Rapier's couplings between multibody
/// coordinates are equalities, so a range takes this moving limit, whose impulse acts on that
/// joint alone (a tendon's would also act on the others, in proportion to their coefficients).
#[derive(Clone, Debug)]
pub(crate) struct TendonWindow {
    /// Configuration index of the limited joint.
    pub joint: usize,
    /// Rapier axis of the limited joint.
    pub axis: JointAxis,
    /// The limited joint's coefficient (m/rad for a hinge, unitless for a slide).
    pub coef: f64,
    /// The other joints' `(configuration index, coefficient)`.
    pub others: Vec<(usize, f64)>,
    /// Tendon length range (m).
    pub range: [f64; 2],
    /// The limited joint's own limits (rad or m; ±∞ when unlimited).
    pub own: [f64; 2],
}

impl TendonWindow {
    /// The limited joint's interval when the other joints take `value(k)` (rad or m): its own
    /// limits when the tendon's interval misses them (the tendon cannot be met there).
    pub fn limits(&self, value: impl Fn(usize) -> f64) -> [f64; 2] {
        let rest: f64 = self.others.iter().map(|&(k, a)| a * value(k)).sum();
        let ends = [
            (self.range[0] - rest) / self.coef,
            (self.range[1] - rest) / self.coef,
        ];
        let lo = ends[0].min(ends[1]).max(self.own[0]);
        let hi = ends[0].max(ends[1]).min(self.own[1]);
        if lo <= hi { [lo, hi] } else { self.own }
    }
}

/// The tendon windows of `hand`: one per limited fixed tendon, on its joint with a non-zero
/// coefficient that comes last in the kinematic tree's topological order.
pub(crate) fn tendon_windows(hand: &HandModel) -> Vec<TendonWindow> {
    hand.limited_tendons()
        .filter_map(|(terms, range)| {
            let chosen = hand.tendon_window_term(terms)?;
            let (joint, coef) = terms[chosen];
            let limited = hand.dof_joint(joint);
            Some(TendonWindow {
                joint,
                axis: joint_axis(limited.kind).0,
                coef,
                others: terms
                    .iter()
                    .enumerate()
                    .filter(|&(i, _)| i != chosen)
                    .map(|(_, &term)| term)
                    .collect(),
                range,
                own: [limited.lower, limited.upper],
            })
        })
        .collect()
}

impl Scene {
    /// Sets every tendon window's joint limits from the current configuration.
    pub(super) fn limit_tendons(&mut self) {
        for w in 0..self.tendon_windows.len() {
            let window = &self.tendon_windows[w];
            let limits = window.limits(|k| self.joint_value(k));
            let (joint, axis) = (window.joint, window.axis);
            let (mb, id) = self
                .sets
                .multibody_joints
                .get_mut(self.motors[joint].handle)
                .expect("motor joints exist");
            mb.link_mut(id)
                .expect("motor links exist")
                .joint
                .data
                .set_limits(axis, limits);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::super::{ObjectBody, Scene};
    use super::*;
    use crate::hand::HandLoadOptions;

    /// A finger whose distal joint j0 a limited tendon ties to the proximal j1:
    /// 0.01·j0 − 0.02·j1 within ±1 mm, so j0 ∈ 2·j1 ± 0.1 rad (j0's own limits ±1 rad).
    const TENDON_FINGER: &str = r#"<mujoco model="tendon_finger"><compiler angle="radian"/>
      <worldbody><body name="palm"><geom type="box" size="0.02 0.02 0.01"/>
        <body name="proximal" pos="0 0 0.02">
          <joint name="j1" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
          <body name="distal" pos="0 0 0.04">
            <joint name="j0" type="hinge" axis="1 0 0" range="-1 1"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/>
          </body>
        </body>
      </body></worldbody>
      <tendon><fixed name="t" limited="true" range="-0.001 0.001">
        <joint joint="j0" coef="0.01"/><joint joint="j1" coef="-0.02"/>
      </fixed></tendon>
    </mujoco>"#;

    /// The tendon's window sits on its distal joint, is the closed-form interval within the
    /// joint's own limits, and holds in simulation from v7: with j1 driven to 0.5 rad and j0's
    /// motor pulling it to −0.5 rad, j0 stays within 2·j1 ± 0.1 (clipped at 1 rad); in v6 it
    /// follows its motor and the tendon is 14 mm past its range.
    #[test]
    fn a_limited_tendon_holds_its_distal_joint_from_v7() {
        let hand =
            HandModel::from_mjcf_str(TENDON_FINGER, ".", &HandLoadOptions::default()).unwrap();
        let dof = |name: &str| {
            hand.joints[hand.joint_index(name).unwrap()]
                .dof_index
                .unwrap()
        };
        let (j0, j1) = (dof("j0"), dof("j1"));
        let windows = tendon_windows(&hand);
        assert_eq!(windows.len(), 1);
        let window = &windows[0];
        assert_eq!((window.joint, window.coef), (j0, 0.01));
        assert_eq!(window.others, vec![(j1, -0.02)]);
        assert_eq!(window.own, [-1.0, 1.0]);
        let at = |q1: f64| window.limits(|k| if k == j1 { q1 } else { f64::NAN });
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
        assert!(close(at(-0.2), [-0.5, -0.3]), "{:?}", at(-0.2));
        assert!(close(at(0.45), [0.8, 1.0]), "{:?}", at(0.45)); // clipped by j0's own limit
        assert!(close(at(0.7), [-1.0, 1.0]), "{:?}", at(0.7)); // misses it: own limits
        // A negative distal coefficient flips the ends.
        let flipped = TendonWindow {
            coef: -0.01,
            others: vec![(j1, 0.02)],
            ..window.clone()
        };
        let flipped_at = flipped.limits(|_| -0.2);
        assert!(close(flipped_at, [-0.5, -0.3]), "{flipped_at:?}");

        let object = fixture_object("box.stl");
        let length = |q: &[f64]| 0.01 * q[j0] - 0.02 * q[j1];
        for (name, held) in [
            ("six_axis_gravity/v7", true),
            ("six_axis_gravity/v6", false),
        ] {
            let params = ProtocolParams::named(name).unwrap();
            let body = ObjectBody::new(&object, &params).unwrap();
            let root = Isometry3::translation(0.0, 0.0, 0.5); // far from the object
            let q = vec![0.0; hand.dof()];
            let mut targets = q.clone();
            (targets[j1], targets[j0]) = (0.5, -0.5);
            let mut scene = Scene::build(&hand, &body, &root, &q, &targets, &params).unwrap();
            assert_eq!(scene.tendon_windows.len(), usize::from(held), "{name}");
            let q = run_one_second(&mut scene, &params, name);
            assert!((q[j1] - 0.5).abs() < 0.05, "{name}: {q:?}");
            let excess = (length(&q).abs() - 0.001).max(0.0);
            if held {
                assert!(excess < 2e-5, "{name}: {q:?}, {excess} m past the range");
            } else {
                assert!(q[j0] < -0.4 && excess > 0.01, "{name}: {q:?}, {excess} m");
            }
        }
    }
}
