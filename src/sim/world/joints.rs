//! The hand's movable joints as multibody joints: limits, force-based PD motors, passive
//! damping, and couplings held as constraints on request.

use nalgebra::Isometry3;
use rapier3d_f64::prelude::*;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::{HandModel, JointKind, LoopKind};
use crate::math::{to_parry_pose, to_parry_vector};
use crate::sim::protocol::ProtocolParams;

use super::*;

/// The motor of one configuration entry.
#[derive(Clone, Copy)]
pub(crate) struct DofMotor {
    pub handle: MultibodyJointHandle,
    /// Index into `Joint::coords()` (0 linear x, 3 angular x).
    pub coord: usize,
}

/// Rapier axis and coordinate index of a joint kind's free DoF (local x of the joint frame).
pub(super) fn joint_axis(kind: JointKind) -> (JointAxis, usize) {
    match kind {
        JointKind::Prismatic => (JointAxis::LinX, 0),
        _ => (JointAxis::AngX, 3),
    }
}

/// The multibody group of every configuration entry's subtree (the subtrees hanging from the
/// fixed root, named by the configuration index of their first joint) when linear couplings
/// tie it, transitively, to other subtrees: they then share a multibody. `None` for a subtree
/// that keeps one of its own.
pub(super) fn shared_subtree_groups(
    hand: &HandModel,
    hosts: &[usize],
    couplings: &[(usize, usize, f64, f64)],
) -> Vec<Option<usize>> {
    let subtree: Vec<usize> = (0..hand.dof())
        .map(|k| {
            let child = hand.joints[hand.movable_joints[k]].child;
            hand.link_chains[child]
                .iter()
                .copied()
                .find(|&c| hosts[hand.dof_joint(c).parent] == hand.root)
                .expect("every chain starts at a joint on the root")
        })
        .collect();
    // Union–find over subtrees, each set named by its smallest member.
    let mut parent: Vec<usize> = (0..hand.dof()).collect();
    let find = |parent: &[usize], mut k: usize| {
        while parent[k] != k {
            k = parent[k];
        }
        k
    };
    let mut shared = vec![false; hand.dof()];
    for &(follower, leader, ..) in couplings {
        let a = find(&parent, subtree[follower]);
        let b = find(&parent, subtree[leader]);
        if a != b {
            parent[a.max(b)] = a.min(b);
            shared[a.min(b)] = true;
        }
    }
    subtree
        .iter()
        .map(|&t| Some(find(&parent, t)).filter(|&g| shared[g]))
        .collect()
}

/// Sets the passive damping of one joint's DoF in its multibody from the protocol (Rapier
/// gives every new DoF its own default, which the protocol names).
pub(super) fn set_joint_damping(
    joints: &mut MultibodyJointSet,
    motor: &DofMotor,
    kind: JointKind,
    params: &ProtocolParams,
) {
    let (mb, id) = joints.get_mut(motor.handle).expect("motor joints exist");
    // One free DoF per hand joint: its generalized index is the link's assembly id.
    let dof = mb.link(id).expect("motor links exist").assembly_id();
    mb.damping_mut()[dof] = match kind {
        JointKind::Prismatic => params.motors.prismatic_joint_damping_ns_per_m,
        _ => params.motors.revolute_joint_damping_nms_per_rad,
    };
}

