//! URDF → [`RawHand`] through urdf-rs: `<collision>` geometry, joints, limits, `<mimic>`.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::error::{ErrorKind, HoldfastError, Result};

use super::assemble::{JointSpec, RawCoupling, RawHand, RawJoint, RawLink, assemble};
use super::geometry::{CollisionShape, ShapeKind, load_mesh_hull};
use super::source::FileAccess;
use super::{
    HandFormat, HandLoadOptions, HandModel, Inertial, JointKind, finite, invalid, unit_axis,
};

/// Loads a URDF document; meshes resolve against `base_dir` (and `opts.mesh_dir`).
pub(super) fn load(
    text: &str,
    base_dir: &Path,
    file: Option<&Path>,
    opts: &HandLoadOptions,
) -> Result<HandModel> {
    if text.trim().is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            "the URDF is empty",
        ));
    }
    // Depth first: the XML reader recurses per level.
    super::source::scan(text)?;
    let access = FileAccess::new(opts.confinement.as_ref());
    let robot = urdf_rs::read_from_string(text).map_err(|e| {
        HoldfastError::new(ErrorKind::Parse, format!("the URDF does not parse: {e}"))
    })?;
    let mut audit = super::unmodelled::Audit::default();
    let document = file
        .and_then(|f| f.file_name())
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| "the description".into());
    audit.urdf(&document, text);
    let mut warnings = audit.finish(opts.allow_unsupported)?;
    let resolver = MeshResolver {
        base_dir,
        mesh_dir: opts.mesh_dir.as_deref(),
        access: &access,
    };

    super::check_counts(
        robot.links.len(),
        robot.joints.len(),
        robot.links.iter().map(|l| l.collision.len()).sum(),
    )?;
    let mut links = Vec::with_capacity(robot.links.len());
    for link in &robot.links {
        let mut shapes = Vec::new();
        for (i, c) in link.collision.iter().enumerate() {
            let what = format!(
                "link '{}' collision {}",
                link.name,
                c.name.clone().unwrap_or_else(|| format!("#{i}"))
            );
            let kind = geometry(&c.geometry, &resolver, &link.name, &what)?;
            shapes.push(CollisionShape::new(
                kind,
                pose(&c.origin, &what)?,
                c.name.clone(),
                &what,
            )?);
        }
        for v in &link.visual {
            if let urdf_rs::Geometry::Mesh { filename, .. } = &v.geometry
                && resolver.find(filename)?.is_err()
            {
                warnings.push(format!(
                    "link '{}': visual mesh '{filename}' not found; visual geometry skipped",
                    link.name
                ));
            }
        }
        links.push(RawLink {
            name: link.name.clone(),
            shapes,
            inertial: inertial(&link.inertial, &link.name)?,
        });
    }

    let mut joints = Vec::with_capacity(robot.joints.len());
    let mut couplings = Vec::new();
    for j in &robot.joints {
        let what = || format!("joint '{}'", j.name);
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(invalid(format!(
                    "joint '{}' has type {other:?}, which hands do not support \
                     (revolute, continuous, prismatic, fixed)",
                    j.name
                )));
            }
        };
        let [ax, ay, az] = j.axis.xyz.0;
        let (lower, upper) = match kind {
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            JointKind::Fixed => (0.0, 0.0),
            _ => (j.limit.lower, j.limit.upper),
        };
        let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
        let mut raw = RawJoint::new(
            j.parent.link.clone(),
            j.child.link.clone(),
            JointSpec {
                name: j.name.clone(),
                kind,
                origin: pose(&j.origin, &what())?,
                axis: if kind.is_movable() {
                    unit_axis(Vector3::new(ax, ay, az), &j.name)?
                } else {
                    Vector3::x_axis()
                },
                child_offset: Isometry3::identity(),
                lower,
                upper,
            },
        );
        raw.joint.effort = positive(j.limit.effort);
        raw.joint.velocity = positive(j.limit.velocity);
        raw.joint.damping = j.dynamics.as_ref().map(|d| d.damping);
        joints.push(raw);
        if let Some(m) = &j.mimic {
            couplings.push(RawCoupling::Mimic {
                follower: j.name.clone(),
                leader: m.joint.clone(),
                multiplier: finite(m.multiplier.unwrap_or(1.0), || {
                    format!("mimic multiplier of {}", what())
                })?,
                offset: finite(m.offset.unwrap_or(0.0), || {
                    format!("mimic offset of {}", what())
                })?,
            });
        }
    }

    let name = if robot.name.is_empty() {
        file.and_then(|f| f.file_stem())
            .map_or_else(|| "hand".to_string(), |s| s.to_string_lossy().into_owned())
    } else {
        robot.name.clone()
    };
    assemble(
        RawHand {
            name,
            format: HandFormat::Urdf,
            file: file.map(Path::to_path_buf),
            links,
            joints,
            couplings,
            loops: Vec::new(),
            actuators: Vec::new(),
            excluded_pairs: Vec::new(),
            joint_refs: Default::default(),
            root_offsets: Default::default(),
            warnings,
        },
        opts,
    )
}

