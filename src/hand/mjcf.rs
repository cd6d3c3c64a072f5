//! MJCF → [`RawHand`] through mjcf-rs (which resolves `<default>` classes, `childclass`,
//! angle units and `<include>`s): bodies, hinge/slide joints, collision geoms, fixed tendons,
//! joint equalities, `<contact><exclude>` pairs and actuator force limits (a joint's effort).
//!
//! MuJoCo semantics kept: a body's joints apply in order about their anchors in the body
//! frame (bodies with several joints get intermediate links `body/joint`); q is MuJoCo's
//! qpos (the joint `ref` is folded into the joint origin); a geom collides when
//! `contype != 0 || conaffinity != 0`. Mesh geoms use the mesh's vertices in the geom frame
//! as stored (MuJoCo's re-centring of meshes at their inertial frame is not reproduced).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mjcf_rs::body::{GeomType, InertiaSpec, JointType};
use mjcf_rs::{Model, ParseError};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::math::from_parry_pose;

use super::assemble::{
    JointSpec, RawActuator, RawCoupling, RawHand, RawJoint, RawLink, RawLoop, assemble,
};
use super::geometry::{CollisionShape, ShapeKind, ellipsoid_points, load_mesh_hull};
use super::source::{FileAccess, check_mjcf};
use super::unmodelled::Audit;
use super::{
    HandFormat, HandLoadOptions, HandModel, Inertial, JointKind, JointSpring, LoopKind, invalid,
    unit_axis,
};

