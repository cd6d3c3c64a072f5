//! Forward kinematics, point Jacobians and configuration helpers (by-name joint vectors,
//! couplings, the canonical open pose).

use std::collections::{HashMap, HashSet};

use nalgebra::{DMatrix, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::error::{ErrorKind, HoldfastError, Result};

use super::{HandModel, JointKind};

/// World poses of all links plus the world axis and anchor of every movable joint for one
/// configuration: what Jacobians need. Reuse one per thread; updating does not allocate
/// once its buffers have grown to the hand's size.
#[derive(Debug, Clone, Default)]
pub struct KinematicState {
    /// World pose of every link (index as in [`HandModel::links`]; m).
    pub link_poses: Vec<Isometry3<f64>>,
    /// World unit axis of every movable joint, by configuration index.
    pub joint_axes: Vec<Vector3<f64>>,
    /// World position of every movable joint's frame origin, by configuration index (m).
    pub joint_anchors: Vec<Point3<f64>>,
}

impl KinematicState {
    /// World position of the root link frame (m).
    pub fn root_position(&self) -> Point3<f64> {
        Point3::from(self.link_poses[0].translation.vector)
    }
}

impl HandModel {
    /// World pose of every link for root pose `root_pose` and configuration `q` (movable
    /// joint order, rad or m). `out` is resized to the number of links; no allocation once
    /// it has that capacity. Errors if `q` has the wrong length.
    pub fn forward_kinematics(
        &self,
        root_pose: &Isometry3<f64>,
        q: &[f64],
        out: &mut Vec<Isometry3<f64>>,
    ) -> Result<()> {
        self.check_dof(q)?;
        out.clear();
        out.resize(self.links.len(), Isometry3::identity());
        out[self.root] = *root_pose;
        for &ji in &self.topological_order {
            let j = &self.joints[ji];
            out[j.child] = out[j.parent] * j.local_transform(j.dof_value(q));
        }
        Ok(())
    }

    /// Updates `state` to root pose `root_pose` and configuration `q`: link poses and the
    /// world axes and anchors of the movable joints. Errors if `q` has the wrong length.
    pub fn update_state(
        &self,
        root_pose: &Isometry3<f64>,
        q: &[f64],
        state: &mut KinematicState,
    ) -> Result<()> {
        self.check_dof(q)?;
        let poses = &mut state.link_poses;
        poses.clear();
        poses.resize(self.links.len(), Isometry3::identity());
        state.joint_axes.clear();
        state.joint_axes.resize(self.dof(), Vector3::zeros());
        state.joint_anchors.clear();
        state.joint_anchors.resize(self.dof(), Point3::origin());
        poses[self.root] = *root_pose;
        for &ji in &self.topological_order {
            let j = &self.joints[ji];
            if let Some(k) = j.dof_index {
                let parent = &poses[j.parent];
                state.joint_axes[k] = parent.rotation * (j.origin.rotation * j.axis.into_inner());
                state.joint_anchors[k] = parent * Point3::from(j.origin.translation.vector);
            }
            poses[j.child] = poses[j.parent] * j.local_transform(j.dof_value(q));
        }
        // A revolute joint's anchor and axis do not move with its own rotation; a prismatic
        // joint's anchor does, but only its (unchanged) axis enters the Jacobian.
        Ok(())
    }

    /// A fresh state sized for this hand, at the identity root pose and the canonical pose.
    pub fn new_state(&self) -> KinematicState {
        let mut state = KinematicState::default();
        self.update_state(&Isometry3::identity(), &self.canonical_pose(), &mut state)
            .expect("the canonical pose has the hand's dof");
        state
    }

    /// Number of Jacobian columns: root translation (3), root rotation (3), joints (dof).
    pub fn jacobian_cols(&self) -> usize {
        6 + self.dof()
    }

    /// Geometric Jacobian (3 × (6 + dof)) of the world position of a point fixed in `link`
    /// (given in the link frame, m) with respect to: root translation (columns 0–2, unitless),
    /// root rotation as a world-frame rotation vector δ applied as R ← exp([δ]×)·R about the
    /// root origin (columns 3–5, m/rad), and the joint values (columns 6.., m/rad or m/m).
    /// Only joints on the chain root → `link` have non-zero columns. `out` must be
    /// 3 × (6 + dof).
    pub fn point_jacobian(
        &self,
        state: &KinematicState,
        link: usize,
        point_in_link: &Point3<f64>,
        out: &mut nalgebra::Matrix3xX<f64>,
    ) {
        out.fill(0.0);
        let world = state.link_poses[link] * point_in_link;
        let mut write = |col: usize, v: Vector3<f64>| out.column_mut(col).copy_from(&v);
        self.jacobian_columns(state, link, &world, &mut write);
    }

    /// Jacobians of many points at once: rows 3i..3i+3 of `out` are the Jacobian of point i
    /// (`(link, point in link frame)`), as in [`HandModel::point_jacobian`]. `out` is
    /// resized to (3n) × (6 + dof) only when its shape differs.
    pub fn point_jacobians<I>(&self, state: &KinematicState, points: I, out: &mut DMatrix<f64>)
    where
        I: IntoIterator<Item = (usize, Point3<f64>)>,
        I::IntoIter: ExactSizeIterator,
    {
        let points = points.into_iter();
        let rows = 3 * points.len();
        if out.shape() != (rows, self.jacobian_cols()) {
            *out = DMatrix::zeros(rows, self.jacobian_cols());
        } else {
            out.fill(0.0);
        }
        for (i, (link, p)) in points.enumerate() {
            let world = state.link_poses[link] * p;
            let mut write = |col: usize, v: Vector3<f64>| {
                out.fixed_view_mut::<3, 1>(3 * i, col).copy_from(&v);
            };
            self.jacobian_columns(state, link, &world, &mut write);
        }
    }

    /// Adds Jᵀ·`force` to `grad` (length 6 + dof) for the point at world position
    /// `point_world` fixed in `link`: the gradient contribution of a scalar whose derivative
    /// with respect to the point's world position is `force`. Allocation-free.
    pub fn add_jacobian_transpose(
        &self,
        state: &KinematicState,
        link: usize,
        point_world: &Point3<f64>,
        force: &Vector3<f64>,
        grad: &mut [f64],
    ) {
        let mut write = |col: usize, v: Vector3<f64>| grad[col] += v.dot(force);
        self.jacobian_columns(state, link, point_world, &mut write);
    }

    /// Calls `write(column, ∂x/∂coordinate)` for every non-zero Jacobian column of the world
    /// point `world` fixed in `link`.
    fn jacobian_columns(
        &self,
        state: &KinematicState,
        link: usize,
        world: &Point3<f64>,
        write: &mut impl FnMut(usize, Vector3<f64>),
    ) {
        let r = world - state.root_position();
        for axis in 0..3 {
            let e = Vector3::ith(axis, 1.0);
            write(axis, e);
            write(3 + axis, e.cross(&r));
        }
        for &k in &self.link_chains[link] {
            let a = state.joint_axes[k];
            let column = match self.dof_joint(k).kind {
                JointKind::Prismatic => a,
                _ => a.cross(&(world - state.joint_anchors[k])),
            };
            write(6 + k, column);
        }
    }

    /// The canonical open pose: every joint at 0 clamped into its limits (rad or m), then
    /// coupling followers computed from their leaders (clamped into their own limits), then
    /// closed loops closed over their dependent joints.
    pub fn canonical_pose(&self) -> Vec<f64> {
        let mut q = self.zero_pose();
        self.apply_couplings(&mut q);
        for (k, v) in q.iter_mut().enumerate() {
            let j = self.dof_joint(k);
            *v = v.clamp(j.lower, j.upper);
        }
        self.close_loops(&mut q);
        q
    }

    /// Every joint at 0 clamped into its limits (rad or m).
    fn zero_pose(&self) -> Vec<f64> {
        self.movable_joints
            .iter()
            .map(|&j| 0.0_f64.clamp(self.joints[j].lower, self.joints[j].upper))
            .collect()
    }

    /// How the loops close: dependents chosen at the zero pose with followers from their
    /// leaders. `None` without loops; the reason when they cannot be closed.
    pub(crate) fn build_loop_closure(
        &self,
    ) -> Option<std::result::Result<super::loops::LoopClosure, String>> {
        if self.loops.is_empty() {
            return None;
        }
        let mut at = self.zero_pose();
        self.apply_couplings(&mut at);
        super::loops::LoopClosure::new(self, &at)
    }

    /// The joints the loops set from the others (configuration indices; empty without
    /// loops).
    pub fn loop_dependent(&self) -> &[usize] {
        self.loop_closure().map_or(&[], |c| &c.dependent)
    }

    /// How the loops close, as the loader chose it once (`None` without loops).
    pub(crate) fn loop_closure(&self) -> Option<&super::loops::LoopClosure> {
        self.loop_closure.as_ref()
    }

    /// Closes the loops over their dependent joints, the others held; the largest anchor
    /// separation left (m; 0 without loops).
    pub fn close_loops(&self, q: &mut [f64]) -> f64 {
        self.loop_closure()
            .map_or(0.0, |closure| closure.close(self, q))
    }

    /// Sets every coupling follower (mimic, joint equality) from its leader, leaders first.
    /// Fixed tendons are constraints and are left alone.
    pub fn apply_couplings(&self, q: &mut [f64]) {
        self.apply_couplings_except(q, &HashSet::new());
    }

    fn apply_couplings_except(&self, q: &mut [f64], keep: &HashSet<usize>) {
        for c in &self.couplings {
            if let Some((f, value)) = c.follower_value(q)
                && !keep.contains(&f)
            {
                q[f] = value;
            }
        }
    }

    /// Configuration vector from joint values by name (rad or m). Joints not named take
    /// their canonical value, except coupling followers, which follow their leaders; a
    /// follower named explicitly keeps the given value. Closed loops are then closed: their
    /// dependent joints take the values the other joints imply (a tool that knows no loops
    /// may have written them apart). Unknown or fixed joint names and non-finite values are
    /// errors naming the joint.
    pub fn joint_vector(&self, values: &HashMap<String, f64>) -> Result<Vec<f64>> {
        let mut q = self.zero_pose();
        let mut given = HashSet::new();
        for (name, &value) in values {
            let k = self
                .joint_index(name)
                .ok_or_else(|| {
                    HoldfastError::new(
                        ErrorKind::InvalidArgument,
                        format!("unknown joint '{name}' (hand '{}')", self.name),
                    )
                })
                .and_then(|j| {
                    self.joints[j].dof_index.ok_or_else(|| {
                        HoldfastError::new(
                            ErrorKind::InvalidArgument,
                            format!("joint '{name}' is fixed and takes no value"),
                        )
                    })
                })?;
            if !value.is_finite() {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!("joint '{name}' has non-finite value {value}"),
                ));
            }
            q[k] = value;
            given.insert(k);
        }
        self.apply_couplings_except(&mut q, &given);
        self.close_loops(&mut q);
        Ok(q)
    }

    /// Joint values by name for configuration `q` (the inverse of [`HandModel::joint_vector`]).
    pub fn joint_map(&self, q: &[f64]) -> HashMap<String, f64> {
        self.movable_joints
            .iter()
            .zip(q)
            .map(|(&j, &v)| (self.joints[j].name.clone(), v))
            .collect()
    }

    fn check_dof(&self, q: &[f64]) -> Result<()> {
        if q.len() == self.dof() {
            Ok(())
        } else {
            Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "configuration has {} values, hand '{}' has {} movable joints",
                    q.len(),
                    self.name,
                    self.dof()
                ),
            ))
        }
    }
}

impl super::Joint {
    /// This joint's value in `q` (0 for fixed joints).
    fn dof_value(&self, q: &[f64]) -> f64 {
        self.dof_index.map_or(0.0, |k| q[k])
    }
}

impl super::Joint {
    /// Parent link frame → child link frame at joint value `value`:
    /// `origin · motion(value) · child_offset`, composed without full isometry products
    /// where the factors are pure rotations or translations (the FK hot path).
    #[inline]
    fn local_transform(&self, value: f64) -> Isometry3<f64> {
        let at_value = match self.kind {
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                self.origin.translation,
                self.origin.rotation * UnitQuaternion::from_axis_angle(&self.axis, value),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(
                    self.origin.translation.vector
                        + self.origin.rotation * (self.axis.into_inner() * value),
                ),
                self.origin.rotation,
            ),
            JointKind::Fixed => self.origin,
        };
        // URDF joints (and MJCF joints anchored at the body origin) have no offset.
        let offset = &self.child_offset;
        if offset.translation.vector == Vector3::zeros()
            && offset.rotation.coords == UnitQuaternion::identity().coords
        {
            at_value
        } else {
            at_value * self.child_offset
        }
    }
}
