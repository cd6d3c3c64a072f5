//! The Rapier world of one grasp: the hand as a multibody with its root fixed at the grasp
//! pose and one force-based PD motor per movable joint, the object as one dynamic body with
//! its convex decomposition. The object frame is the world frame.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::*;

use crate::error::Result;
use crate::hand::HandModel;
use crate::math::{from_parry_vector, to_parry_vector};

use super::protocol::{ProtocolParams, Sequence};

mod actuation;
mod bodies;
mod contacts;
mod joints;
mod object;
mod self_contact;
mod sets;
mod soft_contact;
mod tendons;

use actuation::FileDrive;
use bodies::*;
pub(crate) use contacts::{RawContact, merge_contacts};
use joints::*;
use object::insert_object;
pub(crate) use object::{ObjectBody, object_compound, prepare_decomposition};
pub(crate) use self_contact::SelfContactFilter;
pub(crate) use sets::Sets;
use sets::integration_parameters;
use soft_contact::SoftContacts;
pub(crate) use tendons::TendonWindow;
use tendons::tendon_windows;

/// One grasp's world and the handles needed to drive and read it.
#[derive(Clone)]
pub(crate) struct Scene {
    pub sets: Sets,
    pub object: RigidBodyHandle,
    pub object_collider: ColliderHandle,
    /// Rapier body of every hand link (index as in `HandModel::links`): its weld host's.
    pub link_bodies: Vec<RigidBodyHandle>,
    /// Reach of every link's body (index as `link_bodies`): the farthest distance from its
    /// centre of mass to a point of its colliders' bounding spheres (m).
    pub link_reach_m: Vec<f64>,
    /// Pose of every hand link in its body's frame.
    #[cfg(test)]
    pub link_offsets: Vec<Isometry3<f64>>,
    /// Motor of every configuration entry.
    pub motors: Vec<DofMotor>,
    /// The limited fixed tendons held as moving joint limits (none unless
    /// `ProtocolParams::enforce_tendons`).
    pub tendon_windows: Vec<TendonWindow>,
    /// Torsional friction at the hand–object patches (none unless
    /// `ProtocolParams::torsional_friction_m` > 0).
    pub soft_contacts: SoftContacts,
    /// The hand's closed loops, held by impulse joints (none for a static hand).
    pub loops: Vec<LoopAnchors>,
    /// The largest separation of a loop's anchors after any step so far (m).
    pub max_loop_gap_m: f64,
    /// The file's actuators, when they drive the hand (`MotorParams::file_actuation`).
    pub file_drive: Option<FileDrive>,
}

impl Scene {
    /// Builds the world: the hand at root pose `root` and configuration `q`, motors aiming at
    /// `targets` (rad or m, configuration order), the object at rest at the world origin.
    pub fn build(
        hand: &HandModel,
        object: &ObjectBody,
        root: &Isometry3<f64>,
        q: &[f64],
        targets: &[f64],
        params: &ProtocolParams,
    ) -> Result<Scene> {
        let mut link_poses = Vec::new();
        hand.forward_kinematics(root, q, &mut link_poses)?;
        let self_contacts = SelfContactFilter::new(hand, &link_poses);
        let mut sets = Sets::new(
            integration_parameters(params, !hand.loops.is_empty()),
            self_contacts,
        );
        let (object_body, object_collider) = insert_object(&mut sets, object, params);
        let static_hand = params.protocol.shape().sequence == Sequence::StaticHand;
        let HandBodies {
            hosts,
            offsets,
            link_bodies,
        } = insert_hand_bodies(&mut sets, hand, &link_poses, static_hand, params);
        let file_drives =
            (!static_hand && actuation::drives_by_file(hand, params)).then(|| hand.joint_drives());
        // Each tendon coupling keeps the tendon at its length in the grasp (within its range).
        let tendon_couplings: Option<Vec<(usize, usize, f64, f64)>> =
            file_drives.as_deref().map(|drives| {
                hand.tendon_couplings(drives)
                    .into_iter()
                    .map(|(f, l, c)| (f, l, c, q[f] - c * q[l]))
                    .collect()
            });
        let (motors, loops) = if static_hand {
            (Vec::new(), Vec::new())
        } else {
            let motors = insert_joints(
                &mut sets,
                hand,
                &link_poses,
                (&hosts, &offsets, &link_bodies),
                targets,
                params,
                tendon_couplings.as_deref(),
            )?;
            (
                motors,
                insert_loops(&mut sets, hand, &offsets, &link_bodies),
            )
        };

        let link_reach_m = link_bodies
            .iter()
            .map(|&h| body_reach(&sets.bodies, &sets.colliders, h))
            .collect();
        let mut scene = Scene {
            sets,
            object: object_body,
            object_collider,
            link_bodies,
            link_reach_m,
            #[cfg(test)]
            link_offsets: offsets,
            motors,
            // (a static hand has no joints to limit)
            tendon_windows: if params.motors.enforce_tendons && !static_hand {
                // (a tendon the file's actuation holds as a coupling needs no window)
                let coupled: Vec<usize> = tendon_couplings
                    .as_deref()
                    .map_or(Vec::new(), |t| t.iter().map(|c| c.0).collect());
                tendon_windows(hand)
                    .into_iter()
                    .filter(|w| !coupled.contains(&w.joint))
                    .collect()
            } else {
                Vec::new()
            },
            soft_contacts: SoftContacts::new(params),
            loops,
            max_loop_gap_m: 0.0,
            file_drive: file_drives
                .as_deref()
                .map(|drives| FileDrive::new(hand, drives, q, targets, params)),
        };
        if let Some(drive) = &scene.file_drive {
            drive.apply_motors(&mut scene.sets.multibody_joints, &scene.motors);
        }
        scene.set_configuration(q);
        Ok(scene)
    }