/// Loads an MJCF document; `<include>`s and meshes resolve against `base_dir`.
pub(super) fn load(
    text: &str,
    base_dir: &Path,
    file: Option<&Path>,
    opts: &HandLoadOptions,
) -> Result<HandModel> {
    if text.trim().is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            "the MJCF is empty",
        ));
    }
    let access = FileAccess::new(opts.confinement.as_ref());
    let included = check_mjcf(text, base_dir, &access)?;
    let model = Model::from_str(text, base_dir).map_err(|e| parse_error(e, text))?;
    let tendon_ranges = tendon_ranges(text, model.compiler.autolimits);
    let mut audit = Audit::default();
    let document = file
        .and_then(|f| f.file_name())
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| "the description".into());
    audit.mjcf(&document, text);
    for (name, included_text) in &included {
        audit.mjcf(name, included_text);
    }
    let mut warnings = audit.finish(opts.allow_unsupported)?;

    let body_name = |i: usize| {
        model.bodies[i]
            .body
            .name
            .clone()
            .unwrap_or_else(|| format!("body#{i}"))
    };
    if !model.bodies.is_empty() && !model.bodies[0].body.geoms.is_empty() {
        warnings.push(format!(
            "{} worldbody geom(s) (floor, scenery) are not part of the hand; ignored",
            model.bodies[0].body.geoms.len()
        ));
    }

    let mut links = Vec::new();
    let mut joints = Vec::new();
    let mut joint_refs = HashMap::new();
    let mut known_joints = std::collections::HashSet::new();
    let mut root_offsets = HashMap::new();
    // Body 0 is the world.
    super::check_counts(
        model.bodies.len().saturating_sub(1),
        model.bodies.iter().map(|b| b.body.joints.len()).sum(),
        model.bodies.iter().map(|b| b.body.geoms.len()).sum(),
    )?;
    for (id, entry) in model.bodies_iter() {
        let body = &entry.body;
        let name = body_name(id);
        let parent_is_world = entry.parent == Some(0);
        let body_pose = from_parry_pose(&body.pose);
        if !(body_pose.translation.vector.iter().all(|c| c.is_finite())
            && body_pose.rotation.coords.iter().all(|c| c.is_finite()))
        {
            return Err(invalid(format!("body '{name}': its pose is not finite")));
        }
        let movable: Vec<_> = body
            .joints
            .iter()
            .filter(|j| {
                if j.type_ == JointType::Free && parent_is_world {
                    warnings.push(format!(
                        "free joint '{}' of root body '{name}' ignored: the caller gives the root pose",
                        j.name.as_deref().unwrap_or("(unnamed)")
                    ));
                    false
                } else {
                    true
                }
            })
            .collect();

        // The link the body's first joint hangs from; a root body with joints hangs from
        // an explicit world link so its motion relative to the world is kept.
        let mut parent_link = match entry.parent {
            Some(0) if movable.is_empty() => {
                if body_pose != Isometry3::identity() {
                    root_offsets.insert(name.clone(), body_pose);
                }
                None
            }
            Some(0) => {
                if !links.iter().any(|l: &RawLink| l.name == "world") {
                    links.push(RawLink {
                        name: "world".into(),
                        shapes: Vec::new(),
                        inertial: None,
                    });
                }
                Some("world".to_string())
            }
            Some(p) => Some(body_name(p)),
            None => continue,
        };
        if movable.is_empty()
            && let Some(parent) = parent_link.take()
        {
            joints.push(RawJoint::fixed(
                format!("fixed:{name}"),
                parent,
                name.clone(),
                body_pose,
            ));
        }
        for (k, j) in movable.iter().enumerate() {
            let jname = j.name.clone().unwrap_or_else(|| format!("{name}/joint{k}"));
            let kind_limited = j
                .limited
                .resolve(model.compiler.autolimits, j.range.is_some());
            let kind = match j.type_ {
                JointType::Hinge if kind_limited => JointKind::Revolute,
                JointType::Hinge => JointKind::Continuous,
                JointType::Slide => JointKind::Prismatic,
                JointType::Ball | JointType::Free => {
                    return Err(invalid(format!(
                        "joint '{jname}' of body '{name}' is a {:?} joint; hands support \
                         hinge and slide joints (and a free joint on the root body)",
                        j.type_
                    )));
                }
            };
            let (lower, upper) = if kind_limited {
                let [lo, hi] = j.range.unwrap_or([0.0, 0.0]);
                (lo, hi)
            } else {
                (f64::NEG_INFINITY, f64::INFINITY)
            };
            let axis = unit_axis(Vector3::from(j.axis), &jname)?;
            let anchor = Vector3::from(j.pos);
            if !anchor.iter().all(|c| c.is_finite()) || !j.ref_.is_finite() {
                return Err(invalid(format!(
                    "joint '{jname}': pos or ref is not finite"
                )));
            }
            let prefix = if k == 0 {
                body_pose
            } else {
                Isometry3::identity()
            };
            // Fold `ref` in: origin · motion(q) = prefix · T(anchor) · motion(q − ref).
            let unref = match kind {
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(-axis.into_inner() * j.ref_),
                    UnitQuaternion::identity(),
                ),
                _ => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&axis, -j.ref_),
                ),
            };
            let child = if k + 1 == movable.len() {
                name.clone()
            } else {
                let virtual_link = format!("{name}/{jname}");
                links.push(RawLink {
                    name: virtual_link.clone(),
                    shapes: Vec::new(),
                    inertial: None,
                });
                virtual_link
            };
            let nonzero = |v: f64| (v != 0.0).then_some(v);
            let parent = parent_link
                .replace(child.clone())
                .expect("a joint of a non-root body has a parent link");
            joint_refs.insert(jname.clone(), j.ref_);
            known_joints.insert(jname.clone());
            let mut raw = RawJoint::new(
                parent,
                child,
                JointSpec {
                    name: jname,
                    kind,
                    origin: prefix * Translation3::from(anchor) * unref,
                    axis,
                    child_offset: Isometry3::from_parts(
                        Translation3::from(-anchor),
                        UnitQuaternion::identity(),
                    ),
                    lower,
                    upper,
                },
            );
            raw.joint.armature = nonzero(j.armature);
            raw.joint.damping = nonzero(j.damping);
            raw.joint.spring = nonzero(j.stiffness).map(|stiffness| JointSpring {
                stiffness,
                reference: j.springref,
            });
            joints.push(raw);
        }

        let mut shapes = Vec::new();
        for (gi, g) in body.geoms.iter().enumerate() {
            let what = match &g.name {
                Some(n) => format!("geom '{n}' (body '{name}')"),
                None => format!("geom #{gi} of body '{name}'"),
            };
            if g.contype == 0 && g.conaffinity == 0 {
                if g.type_ == GeomType::Mesh
                    && let Some(Err(path)) = mesh_file(&model, g, base_dir, opts, &access)?
                {
                    warnings.push(format!(
                        "{what}: visual mesh file {} not found; visual geometry skipped",
                        path.display()
                    ));
                }
                continue;
            }
            if let Some((kind, pose)) =
                collision_geom(&model, g, (base_dir, &access), opts, &what, &mut warnings)?
            {
                shapes.push(CollisionShape::new(kind, pose, g.name.clone(), &what)?);
            }
        }
        links.push(RawLink {
            name,
            shapes,
            inertial: body.inertial.as_ref().map(inertial),
        });
    }

    let mut couplings = Vec::new();
    for (i, t) in model.tendons.iter().enumerate() {
        couplings.push(RawCoupling::FixedTendon {
            name: t.name.clone(),
            terms: t
                .joints
                .iter()
                .map(|tj| (tj.joint.clone(), tj.coef))
                .collect(),
            range: tendon_ranges.get(i).copied().flatten(),
        });
    }
    let mut loops = Vec::new();
    for e in &model.equality {
        if let Some(raw_loop) = body_loop(e, &mut warnings) {
            loops.push(raw_loop);
            continue;
        }
        if let mjcf_rs::equality::Equality::Joint(eq) = e {
            if !eq.common.active {
                warnings.push(format!(
                    "joint equality '{}' is inactive; ignored",
                    eq.common.name.as_deref().unwrap_or(&eq.joint1)
                ));
                continue;
            }
            // MuJoCo: y − y0 = Σ aₖ (x − x0)ᵏ with y = joint1, x = joint2.
            couplings.push(RawCoupling::JointEquality {
                name: eq.common.name.clone(),
                follower: eq.joint1.clone(),
                leader: eq.joint2.clone(),
                polycoef: eq.polycoef,
            });
        }
    }
    let actuators = model
        .actuators
        .iter()
        .map(|a| {
            raw_actuator(
                a,
                model.compiler.autolimits,
                &known_joints,
                opts,
                &mut warnings,
            )
        })
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect::<Vec<_>>();
    // A joint's effort is what its actuators may exert on it, |gear × moment arm| × the
    // force limit, summed; unlimited when any of them is.
    let tendon_terms = |name: &str| {
        model
            .tendons
            .iter()
            .find(|t| t.name.as_deref() == Some(name))
            .map(|t| {
                t.joints
                    .iter()
                    .map(|tj| (tj.joint.clone(), tj.coef))
                    .collect::<Vec<_>>()
            })
            .unwrap_or_default()
    };
    let mut joint_efforts: HashMap<String, Option<f64>> = HashMap::new();
    for a in &actuators {
        let arms: Vec<(String, f64)> = match (&a.joint, &a.tendon) {
            (Some(j), _) => vec![(j.clone(), 1.0)],
            (None, Some(t)) => tendon_terms(t),
            (None, None) => Vec::new(),
        };
        let limit = a
            .force_range
            .map(|[lo, hi]| lo.abs().max(hi.abs()) * a.gear.abs());
        for (joint, arm) in arms {
            let effort = joint_efforts.entry(joint).or_insert(Some(0.0));
            *effort = effort.zip(limit).map(|(sum, l)| sum + l * arm.abs());
        }
    }
    for raw in &mut joints {
        if let Some(&effort) = joint_efforts.get(raw.joint.name.as_str()) {
            raw.joint.effort = effort;
        }
    }
    for s in &model.sensors {
        if s.objtype.as_deref() == Some("joint")
            && let Some(j) = &s.objname
            && !known_joints.contains(j)
        {
            warnings.push(format!(
                "sensor '{}' names joint '{j}', which the file does not contain; ignored",
                s.name.as_deref().unwrap_or("(unnamed)")
            ));
        }
    }

    let name = model
        .name
        .clone()
        .or_else(|| {
            file.and_then(|f| f.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| "hand".into());
    assemble(
        RawHand {
            name,
            format: HandFormat::Mjcf,
            file: file.map(Path::to_path_buf),
            links,
            joints,
            couplings,
            loops,
            actuators,
            excluded_pairs: model
                .contact
                .excludes
                .iter()
                .map(|e| (e.body1.clone(), e.body2.clone()))
                .collect(),
            joint_refs,
            root_offsets,
            warnings,
        },
        opts,
    )
}

/// An actuator in MuJoCo's affine form ([`super::Actuator`]). Those the model cannot honour
/// (integrated-velocity, damper, cylinder, muscle, adhesion and plugin actuators, non-fixed
/// gains, site or body transmissions) are an error, or with `allow_unsupported` a warning and
/// `None`; one on a joint the file does not contain is a warning and `None`.
fn raw_actuator(
    a: &mjcf_rs::extras::Actuator,
    autolimits: bool,
    known_joints: &std::collections::HashSet<String>,
    opts: &HandLoadOptions,
    warnings: &mut Vec<String>,
) -> Result<Option<RawActuator>> {
    use mjcf_rs::extras::ActuatorKind;
    let label = format!("actuator '{}'", a.name.as_deref().unwrap_or("(unnamed)"));
    let first = |v: &[f64], default: f64| v.first().copied().unwrap_or(default);
    let affine = |v: &[f64]| [0, 1, 2].map(|i| v.get(i).copied().unwrap_or(0.0));
    let kp = a.kp.unwrap_or(1.0);
    let shape = match a.kind {
        ActuatorKind::Motor => Ok(("motor", first(&a.gainprm, 1.0), [0.0; 3])),
        ActuatorKind::Position => Ok(("position", kp, [0.0, -kp, -a.kv.unwrap_or(0.0)])),
        ActuatorKind::Velocity => {
            let kv = a.kv.unwrap_or(1.0);
            Ok(("velocity", kv, [0.0, 0.0, -kv]))
        }
        ActuatorKind::General => {
            let gain_fixed = a.gain_type.as_deref().is_none_or(|t| t == "fixed");
            let bias = match a.bias_type.as_deref() {
                None | Some("none") => Some([0.0; 3]),
                Some("affine") => Some(affine(&a.biasprm)),
                _ => None,
            };
            match (gain_fixed, bias, a.dyn_type.as_deref()) {
                (true, Some(bias), None | Some("none")) => {
                    Ok(("general", first(&a.gainprm, 1.0), bias))
                }
                _ => Err(format!(
                    "gaintype '{}', biastype '{}', dyntype '{}' (holdfast models fixed gains, \
                     affine biases and no activation dynamics)",
                    a.gain_type.as_deref().unwrap_or("fixed"),
                    a.bias_type.as_deref().unwrap_or("none"),
                    a.dyn_type.as_deref().unwrap_or("none")
                )),
            }
        }
        ActuatorKind::IntVelocity | ActuatorKind::Damper | ActuatorKind::Other => {
            Err(format!("its kind {:?} is not modelled", a.kind))
        }
    };
    let shape = shape.and_then(|shape| match (&a.joint, &a.tendon) {
        (Some(_), _) | (None, Some(_)) => Ok(shape),
        _ => Err(format!(
            "it drives {} (holdfast models joint and tendon transmissions)",
            a.site
                .as_ref()
                .map(|s| format!("site '{s}'"))
                .or(a.body.as_ref().map(|b| format!("body '{b}'")))
                .unwrap_or_else(|| "nothing".into())
        )),
    });
    let (kind, gain, bias) = match shape {
        Ok(shape) => shape,
        Err(reason) => {
            let message = format!("{label}: {reason}");
            if !opts.allow_unsupported {
                return Err(invalid(format!(
                    "{message}; the hand cannot be driven as the file says (allow_unsupported \
                     drops the actuator)"
                )));
            }
            warnings.push(format!("{message}; dropped (allow_unsupported)"));
            return Ok(None);
        }
    };
    if let Some(j) = &a.joint
        && !known_joints.contains(j)
    {
        warnings.push(format!(
            "{label} names joint '{j}', which the file does not contain; ignored"
        ));
        return Ok(None);
    }
    let limited = |flag: &mjcf_rs::types::Tristate, range: Option<[f64; 2]>| {
        flag.resolve(autolimits, range.is_some())
            .then_some(range)
            .flatten()
    };
    Ok(Some(RawActuator {
        name: a.name.clone(),
        kind,
        joint: a.joint.clone(),
        tendon: a.tendon.clone(),
        gear: a.gear[0],
        gain,
        bias,
        ctrl_range: limited(&a.ctrl_limited, a.ctrl_range),
        force_range: limited(&a.force_limited, a.force_range),
    }))
}

/// The loop a `connect` or `weld` equality closes (`None` for other equalities and, with a
/// warning, for inactive ones). A weld's gap is measured at body1's origin.
fn body_loop(e: &mjcf_rs::equality::Equality, warnings: &mut Vec<String>) -> Option<RawLoop> {
    use mjcf_rs::equality::Equality;
    let (kind, common, body1, body2, anchor, relative) = match e {
        Equality::Connect(c) => (
            LoopKind::Connect,
            &c.common,
            &c.body1,
            &c.body2,
            Point3::from(c.anchor),
            None,
        ),
        Equality::Weld(w) => {
            // MuJoCo: a relpose whose quaternion is zero means "as at qpos0".
            let relative = w
                .relpose
                .filter(|p| p.rotation.length_squared() > 0.0)
                .map(|p| from_parry_pose(&p));
            (
                LoopKind::Weld,
                &w.common,
                &w.body1,
                &w.body2,
                Point3::origin(),
                relative,
            )
        }
        _ => return None,
    };
    if !common.active {
        warnings.push(format!(
            "{} equality '{}' is inactive; ignored",
            kind.as_str(),
            common.name.as_deref().unwrap_or(body1)
        ));
        return None;
    }
    Some(RawLoop {
        name: common.name.clone(),
        kind,
        link_a: body1.clone(),
        link_b: body2.clone(),
        anchor_a: anchor,
        relative,
    })
}

/// The collision shape of geom `g` and its pose in the body frame (`None`: skipped with a
/// warning).
fn collision_geom(
    model: &Model,
    g: &mjcf_rs::body::Geom,
    (base_dir, access): (&Path, &FileAccess<'_>),
    opts: &HandLoadOptions,
    what: &str,
    warnings: &mut Vec<String>,
) -> Result<Option<(ShapeKind, Isometry3<f64>)>> {
    let size = Vector3::from(g.size);
    // `fromto` replaces pos/quat and the length for elongated shapes.
    let (pose, half_length) = match g.fromto {
        Some(ft)
            if matches!(
                g.type_,
                GeomType::Capsule | GeomType::Cylinder | GeomType::Box | GeomType::Ellipsoid
            ) =>
        {
            let (a, b) = (
                Vector3::new(ft[0], ft[1], ft[2]),
                Vector3::new(ft[3], ft[4], ft[5]),
            );
            let d = b - a;
            let rotation =
                UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                });
            (
                Isometry3::from_parts(Translation3::from((a + b) / 2.0), rotation),
                d.norm() / 2.0,
            )
        }
        _ => (from_parry_pose(&g.pose), size.y),
    };
    let kind = match g.type_ {
        GeomType::Sphere => ShapeKind::Sphere { radius: size.x },
        GeomType::Capsule => ShapeKind::Capsule {
            radius: size.x,
            half_length,
        },
        GeomType::Cylinder => ShapeKind::Cylinder {
            radius: size.x,
            half_length,
        },
        GeomType::Box => ShapeKind::Box {
            half_extents: if g.fromto.is_some() {
                Vector3::new(size.x, size.y, half_length)
            } else {
                size
            },
        },
        GeomType::Ellipsoid => {
            let radii = if g.fromto.is_some() {
                Vector3::new(size.x, size.y, half_length)
            } else {
                size
            };
            if !radii.iter().all(|r| r.is_finite() && *r > 0.0) {
                return Err(invalid(format!("{what}: ellipsoid radii must be positive")));
            }
            warnings.push(format!(
                "{what}: ellipsoid approximated by a {}-vertex convex polyhedron",
                ellipsoid_points(radii).len()
            ));
            ShapeKind::convex_hull(&ellipsoid_points(radii), None, what)?
        }
        GeomType::Mesh => {
            let asset_name = g.mesh.as_deref().unwrap_or("");
            let asset = model.assets.mesh(asset_name).ok_or_else(|| {
                invalid(format!(
                    "{what} uses mesh '{asset_name}', which <asset> does not define"
                ))
            })?;
            let scale = Vector3::from(asset.scale);
            if let (Some(v), Some(_)) = (&asset.inline_vertices, &asset.inline_faces) {
                let points: Vec<Point3<f64>> = v
                    .chunks_exact(3)
                    .map(|c| Point3::new(c[0] * scale.x, c[1] * scale.y, c[2] * scale.z))
                    .collect();
                ShapeKind::convex_hull(&points, None, what)?
            } else {
                match mesh_file(model, g, base_dir, opts, access)? {
                    Some(Ok(path)) => load_mesh_hull(&path, &scale, what)?,
                    Some(Err(path)) => {
                        return Err(HoldfastError::new(
                            ErrorKind::MissingFile,
                            format!("{what}: collision mesh file {} not found", path.display()),
                        )
                        .in_file(path));
                    }
                    None => {
                        return Err(invalid(format!(
                            "{what}: mesh '{asset_name}' has neither a file nor inline vertices"
                        )));
                    }
                }
            }
        }
        GeomType::Plane | GeomType::Hfield | GeomType::Sdf => {
            return Err(invalid(format!(
                "{what} has type {:?}, which a hand link cannot use (sphere, capsule, \
                 cylinder, box, ellipsoid, mesh)",
                g.type_
            )));
        }
    };
    Ok(Some((kind, pose)))
}

