//! The hand configuration H = (root translation, root rotation, joint values); it moves in
//! the hand's [`crate::hand::JointSpace`].
//!
//! - Rotation is kept as a unit quaternion and moved by a world-frame rotation vector δ,
//!   R ← exp([δ]×)·R, the same coordinates as the root-rotation columns of the hand's point
//!   Jacobians, so gradients and steps agree without a parameterisation singularity.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::grasp::RootPose;

/// A hand configuration: root pose in the object frame and joint values.
#[derive(Debug, Clone, PartialEq)]
pub struct HandConfig {
    /// Root link origin in the object frame (m).
    pub translation: Vector3<f64>,
    /// Root link orientation in the object frame.
    pub rotation: UnitQuaternion<f64>,
    /// Joint values in [`crate::hand::HandModel::movable_joints`] order (rad or m).
    pub q: Vec<f64>,
}

impl HandConfig {
    /// The root pose as an isometry (object frame, m).
    pub fn root_pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }

    /// The root pose as a grasp record's [`RootPose`].
    pub fn root_record(&self) -> RootPose {
        RootPose::from_isometry(&self.root_pose())
    }

    /// Moves by `delta` (length 6 + dof): translation (m), world rotation vector (rad), joint
    /// increments (rad or m). Does not project; see [`crate::hand::JointSpace::project`].
    pub fn step(&mut self, delta: &[f64]) {
        self.translation += Vector3::new(delta[0], delta[1], delta[2]);
        let rotation = Vector3::new(delta[3], delta[4], delta[5]);
        self.rotation = UnitQuaternion::from_scaled_axis(rotation) * self.rotation;
        for (q, d) in self.q.iter_mut().zip(&delta[6..]) {
            *q += d;
        }
    }
}