    /// Releases the object: from now on it is a dynamic body. With `cold_start` its first
    /// step as one starts the contacts from zero impulse: impulses that pressed the fingers
    /// against the fixed object are no measure of what it takes to hold the free one (a link
    /// that cannot yield, such as a thumb base penetrating the object, accumulates thousands
    /// of newtons against a fixed body, which warm-starting then fires into the free object).
    pub fn release_object(&mut self, cold_start: bool) {
        self.sets.bodies[self.object].set_body_type(RigidBodyType::Dynamic, true);
        self.sets.cold_start = cold_start;
    }

    /// Adds `force` (N, world frame) at the object's centre of mass to every following step
    /// (Rapier keeps a body's user forces until they are reset).
    pub fn push_object(&mut self, force: Vector3<f64>) {
        self.sets.bodies[self.object].add_force(to_parry_vector(&force), true);
    }

    /// Current joint values (rad or m, configuration order).
    pub fn joint_values(&self) -> Vec<f64> {
        (0..self.motors.len())
            .map(|k| self.joint_value(k))
            .collect()
    }

    /// Current rates of the configuration entries (rad/s or m/s).
    pub fn joint_rates(&self) -> Vec<f64> {
        self.motors
            .iter()
            .map(|motor| {
                let (mb, id) = self
                    .sets
                    .multibody_joints
                    .get(motor.handle)
                    .expect("motor joints exist");
                let link = mb.link(id).expect("motor links exist");
                mb.joint_velocity(link)[0]
            })
            .collect()
    }

    /// Current value of configuration entry `k` (rad or m).
    fn joint_value(&self, k: usize) -> f64 {
        let motor = &self.motors[k];
        let (mb, id) = self
            .sets
            .multibody_joints
            .get(motor.handle)
            .expect("motor joints exist");
        mb.link(id).expect("motor links exist").joint().coords()[motor.coord]
    }

    /// World pose of hand link `link`'s frame (m).
    #[cfg(test)]
    pub fn link_pose(&self, link: usize) -> Isometry3<f64> {
        crate::math::from_parry_pose(self.sets.bodies[self.link_bodies[link]].position())
            * self.link_offsets[link]
    }

    /// World position of the object's centre of mass (m).
    pub fn object_com(&self) -> Point3<f64> {
        Point3::from(from_parry_vector(
            self.sets.bodies[self.object].center_of_mass(),
        ))
    }

    /// World orientation of the object.
    pub fn object_rotation(&self) -> UnitQuaternion<f64> {
        crate::math::from_parry_pose(self.sets.bodies[self.object].position()).rotation
    }

    /// Mass of the object body (kg).
    pub fn object_mass(&self) -> f64 {
        self.sets.bodies[self.object].mass()
    }

    /// One step under `gravity` (m/s²); false when the world is unstable: Rapier failed
    /// ([`Sets::step`]) or a body is out of bounds ([`Scene::within_bounds`]).
    pub fn step(
        &mut self,
        pipeline: &mut PhysicsPipeline,
        gravity: Vector3<f64>,
        params: &ProtocolParams,
    ) -> bool {
        self.limit_tendons();
        self.apply_tendon_torques();
        if self.soft_contacts.enabled() {
            let patches = merge_contacts(&self.solver_contacts(), params);
            self.soft_contacts.update(
                &patches,
                &self.link_bodies,
                self.object,
                &self.sets.bodies,
                &mut self.sets.impulse_joints,
                params,
            );
        }
        let stable = self.sets.step(pipeline, gravity) && self.within_bounds(params);
        if !self.loops.is_empty() {
            self.max_loop_gap_m = self.max_loop_gap_m.max(self.loop_gap());
        }
        stable
    }

