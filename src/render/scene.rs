//! The scene of one grasp, in the object's frame (m): every hand link's collision shapes
//! posed by forward kinematics, the object mesh, and one arrow per contact.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::shape::{SharedShape, TypedShape};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::GraspRecord;
use crate::hand::HandModel;
use crate::math::from_parry_point;
use crate::mesh::ObjectModel;
use crate::sim::SimContact;

/// What a mesh of the scene shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshRole {
    /// One hand link (all its collision shapes).
    HandLink,
    /// The object.
    Object,
    /// A contact arrow.
    Contact,
}

/// sRGB colours of the roles (8 bits per channel), the same in the PNG and the glTF.
impl MeshRole {
    /// The role's colour.
    pub fn color(self) -> [u8; 3] {
        match self {
            MeshRole::HandLink => [70, 120, 200],
            MeshRole::Object => [235, 150, 50],
            MeshRole::Contact => [210, 30, 40],
        }
    }
}

/// A named triangle mesh placed in the scene.
#[derive(Debug, Clone)]
pub struct SceneMesh {
    /// Link name, `object`, or `contact_{k}` (with the link it belongs to).
    pub name: String,
    /// What it shows.
    pub role: MeshRole,
    /// The mesh's own frame in the object frame.
    pub pose: Isometry3<f64>,
    /// Vertices in the mesh's own frame (m).
    pub vertices: Vec<Point3<f64>>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl SceneMesh {
    /// The vertices in the object frame (m).
    pub fn world_vertices(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        self.vertices.iter().map(|v| self.pose * v)
    }
}

/// One contact: where it touches and the force it puts on the object.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactArrow {
    /// Hand link carrying the contact.
    pub link: String,
    /// Contact point in the object frame (m).
    pub point: Point3<f64>,
    /// Unit direction of the force on the object (into it).
    pub direction: Vector3<f64>,
    /// Force magnitude (N), when a validation measured it; `None` for a synthesized
    /// contact (drawn at a fixed length).
    pub force_n: Option<f64>,
}

/// What a validation measured of a grasp, as the scene shows it.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// Contacts carrying force after the squeeze and release (object frame, N).
    pub contacts: &'a [SimContact],
    /// Joint values after the squeeze and release (configuration order; empty when not
    /// simulated): the pose those contacts belong to.
    pub squeezed_joints: &'a [f64],
}

/// One grasp's scene.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Hand links (those with collision shapes), then the object, then the contact arrows.
    pub meshes: Vec<SceneMesh>,
    /// The contacts the arrows show.
    pub contacts: Vec<ContactArrow>,
    /// Unit direction from the hand's root link toward the object's centre of mass (object
    /// frame): the view along the approach looks this way.
    pub approach: Vector3<f64>,
    /// Centre of mass of the object (m, object frame).
    pub object_center: Point3<f64>,
    /// The object's characteristic length (m): arrows are sized by it.
    pub object_length: f64,
}

/// Segments around a sphere, capsule or cylinder: smooth enough at thumbnail size.
const ROUND_SUBDIVISIONS: u32 = 16;