/// `<origin xyz rpy>` → isometry (roll about x, then pitch about y, then yaw about z, fixed axes).
fn pose(origin: &urdf_rs::Pose, what: &str) -> Result<Isometry3<f64>> {
    let [x, y, z] = origin.xyz.0;
    let [r, p, yaw] = origin.rpy.0;
    if ![x, y, z, r, p, yaw].iter().all(|v| v.is_finite()) {
        return Err(invalid(format!("{what}: origin is not finite")));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    ))
}

fn inertial(i: &urdf_rs::Inertial, link: &str) -> Result<Option<Inertial>> {
    let t = &i.inertia;
    let inertia = Matrix3::new(
        t.ixx, t.ixy, t.ixz, //
        t.ixy, t.iyy, t.iyz, //
        t.ixz, t.iyz, t.izz,
    );
    // urdf-rs fills a missing <inertial> with zeros.
    if i.mass.value == 0.0 && inertia.iter().all(|v| *v == 0.0) {
        return Ok(None);
    }
    if !(i.mass.value.is_finite() && i.mass.value >= 0.0 && inertia.iter().all(|v| v.is_finite())) {
        return Err(invalid(format!(
            "link '{link}': inertial mass {} or inertia is not a finite non-negative value",
            i.mass.value
        )));
    }
    Ok(Some(Inertial {
        mass: i.mass.value,
        pose: pose(&i.origin, &format!("link '{link}' inertial"))?,
        inertia,
    }))
}

fn geometry(
    g: &urdf_rs::Geometry,
    resolver: &MeshResolver,
    link: &str,
    what: &str,
) -> Result<ShapeKind> {
    Ok(match g {
        urdf_rs::Geometry::Box { size } => ShapeKind::Box {
            half_extents: Vector3::from(size.0) / 2.0,
        },
        urdf_rs::Geometry::Sphere { radius } => ShapeKind::Sphere { radius: *radius },
        urdf_rs::Geometry::Capsule { radius, length } => ShapeKind::Capsule {
            radius: *radius,
            half_length: length / 2.0,
        },
        urdf_rs::Geometry::Cylinder { radius, length } => ShapeKind::Cylinder {
            radius: *radius,
            half_length: length / 2.0,
        },
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let path = resolver.find(filename)?.map_err(|tried| {
                HoldfastError::new(
                    ErrorKind::MissingFile,
                    format!(
                        "link '{link}': collision mesh '{filename}' not found (tried {})",
                        tried
                            .iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
                .in_file(
                    tried
                        .first()
                        .cloned()
                        .unwrap_or_else(|| PathBuf::from(filename)),
                )
            })?;
            let scale = scale.map_or(Vector3::new(1.0, 1.0, 1.0), |s| Vector3::from(s.0));
            load_mesh_hull(&path, &scale, what)?
        }
    })
}

/// Where URDF mesh references (`package://pkg/rest`, `file://`, relative, absolute) may be.
struct MeshResolver<'a> {
    base_dir: &'a Path,
    mesh_dir: Option<&'a Path>,
    access: &'a FileAccess<'a>,
}

impl MeshResolver<'_> {
    /// The existing file `filename` refers to, or every path tried. Confined, only paths
    /// inside the upload are tried (none: an error that says nothing of what lies outside),
    /// and the file found must pass the byte caps.
    fn find(&self, filename: &str) -> Result<std::result::Result<PathBuf, Vec<PathBuf>>> {
        let candidates: Vec<PathBuf> = self
            .candidates(filename)
            .into_iter()
            .filter(|p| self.access.inside(p))
            .collect();
        if candidates.is_empty() {
            // Unconfined there is always a candidate, so this is an escape.
            return Err(super::source::outside(filename));
        }
        Ok(match candidates.iter().find(|p| p.is_file()) {
            Some(path) => Ok(self.access.admit(filename, path)?),
            None => Err(candidates),
        })
    }

    fn candidates(&self, filename: &str) -> Vec<PathBuf> {
        // Package roots: the given mesh dir, the file's directory and its parent (a
        // package's `urdf/` directory usually sits next to its `meshes/`).
        let roots: Vec<&Path> = self
            .mesh_dir
            .into_iter()
            .chain([self.base_dir])
            .chain(self.base_dir.parent())
            .collect();
        let mut out = Vec::new();
        if let Some(rest) = filename.strip_prefix("package://") {
            let (package, inner) = rest.split_once('/').unwrap_or((rest, ""));
            for root in &roots {
                out.push(root.join(inner));
                out.push(root.join(package).join(inner));
            }
        } else {
            let path = Path::new(filename.strip_prefix("file://").unwrap_or(filename));
            if path.is_absolute() {
                if !self.access.confined() {
                    out.push(path.to_path_buf());
                }
            } else {
                out.extend(roots.iter().map(|r| r.join(path)));
            }
        }
        out.dedup();
        out
    }
}