/// The Rapier joint of hand joint `ji`, attached to a parent body whose frame sees the parent
/// link at `parent_offset`: free DoF along the local x of a joint frame whose x is the joint
/// axis, limits from the file, a force-based PD motor aiming at the joint's target, and no
/// contacts between the two links it connects.
pub(super) fn multibody_joint(
    hand: &HandModel,
    ji: usize,
    parent_offset: &Isometry3<f64>,
    targets: &[f64],
    params: &ProtocolParams,
) -> GenericJoint {
    let joint = &hand.joints[ji];
    let align = Rotation::from_rotation_arc(Vector::X, to_parry_vector(&joint.axis));
    let frame1 = to_parry_pose(&(parent_offset * joint.origin)) * Pose::from_rotation(align);
    let frame2 = to_parry_pose(&joint.child_offset.inverse()) * Pose::from_rotation(align);
    let mask = match joint.kind {
        JointKind::Revolute | JointKind::Continuous => JointAxesMask::LOCKED_REVOLUTE_AXES,
        JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
        JointKind::Fixed => JointAxesMask::LOCKED_FIXED_AXES,
    };
    let mut data = GenericJointBuilder::new(mask)
        .local_frame1(frame1)
        .local_frame2(frame2)
        .contacts_enabled(false)
        .build();
    let Some(k) = joint.dof_index else {
        return data;
    };
    let (axis, _) = joint_axis(joint.kind);
    if joint.lower.is_finite() && joint.upper.is_finite() {
        data.set_limits(axis, [joint.lower, joint.upper]);
    }
    let (stiffness, damping, default_max) = match joint.kind {
        JointKind::Prismatic => (
            params.motors.prismatic_stiffness_n_per_m,
            params.motors.prismatic_damping_ns_per_m,
            params.motors.prismatic_max_force_n,
        ),
        _ => (
            params.motors.revolute_stiffness_nm_per_rad,
            params.motors.revolute_damping_nms_per_rad,
            params.motors.revolute_max_torque_nm,
        ),
    };
    let max_force = match joint.effort {
        Some(effort) if params.motors.use_file_effort_limits && effort > 0.0 => effort,
        _ => default_max,
    };
    data.set_motor_model(axis, MotorModel::ForceBased);
    data.set_motor_position(axis, targets[k], stiffness, damping);
    data.set_motor_max_force(axis, max_force);
    data
}

impl Scene {
    /// Aims every motor at `targets` (rad or m, configuration order) from the next step on
    /// (through the file's actuators when they drive the hand).
    pub fn set_motor_targets(&mut self, targets: &[f64]) {
        if self.aim_file_drive(targets) {
            return;
        }
        for (motor, &target) in self.motors.iter().zip(targets) {
            let (mb, id) = self
                .sets
                .multibody_joints
                .get_mut(motor.handle)
                .expect("motor joints exist");
            let axis = if motor.coord == 0 {
                JointAxis::LinX
            } else {
                JointAxis::AngX
            };
            mb.link_mut(id)
                .expect("motor links exist")
                .joint
                .data
                .motors[axis as usize]
                .target_pos = target;
        }
    }

    /// Puts every multibody at configuration `q` (from the zero coordinates it is built
    /// with) and moves the link bodies there, so the first step sees the hand where it is.
    pub(super) fn set_configuration(&mut self, q: &[f64]) {
        let joints = &mut self.sets.multibody_joints;
        let mut displacements: Vec<(MultibodyIndex, Vec<f64>)> = Vec::new();
        for (motor, value) in self.motors.iter().zip(q) {
            let child = joints
                .get(motor.handle)
                .and_then(|(mb, id)| mb.link(id))
                .expect("motor joints belong to a hand multibody")
                .rigid_body_handle();
            let link = *joints
                .rigid_body_link(child)
                .expect("motor links belong to a hand multibody");
            let entry = match displacements.iter().position(|(i, _)| *i == link.multibody) {
                Some(at) => at,
                None => {
                    let ndofs = joints
                        .get_multibody_mut(link.multibody)
                        .expect("the link's multibody exists")
                        .ndofs();
                    displacements.push((link.multibody, vec![0.0; ndofs]));
                    displacements.len() - 1
                }
            };
            let mb = joints
                .get_multibody_mut(link.multibody)
                .expect("the link's multibody exists");
            let assembly_id = mb.link(link.id).expect("the link exists").assembly_id();
            displacements[entry].1[assembly_id] = *value;
        }
        for (index, displacement) in displacements {
            let mb = joints
                .get_multibody_mut(index)
                .expect("the link's multibody exists");
            mb.apply_displacements(&displacement);
            mb.forward_kinematics(&self.sets.bodies, true);
            mb.update_rigid_bodies(&mut self.sets.bodies, true);
        }
    }
}

