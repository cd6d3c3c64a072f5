//! The object's simulation body: its convex hulls (limited in vertices) and its mass.

use rapier3d_f64::prelude::*;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::math::to_parry_point;
use crate::mesh::ObjectModel;
use crate::sim::protocol::ProtocolParams;

use super::Sets;
use super::bodies::OBJECT_GROUPS;

/// The object's simulation geometry and mass, built once per batch and shared by every world.
#[derive(Clone)]
pub(crate) struct ObjectBody {
    /// Compound of the convex decomposition's hulls (object frame).
    pub shape: SharedShape,
    /// Mass (kg) or density (kg/m³) given to the collider.
    pub mass: MassOrDensity,
}

#[derive(Clone, Copy)]
pub(crate) enum MassOrDensity {
    Mass(f64),
    Density(f64),
}

impl ObjectBody {
    /// The object's compound and the protocol's mass or density.
    pub fn new(object: &ObjectModel, params: &ProtocolParams) -> Result<Self> {
        let mass = match params.bodies.object_density_kg_m3 {
            Some(rho) => MassOrDensity::Density(rho),
            None => MassOrDensity::Mass(params.bodies.object_mass_kg),
        };
        Ok(Self {
            shape: object_compound(object, params.bodies.max_hull_vertices)?,
            mass,
        })
    }
}

/// The object's simulation shape (object frame), always a compound: of its convex hull alone
/// when the object is convex (hull volume within 1 % of the mesh volume: a decomposition could
/// only approximate it, at many times the contact cost), else of its convex decomposition.
/// Every hull keeps at most `max_hull_vertices` vertices (0: all), see [`limit_hull_vertices`].
/// A compound's world AABB is its cached local box moved (8 corners) where a bare polyhedron's
/// is recomputed from every vertex, and Rapier's soft CCD asks for it once per hand-link pair
/// and step (13 % of an Allegro grasp on the 512-vertex sphere). Errors when no part forms a
/// hull.
pub(crate) fn object_compound(
    object: &ObjectModel,
    max_hull_vertices: usize,
) -> Result<SharedShape> {
    if let Some(hull) = convex_hull_if_convex(object) {
        return Ok(SharedShape::compound(vec![(
            Pose::IDENTITY,
            limit_hull_vertices(hull, max_hull_vertices),
        )]));
    }
    let parts: Vec<(Pose, SharedShape)> = object
        .convex_decomposition()
        .iter()
        .filter_map(|part| {
            let points: Vec<Vector> = part.vertices.iter().map(to_parry_point).collect();
            SharedShape::convex_hull(&points)
                .map(|s| (Pose::IDENTITY, limit_hull_vertices(s, max_hull_vertices)))
        })
        .collect();
    if parts.is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::InvalidMesh,
            "the object's convex decomposition has no usable hull",
        ));
    }
    Ok(SharedShape::compound(parts))
}

/// The object's convex hull when the object is convex (hull volume within 1 % of the mesh
/// volume), else `None`: then [`object_compound`] needs its convex decomposition.
fn convex_hull_if_convex(object: &ObjectModel) -> Option<SharedShape> {
    SharedShape::convex_hull(object.trimesh().vertices())
        .filter(|hull| hull.mass_properties(1.0).mass() <= 1.01 * object.report().volume)
}

/// Computes (and caches on `object`) the convex decomposition [`object_compound`] will need,
/// if any: the slow, single-threaded part of building a simulation world for a non-convex
/// object (about 0.7 s for the mug fixture).
pub(crate) fn prepare_decomposition(object: &ObjectModel) {
    if convex_hull_if_convex(object).is_none() {
        object.convex_decomposition();
    }
}

