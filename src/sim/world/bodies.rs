//! The hand links as Rapier bodies and colliders: welded links share a body, masses from the
//! file or the colliders, collision groups, and which link a collider belongs to.

use nalgebra::Isometry3;
use rapier3d_f64::prelude::*;

use crate::hand::HandModel;
use crate::math::{to_parry_pose, to_parry_vector};
use crate::sim::protocol::ProtocolParams;

use super::{SelfContactFilter, Sets};

/// The object's collision group; hand links use the other 31.
const OBJECT_GROUP: Group = Group::GROUP_1;

/// The object touches only the hand.
pub(super) const OBJECT_GROUPS: InteractionGroups = InteractionGroups::new(
    OBJECT_GROUP,
    OBJECT_GROUP.complement(),
    InteractionTestMode::And,
);

/// The collision groups of every hand link (index as in `HandModel::links`): each touches the
/// object and the links the self-contact filter allows it to touch. Link `l` is a member of
/// hand group `l mod 31` and accepts the groups of its allowed partners, so every allowed pair
/// passes (the filter hook still decides, and is exact); with at most 31 links no other pair
/// does. Rapier's broad phase drops a pair whose groups do not match before it becomes a
/// narrow-phase pair, while a pair only the hook refuses is revisited every step (Allegro:
/// 193 of 210 hand–hand pairs, most of them refused).
pub(super) fn hand_link_groups(
    links: usize,
    self_contacts: &SelfContactFilter,
) -> Vec<InteractionGroups> {
    let member = |l: usize| Group::from_bits_truncate(1 << (1 + l % 31));
    (0..links)
        .map(|a| {
            let partners = (0..links)
                .filter(|&b| self_contacts.allows(a, b))
                .fold(OBJECT_GROUP, |groups, b| groups | member(b));
            InteractionGroups::new(member(a), partners, InteractionTestMode::And)
        })
        .collect()
}

/// The farthest distance from `body`'s centre of mass to a point of its colliders' bounding
/// spheres (m).
pub(super) fn body_reach(
    bodies: &RigidBodySet,
    colliders: &ColliderSet,
    body: RigidBodyHandle,
) -> f64 {
    // (Rapier sums the additional mass properties into the body only at the first step)
    let mut body = bodies[body].clone();
    body.recompute_mass_properties_from_colliders(colliders);
    let com = body.center_of_mass();
    body.colliders()
        .iter()
        .map(|&c| {
            let collider = &colliders[c];
            let sphere = collider
                .shape()
                .compute_bounding_sphere(collider.position());
            (sphere.center() - com).length() + sphere.radius()
        })
        .fold(0.0, f64::max)
}

/// Collider user data of hand colliders: link index + 1 (0 marks the object).
pub(super) fn link_tag(link: usize) -> u128 {
    link as u128 + 1
}

/// The hand link of a collider, if it is a hand collider.
pub(crate) fn collider_link(colliders: &ColliderSet, handle: ColliderHandle) -> Option<usize> {
    colliders
        .get(handle)
        .and_then(|c| c.user_data.checked_sub(1))
        .map(|l| l as usize)
}

/// The link's mass, as (mass properties beside its colliders' in the link frame, density of
/// its colliders (kg/m³)): the file's inertial when given (colliders then weigh nothing),
/// else colliders at `link_density_kg_m3`, else a small ball of `massless_link_mass_kg` so
/// that the multibody's mass matrix stays invertible.
pub(super) fn link_mass(
    link: &crate::hand::Link,
    params: &ProtocolParams,
) -> (Option<MassProperties>, f64) {
    if let Some(inertial) = &link.inertial
        && inertial.mass > 0.0
    {
        let r = inertial.pose.rotation.to_rotation_matrix();
        let inertia = r.matrix() * inertial.inertia * r.matrix().transpose();
        let mprops = MassProperties::with_inertia_matrix(
            to_parry_vector(&inertial.pose.translation.vector),
            inertial.mass,
            Matrix::from_cols_array(
                inertia
                    .as_slice()
                    .try_into()
                    .expect("a 3×3 matrix has 9 entries"),
            ),
        );
        (Some(mprops), 0.0)
    } else if !link.shapes.is_empty() {
        (None, params.bodies.link_density_kg_m3)
    } else {
        let m = params.bodies.massless_link_mass_kg;
        let ball_inertia = 0.4 * m * 0.01 * 0.01; // solid ball of radius 1 cm
        let mprops = MassProperties::new(Vector::ZERO, m, Vector::splat(ball_inertia));
        (Some(mprops), 0.0)
    }
}

/// The hand's bodies: every link's weld host (index as in `HandModel::links`), its pose in its
/// host's frame, and its Rapier body (its host's).
pub(super) struct HandBodies {
    pub hosts: Vec<usize>,
    pub offsets: Vec<Isometry3<f64>>,
    pub link_bodies: Vec<RigidBodyHandle>,
}