/// Inserts every movable joint of `hand` as a multibody joint (a multibody per subtree on the
/// fixed root, on a fixed anchor at its parent's pose; subtrees tied by couplings held as
/// constraints share one), the couplings, and the protocol's passive damping.
/// `file_couplings`: when the file's actuators drive the hand, its two-joint tendons held as
/// couplings (`(follower, leader, coefficient, offset)`); its linear couplings are then
/// constraints too. `bodies`: the
/// links' weld hosts, poses in their hosts' frames and Rapier bodies. The motor of every
/// configuration entry.
pub(super) fn insert_joints(
    sets: &mut Sets,
    hand: &HandModel,
    link_poses: &[Isometry3<f64>],
    (hosts, offsets, link_bodies): (&[usize], &[Isometry3<f64>], &[RigidBodyHandle]),
    targets: &[f64],
    params: &ProtocolParams,
    file_couplings: Option<&[(usize, usize, f64, f64)]>,
) -> Result<Vec<DofMotor>> {
    // Linear couplings (mimic, linear joint equality) held as constraints between two
    // coordinates of one multibody (`constrain_couplings`, or the file's actuators drive the
    // hand: its followers then have no motor of their own): the subtrees they tie share one.
    let mut exact_couplings: Vec<(usize, usize, f64, f64)> =
        if params.motors.constrain_couplings || file_couplings.is_some() {
            hand.linear_couplings()
        } else {
            Vec::new()
        };
    if let Some(tendons) = file_couplings {
        exact_couplings.extend_from_slice(tendons);
    }
    let shared_groups = shared_subtree_groups(hand, hosts, &exact_couplings);
    let loop_dependent = hand.loop_dependent();
    let mut group_anchors: Vec<Option<(RigidBodyHandle, usize)>> = vec![None; hand.dof()];
    let mut joint_handles = vec![None; hand.joints.len()];
    for &ji in &hand.topological_order {
        let joint = &hand.joints[ji];
        if hosts[joint.child] != joint.child {
            continue; // welded: no joint
        }
        // The joint's frame on the parent side, relative to the body it is attached to.
        let (parent_body, parent_offset) = if hosts[joint.parent] == hand.root {
            let group = joint.dof_index.and_then(|k| shared_groups[k]);
            match group.and_then(|g| group_anchors[g]) {
                Some((anchor, anchor_link)) => {
                    let offset = if anchor_link == joint.parent {
                        Isometry3::identity()
                    } else {
                        link_poses[anchor_link].inverse() * link_poses[joint.parent]
                    };
                    (anchor, offset)
                }
                None => {
                    let anchor =
                        RigidBodyBuilder::fixed().pose(to_parry_pose(&link_poses[joint.parent]));
                    let anchor = sets.bodies.insert(anchor);
                    if let Some(g) = group {
                        group_anchors[g] = Some((anchor, joint.parent));
                    }
                    (anchor, Isometry3::identity())
                }
            }
        } else {
            (link_bodies[joint.parent], offsets[joint.parent])
        };
        let mut data = multibody_joint(hand, ji, &parent_offset, targets, params);
        if joint.dof_index.is_some_and(|k| loop_dependent.contains(&k)) {
            // A joint a loop sets is carried by the mechanism, not driven: a motor of its
            // own would fight the loop's joint wherever the fingers are held off their targets.
            data.set_motor_max_force(joint_axis(joint.kind).0, 0.0);
        }
        let handle = sets
            .multibody_joints
            .insert(parent_body, link_bodies[joint.child], data, true)
            .ok_or_else(|| {
                HoldfastError::new(
                    ErrorKind::InvalidHand,
                    format!("joint '{}' closes a loop in the multibody", joint.name),
                )
            })?;
        joint_handles[ji] = Some(handle);
    }
    let motors: Vec<DofMotor> = hand
        .movable_joints
        .iter()
        .map(|&ji| DofMotor {
            handle: joint_handles[ji].expect("every joint was inserted"),
            coord: joint_axis(hand.joints[ji].kind).1,
        })
        .collect();
    for &(follower, leader, coeff, offset) in &exact_couplings {
        let link = |k: usize| {
            let child = hand.joints[hand.movable_joints[k]].child;
            *sets
                .multibody_joints
                .rigid_body_link(link_bodies[child])
                .expect("movable joints' children are multibody links")
        };
        let (leader_link, follower_link) = (link(leader), link(follower));
        assert_eq!(
            leader_link.multibody, follower_link.multibody,
            "coupled subtrees share a multibody"
        );
        sets.multibody_joints
            .get_multibody_mut(leader_link.multibody)
            .expect("the link's multibody exists")
            .add_dof_coupling(MultibodyDofCoupling {
                link1: leader_link.id,
                dof1: 0,
                axis1: motors[leader].coord,
                link2: follower_link.id,
                dof2: 0,
                axis2: motors[follower].coord,
                coeff,
                offset,
            });
    }
    for (motor, &ji) in motors.iter().zip(&hand.movable_joints) {
        set_joint_damping(
            &mut sets.multibody_joints,
            motor,
            hand.joints[ji].kind,
            params,
        );
    }
    Ok(motors)
}