/// The file of a mesh geom's asset: `Ok(existing path)`, `Err(path tried)`, or `None` when
/// the asset has no file (inline or unknown). Only files `access` lets in count as existing;
/// one over its byte caps is an error.
fn mesh_file(
    model: &Model,
    g: &mjcf_rs::body::Geom,
    base_dir: &Path,
    opts: &HandLoadOptions,
    access: &FileAccess<'_>,
) -> Result<Option<std::result::Result<PathBuf, PathBuf>>> {
    let Some(asset) = g.mesh.as_deref().and_then(|m| model.assets.mesh(m)) else {
        return Ok(None);
    };
    let Some(resolved) = model.resolve_mesh_file(asset, base_dir) else {
        return Ok(None);
    };
    let readable = |path: &Path| access.inside(path) && path.is_file();
    let found = if readable(&resolved) {
        Some(resolved.clone())
    } else if let (Some(dir), Some(file)) = (&opts.mesh_dir, &asset.file) {
        let mut candidates = vec![dir.join(file)];
        candidates.extend(Path::new(file).file_name().map(|name| dir.join(name)));
        candidates.into_iter().find(|candidate| readable(candidate))
    } else {
        None
    };
    Ok(Some(match found {
        Some(path) => Ok(access.admit(asset.file.as_deref().unwrap_or_default(), &path)?),
        None => Err(resolved),
    }))
}