    /// Whether the object and every hand link are within `bounds_radius_m` of the origin, the
    /// object no faster than `max_object_speed_m_s` (when > 0) and no point of a hand link
    /// faster than `max_link_speed_m_s` (when > 0; link velocities must be finite in any case).
    /// Rapier 0.36.1 quarantines bodies whose pose goes non-finite, but not multibody links
    /// whose velocities diverge while their joint coordinates, and so their poses, stay bounded
    /// (the protocol documentation's link speed check).
    pub fn within_bounds(&self, params: &ProtocolParams) -> bool {
        let bodies = &self.sets.bodies;
        let max_speed = params.stability.max_object_speed_m_s;
        let max_link_speed = params.stability.max_link_speed_m_s;
        let inside = |h: RigidBodyHandle| {
            let t = bodies[h].translation();
            t.is_finite() && t.length() <= params.stability.bounds_radius_m
        };
        (max_speed == 0.0 || bodies[self.object].linvel().length() <= max_speed)
            && inside(self.object)
            && self
                .link_bodies
                .iter()
                .zip(&self.link_reach_m)
                .all(|(&h, reach)| {
                    let body = &bodies[h];
                    // bounds a point's speed; infinite or NaN once a component overflows
                    let speed = body.linvel().length() + body.angvel().length() * reach;
                    inside(h)
                        && speed.is_finite()
                        && (max_link_speed == 0.0 || speed <= max_link_speed)
                })
    }
}