/// Closes the hand's loops ([`crate::hand::LoopConstraint`]): an impulse joint between the
/// two links' bodies, spherical for a connect (the anchors coincide, the links turn freely
/// about them) and fixed for a weld (link b keeps its pose in link a's frame). A multibody is
/// a tree and cannot close a loop itself; an impulse joint between two of its links (or two
/// multibodies' links) is solved with the contacts, the links stay reduced-coordinate.
/// `offsets`: every link's pose in its body's frame. Returns each loop's anchors as bodies
/// see them, to measure how well the joints hold.
pub(super) fn insert_loops(
    sets: &mut Sets,
    hand: &HandModel,
    offsets: &[Isometry3<f64>],
    link_bodies: &[RigidBodyHandle],
) -> Vec<LoopAnchors> {
    hand.loops
        .iter()
        .map(|l| {
            let (mask, frame_a, frame_b) = match l.kind {
                LoopKind::Connect => (
                    JointAxesMask::LOCKED_SPHERICAL_AXES,
                    offsets[l.link_a] * nalgebra::Translation3::from(l.anchor_a.coords),
                    offsets[l.link_b] * nalgebra::Translation3::from(l.anchor_b.coords),
                ),
                LoopKind::Weld => (
                    JointAxesMask::LOCKED_FIXED_AXES,
                    offsets[l.link_a]
                        * Isometry3::from_parts(l.anchor_a.coords.into(), l.rotation_ab),
                    offsets[l.link_b] * nalgebra::Translation3::from(l.anchor_b.coords),
                ),
            };
            let data = GenericJointBuilder::new(mask)
                .local_frame1(to_parry_pose(&frame_a))
                .local_frame2(to_parry_pose(&frame_b))
                .contacts_enabled(false)
                .build();
            let (body_a, body_b) = (link_bodies[l.link_a], link_bodies[l.link_b]);
            sets.impulse_joints.insert(body_a, body_b, data, true);
            LoopAnchors {
                body_a,
                body_b,
                anchor_a: offsets[l.link_a] * l.anchor_a,
                anchor_b: offsets[l.link_b] * l.anchor_b,
            }
        })
        .collect()
}

/// A loop's two anchors, each in its body's frame (m).
#[derive(Clone, Copy)]
pub(crate) struct LoopAnchors {
    pub body_a: RigidBodyHandle,
    pub body_b: RigidBodyHandle,
    pub anchor_a: nalgebra::Point3<f64>,
    pub anchor_b: nalgebra::Point3<f64>,
}