impl Scene {
    /// The scene of `grasp` on `object` (the object at the grasp's scale): the hand at the
    /// grasp's root pose and joints and the record's own contacts; with `measured`, the hand
    /// as the validation squeezed it and the contacts it measured, arrows scaled by force.
    pub fn of_grasp(
        hand: &HandModel,
        object: &ObjectModel,
        grasp: &GraspRecord,
        measured: Option<Measured<'_>>,
    ) -> Result<Scene> {
        let (root, mut q) = grasp.configuration(hand)?;
        if let Some(measured) = measured
            && measured.squeezed_joints.len() == q.len()
        {
            q.copy_from_slice(measured.squeezed_joints);
        }
        let mut link_poses = Vec::new();
        hand.forward_kinematics(&root, &q, &mut link_poses)?;
        let mut meshes = Vec::new();
        for (link, pose) in hand.links.iter().zip(&link_poses) {
            let mut mesh = SceneMesh {
                name: link.name.clone(),
                role: MeshRole::HandLink,
                pose: *pose,
                vertices: Vec::new(),
                triangles: Vec::new(),
            };
            for shape in &link.shapes {
                let (parry, parry_pose) = shape.parry_shape();
                let (vertices, triangles) = triangulate(parry, &link.name)?;
                append(
                    &mut mesh,
                    vertices.iter().map(|v| parry_pose * v),
                    &triangles,
                );
            }
            if !mesh.triangles.is_empty() {
                meshes.push(mesh);
            }
        }
        let trimesh = object.trimesh();
        meshes.push(SceneMesh {
            name: "object".to_owned(),
            role: MeshRole::Object,
            pose: Isometry3::identity(),
            vertices: trimesh
                .vertices()
                .iter()
                .map(|v| from_parry_point(*v))
                .collect(),
            triangles: trimesh.indices().to_vec(),
        });
        let contacts: Vec<ContactArrow> = match measured {
            Some(measured) => measured
                .contacts
                .iter()
                .map(|c| {
                    let normal = Vector3::from(c.normal);
                    let force = c.force();
                    let magnitude = force.norm();
                    ContactArrow {
                        link: c.link.clone(),
                        point: Point3::from(c.point),
                        direction: if magnitude > 0.0 {
                            force / magnitude
                        } else {
                            normal
                        },
                        force_n: Some(magnitude),
                    }
                })
                .collect(),
            // The record's normals point out of the object; the force pushes in.
            None => grasp
                .contacts
                .iter()
                .map(|c| ContactArrow {
                    link: c.link.clone(),
                    point: Point3::from(c.point),
                    direction: -Vector3::from(c.normal),
                    force_n: None,
                })
                .collect(),
        };
        let object_center = object.center_of_mass();
        let object_length = object.characteristic_length();
        let largest_force = contacts
            .iter()
            .filter_map(|c| c.force_n)
            .fold(0.0, f64::max);
        for (k, contact) in contacts.iter().enumerate() {
            if !contact.direction.iter().all(|c| c.is_finite()) {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    format!("contact {k} has a direction that is not finite"),
                ));
            }
            // The longest arrow is 0.8 object lengths; synthesized contacts get 0.4.
            let length = match contact.force_n {
                Some(f) if largest_force > 0.0 => 0.8 * object_length * (f / largest_force),
                _ => 0.4 * object_length,
            }
            .max(0.1 * object_length);
            meshes.push(arrow_mesh(
                format!("contact_{k}_{}", contact.link),
                contact,
                length,
                0.03 * object_length,
            ));
        }
        let toward_object = object_center - Point3::from(root.translation.vector);
        let approach = toward_object
            .try_normalize(1e-12)
            .unwrap_or_else(|| -Vector3::z());
        Ok(Scene {
            meshes,
            contacts,
            approach,
            object_center,
            object_length,
        })
    }

    /// The corners of the box around every mesh (object frame, m).
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::from([f64::INFINITY; 3]);
        let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
        for v in self.meshes.iter().flat_map(SceneMesh::world_vertices) {
            lo = lo.inf(&v);
            hi = hi.sup(&v);
        }
        (lo, hi)
    }
}

fn append(mesh: &mut SceneMesh, vertices: impl Iterator<Item = Point3<f64>>, tris: &[[u32; 3]]) {
    let offset = mesh.vertices.len() as u32;
    mesh.vertices.extend(vertices);
    mesh.triangles
        .extend(tris.iter().map(|t| t.map(|i| i + offset)));
}

/// Vertices (m) and counter-clockwise triangles of a mesh.
type Triangles = (Vec<Point3<f64>>, Vec<[u32; 3]>);

