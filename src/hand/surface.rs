//! Surface points of the hand: per-link samples with outward normals, automatic contact
//! candidates (farthest-point sampling), penetration keypoints, user-supplied candidates
//! (DexGraspNet's `contact_points.json` format) and the link signed distance.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{ErrorKind, HoldfastError, Result};

use super::HandModel;
use super::geometry::pick_weighted;
use super::rigid_groups;
use crate::math::farthest_point_sampling;

/// A point on a link's collision surface with its outward unit normal, both in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Link index.
    pub link: usize,
    /// Position in the link frame (m).
    pub point: Point3<f64>,
    /// Outward unit normal in the link frame.
    pub normal: Vector3<f64>,
}

/// A penetration keypoint: a point on a link's collision surface standing for the surface
/// within `radius` of it (every surface sample of the link lies within `radius` of one of
/// the link's keypoints).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Link index.
    pub link: usize,
    /// Position in the link frame (m).
    pub point: Point3<f64>,
    /// Covering radius (m).
    pub radius: f64,
}

/// Tolerance (m) below which a point counts as on, not inside, another shape.
const INSIDE_TOLERANCE: f64 = 1e-6;

/// Surface samples per candidate drawn before farthest-point sampling.
const POOL_PER_POINT: usize = 32;
const MIN_POOL: usize = 512;

impl HandModel {
    /// `count` area-uniform samples of the outer collision surface of `link` (link frame),
    /// with outward normals: points of one shape that lie inside another shape of the same
    /// rigid body (the link and links welded to it) are rejected and redrawn. Deterministic
    /// in `seed`. Empty if the link has no collision geometry.
    pub fn surface_samples(&self, link: usize, count: usize, seed: u64) -> Vec<SurfacePoint> {
        self.surface_samples_in(&rigid_groups(&self.links, &self.joints), link, count, seed)
    }

    fn surface_samples_in(
        &self,
        groups: &[usize],
        link: usize,
        count: usize,
        seed: u64,
    ) -> Vec<SurfacePoint> {
        let shapes = &self.links[link].shapes;
        if shapes.is_empty() || count == 0 {
            return Vec::new();
        }
        // Other shapes of the same rigid body, posed in this link's frame.
        let welded = self.welded_shapes(groups, link);
        let areas: Vec<f64> = shapes.iter().map(|s| s.area()).collect();
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed ^ (link as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut out = Vec::with_capacity(count);
        let mut draw = Vec::with_capacity(1);
        // Bounded attempts: a shape buried entirely in others yields fewer points.
        for _ in 0..count * 50 {
            if out.len() == count {
                break;
            }
            let s = pick_weighted(&mut rng, &areas);
            draw.clear();
            shapes[s].sample_surface(&mut rng, 1, &mut draw);
            let (p, n) = draw[0];
            let buried = shapes
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != s)
                .any(|(_, other)| other.signed_distance(&p) < -INSIDE_TOLERANCE)
                || welded.iter().any(|(pose, other_link, i)| {
                    self.links[*other_link].shapes[*i].signed_distance(&(pose * p))
                        < -INSIDE_TOLERANCE
                });
            if !buried {
                out.push(SurfacePoint {
                    link,
                    point: p,
                    normal: n,
                });
            }
        }
        out
    }

    /// Shapes of links welded to `link`: (this link's frame → that link's frame, link, shape).
    fn welded_shapes(&self, groups: &[usize], link: usize) -> Vec<(Isometry3<f64>, usize, usize)> {
        let others: Vec<usize> = (0..self.links.len())
            .filter(|&m| m != link && groups[m] == groups[link] && !self.links[m].shapes.is_empty())
            .collect();
        if others.is_empty() {
            return Vec::new();
        }
        let mut poses = Vec::new();
        self.forward_kinematics(&Isometry3::identity(), &self.canonical_pose(), &mut poses)
            .expect("the canonical pose has the hand's dof");
        others
            .into_iter()
            .flat_map(|m| {
                let to_m = poses[m].inverse() * poses[link];
                (0..self.links[m].shapes.len()).map(move |i| (to_m, m, i))
            })
            .collect()
    }

    /// Signed distance (m) from `point` (link frame) to the union of the link's collision
    /// shapes, negative inside; `None` if the link has no collision geometry.
    pub fn link_signed_distance(&self, link: usize, point: &Point3<f64>) -> Option<f64> {
        self.links[link]
            .shapes
            .iter()
            .map(|s| s.signed_distance(point))
            .min_by(f64::total_cmp)
    }

    /// Outward unit normal of the link's collision surface nearest to `point` (link frame):
    /// the normalised central-difference gradient of [`HandModel::link_signed_distance`].
    pub fn link_surface_normal(&self, link: usize, point: &Point3<f64>) -> Option<Vector3<f64>> {
        const H: f64 = 1e-6;
        let mut g = Vector3::zeros();
        for axis in 0..3 {
            let e = Vector3::ith(axis, H);
            g[axis] = (self.link_signed_distance(link, &(point + e))?
                - self.link_signed_distance(link, &(point - e))?)
                / (2.0 * H);
        }
        g.try_normalize(1e-12)
    }