impl Scene {
    /// The largest separation of a loop's anchors now (m; 0 without loops).
    pub fn loop_gap(&self) -> f64 {
        let world = |body: RigidBodyHandle, anchor: &nalgebra::Point3<f64>| {
            crate::math::from_parry_pose(self.sets.bodies[body].position()) * anchor
        };
        self.loops
            .iter()
            .map(|l| (world(l.body_a, &l.anchor_a) - world(l.body_b, &l.anchor_b)).norm())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::super::Scene;
    use super::super::test_support::*;
    use super::*;
    use crate::sim::MotorParams;

    /// Every joint's passive damping is the protocol's: by default Rapier's own (0.1 N·m·s/rad
    /// for revolute DoFs, 0 for prismatic ones), else as set.
    #[test]
    fn joint_damping_is_the_protocols() {
        let object = fixture_object("box.stl");
        let root = Isometry3::translation(0.0, 0.0, 0.5);
        let custom = ProtocolParams {
            motors: MotorParams {
                revolute_joint_damping_nms_per_rad: 0.3,
                prismatic_joint_damping_ns_per_m: 5.0,
                ..Default::default()
            },
            ..ProtocolParams::default()
        };
        for (name, kind) in [
            ("three_finger.urdf", JointKind::Revolute),
            ("parallel_jaw.urdf", JointKind::Prismatic),
        ] {
            let hand = fixture_hand(name);
            for (params, expected) in [
                (
                    ProtocolParams::default(),
                    if kind == JointKind::Prismatic {
                        0.0
                    } else {
                        0.1
                    },
                ),
                (
                    custom.clone(),
                    if kind == JointKind::Prismatic {
                        5.0
                    } else {
                        0.3
                    },
                ),
            ] {
                let body = ObjectBody::new(&object, &params).unwrap();
                let q = hand.canonical_pose();
                let scene = Scene::build(&hand, &body, &root, &q, &q, &params).unwrap();
                let mut checked = 0;
                for (motor, &ji) in scene.motors.iter().zip(&hand.movable_joints) {
                    if hand.joints[ji].kind != kind {
                        continue;
                    }
                    checked += 1;
                    let (mb, id) = scene.sets.multibody_joints.get(motor.handle).unwrap();
                    let dof = mb.link(id).unwrap().assembly_id();
                    assert_eq!(
                        mb.damping()[dof],
                        expected,
                        "{name}: {}",
                        hand.joints[ji].name
                    );
                }
                assert!(checked >= 2, "{name}: {checked} joints");
            }
        }
    }

    /// With `constrain_couplings` a mimic coupling is a constraint: the three-finger's scissors
    /// (c = −b) share a multibody (finger a keeps its own), and with both motors aimed the same
    /// way (b and c at +0.2 rad, which the mimic forbids) the coupling holds c = −b within
    /// 1 mrad; by default each finger is its own multibody and c follows its own motor.
    #[test]
    fn a_mimic_coupling_holds_as_a_constraint_on_request() {
        let hand = fixture_hand("three_finger.urdf");
        let object = fixture_object("box.stl");
        let dof = |name: &str| {
            hand.joints[hand.joint_index(name).unwrap()]
                .dof_index
                .unwrap()
        };
        let (a, b, c) = (
            dof("finger_a_proximal_joint"),
            dof("finger_b_scissor"),
            dof("finger_c_scissor"),
        );
        let root = Isometry3::translation(0.0, 0.0, 0.5); // far from the object
        for (name, held) in [("constrained", true), ("default", false)] {
            let params = ProtocolParams {
                motors: MotorParams {
                    constrain_couplings: held,
                    ..Default::default()
                },
                ..ProtocolParams::default()
            };
            let body = ObjectBody::new(&object, &params).unwrap();
            let q = hand.canonical_pose();
            let mut targets = q.clone();
            (targets[b], targets[c]) = (0.2, 0.2);
            let mut scene = Scene::build(&hand, &body, &root, &q, &targets, &params).unwrap();
            let multibody = |k: usize| {
                let child = hand.joints[hand.movable_joints[k]].child;
                scene
                    .sets
                    .multibody_joints
                    .rigid_body_link(scene.link_bodies[child])
                    .unwrap()
                    .multibody
            };
            assert_eq!(multibody(b) == multibody(c), held, "{name}");
            assert_ne!(multibody(a), multibody(b), "{name}");
            let q = run_one_second(&mut scene, &params, name);
            if held {
                assert!((q[c] + q[b]).abs() < 1e-3, "{name}: b {} c {}", q[b], q[c]);
            } else {
                assert!(
                    (q[b] - 0.2).abs() < 0.01 && (q[c] - 0.2).abs() < 0.01,
                    "{name}: {q:?}"
                );
            }
        }
    }
}