/// `hull` with at most `max_vertices` vertices (0: unchanged): the hull of a farthest-point
/// subset of its vertices (deterministic: it starts at the vertex farthest from the centroid,
/// ties to the lowest index). The subset hull lies inside the original; contact queries on a
/// convex polyhedron visit every vertex, so this bounds their cost.
pub(crate) fn limit_hull_vertices(hull: SharedShape, max_vertices: usize) -> SharedShape {
    let Some(points) = hull.as_convex_polyhedron().map(|c| c.points().to_vec()) else {
        return hull;
    };
    if max_vertices == 0 || points.len() <= max_vertices {
        return hull;
    }
    let centroid = points.iter().copied().sum::<Vector>() / points.len() as f64;
    let farthest = |d: &[f64]| {
        d.iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (i, &v)| {
                if v > best.1 { (i, v) } else { best }
            })
            .0
    };
    let mut nearest: Vec<f64> = points
        .iter()
        .map(|p| p.distance_squared(centroid))
        .collect();
    let mut chosen = Vec::with_capacity(max_vertices);
    let mut next = farthest(&nearest);
    while chosen.len() < max_vertices {
        let p = points[next];
        chosen.push(p);
        for (d, q) in nearest.iter_mut().zip(&points) {
            *d = d.min(q.distance_squared(p));
        }
        next = farthest(&nearest);
    }
    SharedShape::convex_hull(&chosen).unwrap_or(hull)
}

/// Inserts the object body into `sets` at the world origin: dynamic (so its mass properties
/// are computed as such), then held fixed for the squeeze. Its body and collider.
pub(super) fn insert_object(
    sets: &mut Sets,
    object: &ObjectBody,
    params: &ProtocolParams,
) -> (RigidBodyHandle, ColliderHandle) {
    let object_builder = ColliderBuilder::new(object.shape.clone())
        .friction(params.contacts.friction)
        .collision_groups(OBJECT_GROUPS);
    let object_builder = match object.mass {
        MassOrDensity::Mass(m) => object_builder.mass(m),
        MassOrDensity::Density(rho) => object_builder.density(rho),
    };
    let object_body = sets.bodies.insert(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .soft_ccd_prediction(params.contacts.ccd_prediction_m),
    );
    let object_collider =
        sets.colliders
            .insert_with_parent(object_builder, object_body, &mut sets.bodies);
    // Held in place during the squeeze (mass properties already computed as dynamic):
    // the fingers reach their contact forces without shoving the object around.
    sets.bodies[object_body].set_body_type(RigidBodyType::Fixed, false);
    (object_body, object_collider)
}

#[cfg(test)]
mod tests {
    use super::super::test_support::*;
    use super::*;

    /// The fixture sphere's 2562-vertex hull limited to the default 512 vertices: a subset
    /// hull inside the original, shrunk by less than 1 % of the radius (0.385 mm of 40 mm: the
    /// farthest original vertex outside it), and the same subset on every call.
    #[test]
    fn limited_hull_is_a_close_inner_subset() {
        let object = fixture_object("sphere.obj");
        let full = object_compound(&object, 0).unwrap();
        let n = ProtocolParams::default().bodies.max_hull_vertices;
        let limited = object_compound(&object, n).unwrap();
        let hull_points = |s: &SharedShape| {
            let parts = s.as_compound().unwrap().shapes();
            assert_eq!(parts.len(), 1, "a convex object is one hull");
            parts[0].1.as_convex_polyhedron().unwrap().points().to_vec()
        };
        let full_points = hull_points(&full);
        let points = hull_points(&limited);
        assert!(
            full_points.len() > 600 && points.len() <= n,
            "{}",
            points.len()
        );
        assert!(points.iter().all(|p| full_points.contains(p)));
        let radius = full_points.iter().map(|p| p.length()).fold(0.0, f64::max);
        let shrink = full_points
            .iter()
            .map(|p| {
                let proj = limited.project_local_point(*p, true);
                if proj.is_inside {
                    0.0
                } else {
                    proj.point.distance(*p)
                }
            })
            .fold(0.0, f64::max);
        let volume = |s: &SharedShape| s.mass_properties(1.0).mass();
        eprintln!(
            "sphere r = {radius:.4} m: {} -> {} vertices, shrink {:.3} mm, volume ratio {:.4}",
            full_points.len(),
            points.len(),
            shrink * 1e3,
            volume(&limited) / volume(&full)
        );
        assert!(shrink > 0.0 && shrink < 0.01 * radius, "{shrink}");
        let again = object_compound(&object, n).unwrap();
        assert_eq!(hull_points(&again), points);
    }
}