fn inertial(i: &mjcf_rs::body::Inertial) -> Inertial {
    let inertia = match i.inertia {
        InertiaSpec::Diagonal([a, b, c]) => Matrix3::from_diagonal(&Vector3::new(a, b, c)),
        InertiaSpec::Full([xx, yy, zz, xy, xz, yz]) => {
            Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
        }
    };
    Inertial {
        mass: i.mass,
        pose: from_parry_pose(&i.pose),
        inertia,
    }
}

/// `range` of every `<tendon><fixed>` of the top-level document, in order, when limited
/// (mjcf-rs does not keep tendon ranges).
fn tendon_ranges(text: &str, autolimits: bool) -> Vec<Option<[f64; 2]>> {
    let Ok(doc) = roxmltree::Document::parse(text) else {
        return Vec::new();
    };
    doc.descendants()
        .filter(|n| n.has_tag_name("fixed") && n.parent().is_some_and(|p| p.has_tag_name("tendon")))
        .map(|n| {
            let range: Option<Vec<f64>> = n.attribute("range").map(|r| {
                r.split_whitespace()
                    .filter_map(|v| v.parse().ok())
                    .collect()
            });
            let limited = match n.attribute("limited") {
                Some("true") => true,
                Some("false") => false,
                _ => autolimits && range.is_some(),
            };
            match range.as_deref() {
                Some([lo, hi]) if limited => Some([*lo, *hi]),
                _ => None,
            }
        })
        .collect()
}