/// The triangles of a collision shape in its parry frame.
fn triangulate(shape: &SharedShape, link: &str) -> Result<Triangles> {
    let n = ROUND_SUBDIVISIONS;
    let (vertices, triangles) = match shape.as_typed_shape() {
        TypedShape::Ball(s) => s.to_trimesh(n, n / 2),
        TypedShape::Cuboid(s) => s.to_trimesh(),
        TypedShape::Capsule(s) => s.to_trimesh(n, n / 2),
        TypedShape::Cylinder(s) => s.to_trimesh(n),
        TypedShape::ConvexPolyhedron(s) => s.to_trimesh(),
        TypedShape::TriMesh(s) => (s.vertices().to_vec(), s.indices().to_vec()),
        _ => {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "link '{link}': a {:?} collision shape cannot be drawn",
                    shape.shape_type()
                ),
            ));
        }
    };
    Ok((
        vertices.into_iter().map(from_parry_point).collect(),
        triangles,
    ))
}

/// An arrow of `length` (m) ending at the contact point, pointing along the force: a shaft
/// of `radius` and a head three radii wide.
fn arrow_mesh(name: String, contact: &ContactArrow, length: f64, radius: f64) -> SceneMesh {
    // The arrow's own frame: +z along the force, the tip at the origin.
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &contact.direction)
        .unwrap_or_else(|| {
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(
                &Vector3::x_axis(),
                std::f64::consts::PI,
            ))
        });
    let pose = Isometry3::from_parts(Translation3::from(contact.point.coords), rotation);
    let head = (6.0 * radius).min(0.5 * length);
    let sides = ROUND_SUBDIVISIONS as usize;
    let ring = |z: f64, r: f64| {
        (0..sides).map(move |i| {
            let a = std::f64::consts::TAU * i as f64 / sides as f64;
            Point3::new(r * a.cos(), r * a.sin(), z)
        })
    };
    // Rings: shaft tail, shaft top, head base; then the tail centre and the tip.
    let mut vertices: Vec<Point3<f64>> = ring(-length, radius)
        .chain(ring(-head, radius))
        .chain(ring(-head, 3.0 * radius))
        .collect();
    let tail = vertices.len() as u32;
    vertices.push(Point3::new(0.0, 0.0, -length));
    let tip = tail + 1;
    vertices.push(Point3::origin());
    let s = sides as u32;
    let mut triangles = Vec::new();
    for i in 0..s {
        let j = (i + 1) % s;
        // shaft side (rings 0 and 1), tail cap, head underside (rings 1 and 2), cone.
        triangles.push([i, j, s + j]);
        triangles.push([i, s + j, s + i]);
        triangles.push([tail, j, i]);
        triangles.push([s + i, s + j, 2 * s + j]);
        triangles.push([s + i, 2 * s + j, 2 * s + i]);
        triangles.push([2 * s + i, 2 * s + j, tip]);
    }
    SceneMesh {
        name,
        role: MeshRole::Contact,
        pose,
        vertices,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arrow_ends_at_its_contact_and_points_along_the_force() {
        let contact = ContactArrow {
            link: "f".into(),
            point: Point3::new(0.1, 0.2, 0.3),
            direction: Vector3::new(0.0, -1.0, 0.0),
            force_n: Some(2.0),
        };
        let mesh = arrow_mesh("a".into(), &contact, 0.05, 0.001);
        let world: Vec<_> = mesh.world_vertices().collect();
        let tip = world[world.len() - 1];
        let tail = world[world.len() - 2];
        assert!((tip - contact.point).norm() < 1e-12);
        let along = (tip - tail) / 0.05;
        assert!((along - contact.direction).norm() < 1e-12, "{along}");
        // Closed (each edge in two triangles, once each way) with the volume of a 16-sided
        // prism and pyramid: so every triangle faces outward.
        let mut edges = std::collections::HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1, "edge {a}-{b}");
            assert_eq!(edges.get(&(b, a)), Some(&1), "edge {b}-{a} unmatched");
        }
        let volume: f64 = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| world[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        let polygon = |r: f64| 8.0 * r * r * (std::f64::consts::PI / 8.0).sin();
        let head = 0.006;
        let expected = polygon(0.001) * (0.05 - head) + polygon(0.003) * head / 3.0;
        assert!(
            (volume - expected).abs() < 1e-9 * expected,
            "{volume} vs {expected}"
        );
    }
}