/// Inserts the hand's bodies and colliders into `sets`, every link at `link_poses` (world);
/// with `static_hand` every body is fixed (the hand a rigid shape at its pose).
pub(super) fn insert_hand_bodies(
    sets: &mut Sets,
    hand: &HandModel,
    link_poses: &[Isometry3<f64>],
    static_hand: bool,
    params: &ProtocolParams,
) -> HandBodies {
    // Every link rides on the body of its weld host (links joined by fixed joints form
    // one rigid body, with their colliders and summed mass properties): the same rigid
    // mechanics, while Rapier's multibody work per substep grows with the links of a
    // multibody (Allegro's fingertips: 5 links per finger instead of 6). The root's body
    // is fixed; every movable joint from it starts its own multibody, rooted at a fixed
    // anchor body at the parent's pose. With the root fixed the fingers are dynamically
    // independent, so this is the same mechanics as one multibody for the whole hand, but
    // Rapier's dense mass matrix and its factorisation (per substep, cubic in the DoFs)
    // then cost per finger instead of per hand.
    // A link's weld host is its rigid body's link nearest the root.
    let hosts = hand.rigid_groups();
    // (exactly the identity for hosts, which moves nothing, not even in the last bit:
    // grasps near the edge of holding flip on such changes)
    let offsets: Vec<Isometry3<f64>> = (0..hand.links.len())
        .map(|l| match hosts[l] {
            host if host == l => Isometry3::identity(),
            host => link_poses[host].inverse() * link_poses[l],
        })
        .collect();
    let mut host_mass: Vec<Option<MassProperties>> = vec![None; hand.links.len()];
    let mut collider_densities = Vec::with_capacity(hand.links.len());
    for (index, link) in hand.links.iter().enumerate() {
        let (mass, density) = link_mass(link, params);
        collider_densities.push(density);
        if let Some(mass) = mass {
            let mass = mass.transform_by(&to_parry_pose(&offsets[index]));
            let host = &mut host_mass[hosts[index]];
            *host = Some(host.map_or(mass, |m| m + mass));
        }
    }
    let link_groups = hand_link_groups(hand.links.len(), &sets.self_contacts);
    let mut host_bodies = vec![None; hand.links.len()];
    for index in (0..hand.links.len()).filter(|&l| hosts[l] == l) {
        let builder = if index == hand.root || static_hand {
            RigidBodyBuilder::fixed()
        } else {
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .soft_ccd_prediction(params.contacts.ccd_prediction_m)
        }
        .pose(to_parry_pose(&link_poses[index]));
        let builder = match host_mass[index] {
            Some(mass) => builder.additional_mass_properties(mass),
            None => builder,
        };
        host_bodies[index] = Some(sets.bodies.insert(builder));
    }
    let link_bodies: Vec<RigidBodyHandle> = hosts
        .iter()
        .map(|&host| host_bodies[host].expect("every host has a body"))
        .collect();
    for (index, link) in hand.links.iter().enumerate() {
        for shape in &link.shapes {
            let (parry_shape, pose) = shape.parry_shape();
            let collider = ColliderBuilder::new(parry_shape.clone())
                .position(to_parry_pose(&(offsets[index] * pose)))
                .density(collider_densities[index])
                .friction(params.contacts.friction)
                .collision_groups(link_groups[index])
                .active_hooks(
                    ActiveHooks::FILTER_CONTACT_PAIRS | ActiveHooks::MODIFY_SOLVER_CONTACTS,
                )
                .user_data(link_tag(index));
            sets.colliders
                .insert_with_parent(collider, link_bodies[index], &mut sets.bodies);
        }
    }
    HandBodies {
        hosts,
        offsets,
        link_bodies,
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::fixture_hand;
    use super::*;

    /// The groups let through exactly the pairs the self-contact filter allows (the five-finger
    /// fixture has fewer than 32 links), and every link meets the object.
    #[test]
    fn collision_groups_pass_exactly_the_allowed_pairs() {
        let hand = fixture_hand("five_finger.xml");
        let links = hand.links.len();
        assert!(links <= 31, "{links} links");
        let mut q = hand.canonical_pose();
        // Close every joint halfway to its upper limit, so that fingers are near each other.
        for (k, v) in q.iter_mut().enumerate() {
            let j = hand.dof_joint(k);
            *v = 0.5 * (j.lower + j.upper);
        }
        let mut state = hand.new_state();
        hand.update_state(&Isometry3::identity(), &q, &mut state)
            .unwrap();
        let filter = SelfContactFilter::new(&hand, &state.link_poses);
        let groups = hand_link_groups(links, &filter);
        let mut allowed = 0;
        for a in 0..links {
            assert!(groups[a].test(OBJECT_GROUPS), "link {a} meets the object");
            for b in (0..links).filter(|&b| b != a) {
                assert_eq!(
                    groups[a].test(groups[b]),
                    filter.allows(a, b),
                    "links {a}, {b}"
                );
                allowed += usize::from(filter.allows(a, b));
            }
        }
        assert!(
            allowed > 0 && allowed < links * (links - 1),
            "{allowed} allowed pairs"
        );
    }
}