/// Our error for an mjcf-rs error; an unknown geom type names the geom.
fn parse_error(e: ParseError, text: &str) -> HoldfastError {
    match e {
        ParseError::BadAttributeValue {
            ref tag,
            ref attr,
            ref value,
            ..
        } if tag == "geom" && attr == "type" => invalid(format!(
            "{} has unknown type '{value}' (known: plane, hfield, sphere, capsule, ellipsoid, \
             cylinder, box, mesh, sdf)",
            describe_geom_with_type(text, value)
        )),
        ParseError::BadInclude { ref file, .. } => {
            let kind = if e.to_string().contains("cycle") {
                ErrorKind::InvalidHand
            } else {
                ErrorKind::MissingFile
            };
            HoldfastError::new(kind, format!("MJCF {e}")).in_file(file)
        }
        ParseError::Io { ref path, .. } => {
            HoldfastError::new(ErrorKind::MissingFile, format!("MJCF {e}")).in_file(path)
        }
        ParseError::Xml(_) => {
            HoldfastError::new(ErrorKind::Parse, format!("the MJCF does not parse: {e}"))
        }
        ParseError::InvalidModel(_) | ParseError::UnknownClass { .. } => {
            invalid(format!("invalid MJCF: {e}"))
        }
        _ => HoldfastError::new(ErrorKind::Parse, format!("the MJCF does not parse: {e}")),
    }
}

/// "geom 'name' (body 'b')" for the first geom (or geom default) with `type="value"`.
fn describe_geom_with_type(text: &str, value: &str) -> String {
    let Ok(doc) = roxmltree::Document::parse(text) else {
        return "a geom".into();
    };
    let Some(node) = doc
        .descendants()
        .find(|n| n.has_tag_name("geom") && n.attribute("type") == Some(value))
    else {
        return "a geom (in an included file)".into();
    };
    let enclosing = node
        .ancestors()
        .skip(1)
        .find(|a| a.has_tag_name("body") || a.has_tag_name("default"));
    let place = match enclosing {
        Some(a) if a.has_tag_name("default") => {
            format!(
                " in <default class='{}'>",
                a.attribute("class").unwrap_or("main")
            )
        }
        Some(a) => format!(" (body '{}')", a.attribute("name").unwrap_or("(unnamed)")),
        None => String::new(),
    };
    match node.attribute("name") {
        Some(n) => format!("geom '{n}'{place}"),
        None => format!("an unnamed geom{place}"),
    }
}