#[cfg(test)]
pub(crate) mod test_support;

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;
    use crate::hand::HandLoadOptions;
    use crate::sim::StabilityParams;

    /// The multibody starts where the hand model's forward kinematics puts every link, and
    /// the object weighs what the protocol says.
    #[test]
    fn built_world_matches_forward_kinematics_and_object_mass() {
        let hand = fixture_hand("three_finger.urdf");
        let object = fixture_object("box.stl");
        let params = ProtocolParams::default();
        let body = ObjectBody::new(&object, &params).unwrap();
        let root = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, 0.2, -0.1));
        let q: Vec<f64> = (0..hand.dof()).map(|k| 0.1 + 0.05 * k as f64).collect();
        let scene = Scene::build(&hand, &body, &root, &q, &q, &params).unwrap();
        let mut fk = Vec::new();
        hand.forward_kinematics(&root, &q, &mut fk).unwrap();
        for (l, pose) in fk.iter().enumerate() {
            let sim = scene.link_pose(l);
            assert!(
                (sim.translation.vector - pose.translation.vector).norm() < 1e-9,
                "link {l}"
            );
            assert!(sim.rotation.angle_to(&pose.rotation) < 1e-9, "link {l}");
        }
        let values = scene.joint_values();
        for (a, b) in values.iter().zip(&q) {
            assert!((a - b).abs() < 1e-9, "{values:?} vs {q:?}");
        }
        assert!((scene.object_mass() - 0.1).abs() < 1e-12);
    }

    /// An object flung faster than `max_object_speed_m_s` (v5: 10 m/s) makes the world unstable
    /// even inside the bounds radius; with the check off (0, v1–v4) only the radius counts.
    /// Hand links have a looser check in every version: no point of a link faster than
    /// `max_link_speed_m_s` (light fingers swing to their targets at up to about 20 m/s in the
    /// squeeze of grasps that hold) and, even with that limit off, finite velocities.
    #[test]
    fn a_flung_object_is_out_of_bounds_from_v5() {
        let hand = fixture_hand("parallel_jaw.urdf");
        let object = fixture_object("box.stl");
        let v5 = ProtocolParams::named("six_axis_gravity/v5").unwrap();
        let v4 = ProtocolParams::named("six_axis_gravity/v4").unwrap();
        let body = ObjectBody::new(&object, &v5).unwrap();
        let root = Isometry3::translation(0.0, 0.0, -0.3);
        let q = vec![0.02; hand.dof()];
        let mut scene = Scene::build(&hand, &body, &root, &q, &q, &v5).unwrap();
        scene.release_object(true);
        assert!(scene.within_bounds(&v5) && scene.within_bounds(&v4));
        let object_body = scene.object;
        for (speed, v5_sane) in [(9.0, true), (11.0, false)] {
            scene.sets.bodies[object_body].set_linvel(Vector::new(0.0, speed, 0.0), true);
            assert_eq!(scene.within_bounds(&v5), v5_sane, "{speed} m/s");
            assert!(scene.within_bounds(&v4), "{speed} m/s");
        }
        scene.sets.bodies[object_body].set_linvel(Vector::ZERO, true);
        let finger = *scene.link_bodies.last().unwrap();
        assert!(scene.sets.bodies[finger].is_dynamic());
        let reach = scene.link_reach_m[hand.links.len() - 1];
        assert!(reach > 0.005 && reach < 0.1, "{reach}");
        let unlimited = ProtocolParams {
            stability: StabilityParams {
                max_link_speed_m_s: 0.0,
                ..v5.stability.clone()
            },
            ..v5.clone()
        };
        // a point of the link at 990 and 1010 m/s, then overflowed
        for (spin, sane) in [(990.0, true), (1010.0, false)] {
            scene.sets.bodies[finger].set_angvel(Vector::new(0.0, spin / reach, 0.0), true);
            assert_eq!(scene.within_bounds(&v5), sane, "{spin}");
            assert_eq!(scene.within_bounds(&v4), sane, "{spin}");
            assert!(scene.within_bounds(&unlimited), "{spin}");
        }
        for overflowed in [Vector::new(0.0, f64::INFINITY, 0.0), Vector::NAN] {
            scene.sets.bodies[finger].set_angvel(overflowed, true);
            assert!(!scene.within_bounds(&v5) && !scene.within_bounds(&unlimited));
        }
    }

    /// A fingertip on a fixed joint rides on its finger's body: at the forward-kinematics pose,
    /// with no multibody link of its own, and the body carries both links' masses at their
    /// combined centre of mass.
    #[test]
    fn a_welded_fingertip_shares_its_finger_body() {
        let urdf = r#"<robot name="finger">
  <link name="palm"><collision><geometry><box size="0.1 0.1 0.02"/></geometry></collision></link>
  <link name="proximal"><inertial><origin xyz="0 0 0.02"/><mass value="0.04"/>
    <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.02 0.02 0.04"/></geometry></collision></link>
  <link name="tip"><inertial><origin xyz="0 0.01 0"/><mass value="0.01"/>
    <inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.01"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="palm"/><child link="proximal"/><origin xyz="0 0 0.01"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="weld" type="fixed"><parent link="proximal"/><child link="tip"/>
    <origin xyz="0 0 0.05" rpy="0.3 0 0"/></joint>
</robot>"#;
        let hand = HandModel::from_urdf_str(urdf, ".", &HandLoadOptions::default()).unwrap();
        let (proximal, tip) = (
            hand.link_index("proximal").unwrap(),
            hand.link_index("tip").unwrap(),
        );
        let object = fixture_object("sphere.obj");
        let params = ProtocolParams::default();
        let body = ObjectBody::new(&object, &params).unwrap();
        let root = Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.2, -0.1, 0.4));
        let q = [0.4];
        let scene = Scene::build(&hand, &body, &root, &q, &q, &params).unwrap();
        let mut fk = Vec::new();
        hand.forward_kinematics(&root, &q, &mut fk).unwrap();
        for (l, pose) in fk.iter().enumerate() {
            let sim = scene.link_pose(l);
            assert!((sim.translation.vector - pose.translation.vector).norm() < 1e-12);
            assert!(sim.rotation.angle_to(&pose.rotation) < 1e-12, "link {l}");
        }
        assert_eq!(scene.link_bodies[tip], scene.link_bodies[proximal]);
        let multibodies: Vec<usize> = scene
            .sets
            .multibody_joints
            .multibodies()
            .map(|mb| mb.num_links())
            .collect();
        assert_eq!(multibodies, vec![2], "anchor and proximal only");
        let mut finger = scene.sets.bodies[scene.link_bodies[proximal]].clone();
        // (Rapier sums the additional mass properties into the body at the first step)
        finger.recompute_mass_properties_from_colliders(&scene.sets.colliders);
        assert!((finger.mass() - 0.05).abs() < 1e-12, "{}", finger.mass());
        let com = |l: usize, local: Vector3<f64>| fk[l] * nalgebra::Point3::from(local);
        let expected = (com(proximal, Vector3::new(0.0, 0.0, 0.02)).coords * 0.04
            + com(tip, Vector3::new(0.0, 0.01, 0.0)).coords * 0.01)
            / 0.05;
        let actual = crate::math::from_parry_vector(finger.center_of_mass());
        assert!((actual - expected).norm() < 1e-12, "{actual} vs {expected}");
        // reach: the box's bounding sphere (its half-diagonal) or the tip's sphere, from the
        // combined centre of mass
        let box_reach: f64 = (com(proximal, Vector3::new(0.0, 0.0, 0.02)).coords - expected).norm()
            + Vector3::new(0.01, 0.01, 0.02).norm();
        let tip_reach = (fk[tip].translation.vector - expected).norm() + 0.01;
        let reach = scene.link_reach_m[proximal];
        assert!((reach - box_reach.max(tip_reach)).abs() < 1e-12, "{reach}");
        assert_eq!(reach, scene.link_reach_m[tip]);
    }
}