    /// Replaces the contact candidates by user-supplied points (link name → points in the
    /// link frame, m), each with the outward normal of the nearest collision surface.
    /// Link names match exactly or after dropping a `_child` suffix (DexGraspNet's naming).
    /// Errors name an unknown link or a link without collision geometry.
    pub fn set_contact_candidates(
        &mut self,
        points: &BTreeMap<String, Vec<Point3<f64>>>,
    ) -> Result<()> {
        let mut candidates = Vec::new();
        for (name, pts) in points {
            if pts.is_empty() {
                continue;
            }
            let link = self.resolve_link_name(name)?;
            for p in pts {
                let normal = self.link_surface_normal(link, p).ok_or_else(|| {
                    HoldfastError::new(
                        ErrorKind::InvalidArgument,
                        format!("contact point on link '{name}', which has no collision geometry"),
                    )
                })?;
                candidates.push(SurfacePoint {
                    link,
                    point: *p,
                    normal,
                });
            }
        }
        self.contact_candidates = candidates;
        Ok(())
    }

    /// Index of link `name`, also accepting DexGraspNet's `<link>_child` names.
    pub fn resolve_link_name(&self, name: &str) -> Result<usize> {
        self.link_index(name)
            .or_else(|| name.strip_suffix("_child").and_then(|n| self.link_index(n)))
            .ok_or_else(|| {
                HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!("unknown link '{name}' (hand '{}')", self.name),
                )
            })
    }
}

/// `per_link` contact candidates on every link with collision geometry: farthest-point
/// sampling over a dense surface sample, starting from the sample farthest from the pool's
/// centroid.
pub(crate) fn automatic_candidates(
    model: &HandModel,
    groups: &[usize],
    per_link: usize,
    seed: u64,
) -> Vec<SurfacePoint> {
    let mut out = Vec::new();
    for link in 0..model.links.len() {
        let pool = model.surface_samples_in(groups, link, pool_size(per_link), seed);
        let chosen = farthest_point_sampling(&pool, |s| s.point, per_link);
        out.extend(chosen.iter().map(|&i| pool[i]));
    }
    out
}

/// `per_link` keypoints per link with collision geometry, with their covering radius.
pub(crate) fn penetration_keypoints(
    model: &HandModel,
    groups: &[usize],
    per_link: usize,
    seed: u64,
) -> Vec<Keypoint> {
    let mut out = Vec::new();
    for link in 0..model.links.len() {
        let pool = model.surface_samples_in(groups, link, pool_size(per_link), seed ^ 0x5EED);
        let chosen = farthest_point_sampling(&pool, |s| s.point, per_link);
        let radius = pool
            .iter()
            .map(|s| {
                chosen
                    .iter()
                    .map(|&c| (pool[c].point - s.point).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        out.extend(chosen.iter().map(|&c| Keypoint {
            link,
            point: pool[c].point,
            radius,
        }));
    }
    out
}

fn pool_size(per_link: usize) -> usize {
    if per_link == 0 {
        0
    } else {
        (per_link * POOL_PER_POINT).max(MIN_POOL)
    }
}

/// Parses a link → points JSON map (DexGraspNet's `contact_points.json` and
/// `penetration_points.json`): each value is `[]`, one point `[x, y, z]` or a list of
/// points `[[x, y, z], ...]` in the link frame (m).
pub fn parse_contact_points_json(text: &str) -> Result<BTreeMap<String, Vec<Point3<f64>>>> {
    let parse_error = |message: String| HoldfastError::new(ErrorKind::Parse, message);
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| parse_error(format!("contact points are not valid JSON: {e}")))?;
    let map = value
        .as_object()
        .ok_or_else(|| parse_error("contact points must be a JSON object link → points".into()))?;
    let as_point = |link: &str, v: &serde_json::Value| -> Result<Point3<f64>> {
        let coords: Option<Vec<f64>> = v
            .as_array()
            .filter(|a| a.len() == 3)
            .and_then(|a| a.iter().map(|c| c.as_f64()).collect());
        coords
            .map(|c| Point3::new(c[0], c[1], c[2]))
            .ok_or_else(|| parse_error(format!("link '{link}': {v} is not a point [x, y, z]")))
    };
    let mut out = BTreeMap::new();
    for (link, v) in map {
        let items = v
            .as_array()
            .ok_or_else(|| parse_error(format!("link '{link}': expected a list of points")))?;
        let points = if items.iter().all(|i| i.is_number()) && !items.is_empty() {
            vec![as_point(link, v)?]
        } else {
            items
                .iter()
                .map(|i| as_point(link, i))
                .collect::<Result<_>>()?
        };
        out.insert(link.clone(), points);
    }
    Ok(out)
}

/// Reads a link → points JSON file (see [`parse_contact_points_json`]).
pub fn load_contact_points_json(
    path: impl AsRef<Path>,
) -> Result<BTreeMap<String, Vec<Point3<f64>>>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| HoldfastError::io(path, &e))?;
    parse_contact_points_json(&text).map_err(|e| e.in_file(path))
}
