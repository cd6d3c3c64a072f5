//! The grasp datasets' own record formats, to and from [`GraspRecord`]s.
//!
//! **DexGraspNet** (`grasp_generation/scripts/generate_grasps.py`): one `.npy` per object,
//! `np.save(path, list_of_dicts, allow_pickle=True)`; each dict has `scale` (the object mesh's
//! scale factor), `qpos` (joint values by joint name, plus the root's translation `WRJTx`,
//! `WRJTy`, `WRJTz` in m and rotation `WRJRx`, `WRJRy`, `WRJRz` in rad: transforms3d's static
//! `sxyz` Euler angles, R = Rz(WRJRz)·Ry(WRJRy)·Rx(WRJRx)), and energies `energy`, `E_fc`,
//! `E_dis`, `E_pen`, `E_spen`, `E_joints`. The root pose is that of the hand description's
//! world frame in the scaled object's frame. holdfast also writes a record's pregrasp and
//! squeeze as `pregrasp_qpos` and `squeeze_qpos` (joint values by name), keys DexGraspNet's
//! tools ignore, and reads them back, so that a squeeze survives the round trip.
//!
//! **BODex / DexGraspBench** (`src/task/convert_format.py`, `src/util/hand_util.py`): one
//! `.npy` per grasp, `np.save(path, dict)` with `pregrasp_qpos`, `grasp_qpos` and
//! `squeeze_qpos` (each `[x, y, z, qw, qx, qy, qz, q₁ … q_n]`: the hand description's world
//! frame in the world, then the joints in the hand file's order), `obj_pose` (`[x, y, z, qw,
//! qx, qy, qz]`, the object in the world), `obj_scale` and `obj_path`. Read also: the same
//! dict with `(N, 7 + n)` arrays (DexGraspBench's batched layout) and BODex's raw output,
//! `robot_pose` of shape `(1, N, 3, 7 + n)` (pregrasp, grasp, squeeze).
//!
//! In both, holdfast's root pose (the root link's) is the description frame's pose composed
//! with [`HandModel::root_offset`], and `object_scale` carries the dataset's object scale.
//! holdfast keeps one root pose per grasp: a BODex pregrasp or squeeze whose wrist differs
//! from the grasp's keeps its joints only, with a warning.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::pickle::{Elements, NdArray, PyValue, read_npy_objects, write_npy_objects};
use super::{GraspRecord, RootPose};
use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::{Coupling, HandModel};

/// A grasp file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GraspFormat {
    /// holdfast's JSON document with a `grasps` list.
    Holdfast,
    /// DexGraspNet's `.npy` list of dicts.
    Dexgraspnet,
    /// BODex's and DexGraspBench's `.npy` dicts.
    Bodex,
}

impl GraspFormat {
    /// Every format, in the order error messages list them.
    pub const ALL: [GraspFormat; 3] = [
        GraspFormat::Holdfast,
        GraspFormat::Dexgraspnet,
        GraspFormat::Bodex,
    ];

    /// The format named `name` (`holdfast`, `dexgraspnet`, `bodex`).
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                invalid(format!(
                    "unknown grasp format '{name}' (formats: holdfast, dexgraspnet, bodex)"
                ))
            })
    }

    /// The name as the command line and the service spell it.
    pub fn name(self) -> &'static str {
        match self {
            GraspFormat::Holdfast => "holdfast",
            GraspFormat::Dexgraspnet => "dexgraspnet",
            GraspFormat::Bodex => "bodex",
        }
    }
}

/// DexGraspNet's names of the root translation (m) and rotation (rad) in `qpos`.
pub const DEXGRASPNET_TRANSLATION: [&str; 3] = ["WRJTx", "WRJTy", "WRJTz"];
/// See [`DEXGRASPNET_TRANSLATION`].
pub const DEXGRASPNET_ROTATION: [&str; 3] = ["WRJRx", "WRJRy", "WRJRz"];
/// DexGraspNet's energy keys, as holdfast's `energy` map names them (`energy` is `total`).
const DEXGRASPNET_ENERGIES: [(&str, &str); 6] = [
    ("energy", "total"),
    ("E_fc", "E_fc"),
    ("E_dis", "E_dis"),
    ("E_pen", "E_pen"),
    ("E_spen", "E_spen"),
    ("E_joints", "E_joints"),
];

/// Grasps read from a dataset's file, with what the conversion could not carry.
#[derive(Debug, Clone, Default)]
pub struct Converted {
    /// The grasps, in file order.
    pub grasps: Vec<GraspRecord>,
    /// Information dropped on the way, one line per kind.
    pub warnings: Vec<String>,
}

/// Grasps in `bytes` of `format`, read with `hand`; errors say what is wrong but not where
/// the bytes came from (see [`read_files`]).
pub fn read(hand: &HandModel, format: GraspFormat, bytes: &[u8]) -> Result<Converted> {
    match format {
        GraspFormat::Holdfast => {
            let text = std::str::from_utf8(bytes).map_err(|_| {
                HoldfastError::new(ErrorKind::Parse, "a holdfast grasp file is UTF-8 JSON")
            })?;
            Ok(Converted {
                grasps: super::parse_grasps(text)?,
                warnings: Vec::new(),
            })
        }
        GraspFormat::Dexgraspnet => read_dexgraspnet(hand, bytes),
        GraspFormat::Bodex => read_bodex(hand, bytes),
    }
}

/// The grasps of several files of one format (a directory of BODex's per-grasp files, a
/// job's `grasp_files`), in the order given; errors name the file, and each warning is
/// kept once.
pub fn read_files<'a>(
    hand: &HandModel,
    format: GraspFormat,
    files: impl IntoIterator<Item = (String, &'a [u8])>,
) -> Result<Converted> {
    let mut all = Converted::default();
    for (name, bytes) in files {
        let converted = read(hand, format, bytes).map_err(|e| e.in_file(&name))?;
        all.grasps.extend(converted.grasps);
        for warning in converted.warnings {
            if !all.warnings.contains(&warning) {
                all.warnings.push(warning);
            }
        }
    }
    Ok(all)
}

/// How many grasps a dataset's `.npy` holds, from its layout alone (no hand needed), so
/// that a request can be bounded before it is converted.
pub fn count_grasps(format: GraspFormat, bytes: &[u8]) -> Result<usize> {
    let array = read_npy_objects(bytes)?;
    let Elements::Objects(objects) = &array.elements else {
        unreachable!("read_npy_objects returns object arrays");
    };
    match format {
        GraspFormat::Holdfast => Err(invalid("holdfast grasps are JSON, not .npy")),
        GraspFormat::Dexgraspnet => Ok(objects.len()),
        GraspFormat::Bodex => {
            let [dict] = &objects[..] else {
                return Err(invalid(format!(
                    "a BODex record file holds one dict (np.save of a dict); this holds an \
                     array of shape {:?}",
                    array.shape
                )));
            };
            let (key, axis) = match dict.get("robot_pose") {
                Some(_) => ("robot_pose", 1),
                None => ("grasp_qpos", 0),
            };
            match dict.get(key) {
                Some(PyValue::Array(NdArray { shape, .. })) => match shape.len() {
                    1 if key == "grasp_qpos" => Ok(1),
                    n if n > axis => Ok(shape[axis]),
                    _ => Err(invalid(format!("`{key}` has shape {shape:?}"))),
                },
                Some(other) => Err(invalid(format!(
                    "`{key}` is a {}, not a numeric array",
                    other.type_name()
                ))),
                None => Err(invalid("no `grasp_qpos` (nor BODex's `robot_pose`)")),
            }
        }
    }
}

/// The hand's joints that a record must give: the movable ones that no coupling determines.
fn independent_joints(hand: &HandModel) -> Vec<&str> {
    let followers: BTreeSet<usize> = hand
        .couplings
        .iter()
        .filter_map(|c| match c {
            Coupling::Mimic { follower, .. } | Coupling::JointEquality { follower, .. } => {
                Some(*follower)
            }
            Coupling::FixedTendon { .. } => None,
        })
        .collect();
    (0..hand.dof())
        .filter(|k| !followers.contains(k))
        .map(|k| hand.dof_joint(k).name.as_str())
        .collect()
}

/// Joint values by name, checked against `hand`: every name a movable joint, every
/// independent joint given; the error lists the unknown and the missing names.
pub fn checked_joints(
    hand: &HandModel,
    values: impl IntoIterator<Item = (String, f64)>,
) -> Result<BTreeMap<String, f64>> {
    let joints: BTreeMap<String, f64> = values.into_iter().collect();
    let unknown: Vec<&str> = joints
        .keys()
        .map(String::as_str)
        .filter(|name| {
            hand.joint_index(name)
                .is_none_or(|j| hand.joints[j].dof_index.is_none())
        })
        .collect();
    let missing: Vec<&str> = independent_joints(hand)
        .into_iter()
        .filter(|name| !joints.contains_key(*name))
        .collect();
    if unknown.is_empty() && missing.is_empty() {
        return Ok(joints);
    }
    let list = |names: &[&str]| {
        if names.is_empty() {
            "none".to_owned()
        } else {
            names.join(", ")
        }
    };
    Err(HoldfastError::new(
        ErrorKind::InvalidArgument,
        format!(
            "joint names do not match hand '{}': unknown {}; missing {}",
            hand.name,
            list(&unknown),
            list(&missing)
        ),
    ))
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

fn in_grasp(index: usize, error: HoldfastError) -> HoldfastError {
    HoldfastError::new(error.kind, format!("grasp {index}: {}", error.message))
}

fn number(value: Option<&PyValue>, what: &str) -> Result<f64> {
    let value = value.ok_or_else(|| invalid(format!("no `{what}`")))?;
    value.as_f64().filter(|v| v.is_finite()).ok_or_else(|| {
        invalid(format!(
            "`{what}` is a {}, not a finite number",
            value.type_name()
        ))
    })
}

/// The pose of the root link from the description frame's pose `frame` (object frame).
fn root_from_frame(hand: &HandModel, frame: &Isometry3<f64>) -> RootPose {
    RootPose::from_isometry(&(frame * hand.root_offset))
}

/// The description frame's pose from a record's root (the inverse of [`root_from_frame`]).
fn frame_from_root(hand: &HandModel, root: &RootPose) -> Result<Isometry3<f64>> {
    Ok(root.to_isometry()? * hand.root_offset.inverse())
}

/// Reads DexGraspNet's `.npy` (a list of dicts, or one dict).
pub fn read_dexgraspnet(hand: &HandModel, bytes: &[u8]) -> Result<Converted> {
    let array = read_npy_objects(bytes)?;
    let Elements::Objects(records) = array.elements else {
        unreachable!("read_npy_objects returns object arrays");
    };
    let mut converted = Converted::default();
    let mut dropped_initial = false;
    for (index, record) in records.iter().enumerate() {
        let grasp = dexgraspnet_record(hand, record).map_err(|e| in_grasp(index, e))?;
        dropped_initial |= record.get("qpos_st").is_some();
        converted.grasps.push(grasp);
    }
    if dropped_initial {
        converted
            .warnings
            .push("`qpos_st` (the sampler's initial poses) is not carried".to_owned());
    }
    Ok(converted)
}

fn dexgraspnet_record(hand: &HandModel, record: &PyValue) -> Result<GraspRecord> {
    let Some(PyValue::Dict(qpos)) = record.get("qpos") else {
        return Err(invalid(format!(
            "a DexGraspNet record is a dict with a `qpos` dict; this is a {}",
            record.type_name()
        )));
    };
    let mut joints = Vec::new();
    let mut pose = BTreeMap::new();
    for (key, value) in qpos {
        let PyValue::Str(name) = key else {
            return Err(invalid("a `qpos` key is not a string"));
        };
        let value = number(Some(value), &format!("qpos['{name}']"))?;
        if DEXGRASPNET_TRANSLATION.contains(&name.as_str())
            || DEXGRASPNET_ROTATION.contains(&name.as_str())
        {
            pose.insert(name.as_str(), value);
        } else {
            joints.push((name.clone(), value));
        }
    }
    let component = |name: &str| {
        pose.get(name)
            .copied()
            .ok_or_else(|| invalid(format!("`qpos` has no `{name}`")))
    };
    let translation = Vector3::new(
        component(DEXGRASPNET_TRANSLATION[0])?,
        component(DEXGRASPNET_TRANSLATION[1])?,
        component(DEXGRASPNET_TRANSLATION[2])?,
    );
    let rotation = Rotation3::from_euler_angles(
        component(DEXGRASPNET_ROTATION[0])?,
        component(DEXGRASPNET_ROTATION[1])?,
        component(DEXGRASPNET_ROTATION[2])?,
    );
    let frame = Isometry3::from_parts(
        Translation3::from(translation),
        UnitQuaternion::from_rotation_matrix(&rotation),
    );
    let scale = number(record.get("scale"), "scale")?;
    if scale <= 0.0 {
        return Err(invalid(format!("`scale` is {scale}, not positive")));
    }
    let mut energy = BTreeMap::new();
    for (theirs, ours) in DEXGRASPNET_ENERGIES {
        if let Some(value) = record.get(theirs).and_then(PyValue::as_f64) {
            energy.insert(ours.to_owned(), value);
        }
    }
    let stage = |key: &str| -> Result<Option<BTreeMap<String, f64>>> {
        let Some(value) = record.get(key) else {
            return Ok(None);
        };
        let PyValue::Dict(items) = value else {
            return Err(invalid(format!(
                "`{key}` is a {}, not a dict",
                value.type_name()
            )));
        };
        let values = items
            .iter()
            .map(|(name, value)| match name {
                PyValue::Str(name) => Ok((
                    name.clone(),
                    number(Some(value), &format!("{key}['{name}']"))?,
                )),
                _ => Err(invalid(format!("a `{key}` key is not a string"))),
            })
            .collect::<Result<Vec<_>>>()?;
        checked_joints(hand, values)
            .map(Some)
            .map_err(|e| invalid(format!("{key}: {}", e.message)))
    };
    Ok(GraspRecord {
        root: root_from_frame(hand, &frame),
        joints: checked_joints(hand, joints)?,
        contacts: Vec::new(),
        energy,
        passed_filter: None,
        pregrasp_joints: stage("pregrasp_qpos")?,
        squeeze_joints: stage("squeeze_qpos")?,
        object_scale: Some(scale),
    })
}

/// Writes grasps as DexGraspNet's `.npy` (a list of dicts).
pub fn write_dexgraspnet(hand: &HandModel, grasps: &[GraspRecord]) -> Result<Vec<u8>> {
    let records = grasps
        .iter()
        .enumerate()
        .map(|(index, grasp)| {
            let (_, q) = grasp.configuration(hand).map_err(|e| in_grasp(index, e))?;
            let frame = frame_from_root(hand, &grasp.root).map_err(|e| in_grasp(index, e))?;
            let (rx, ry, rz) = frame.rotation.to_rotation_matrix().euler_angles();
            let t = frame.translation.vector;
            let mut qpos: Vec<(PyValue, PyValue)> = (0..hand.dof())
                .map(|k| {
                    (
                        PyValue::Str(hand.dof_joint(k).name.clone()),
                        PyValue::Float(q[k]),
                    )
                })
                .collect();
            for (name, value) in DEXGRASPNET_ROTATION.iter().zip([rx, ry, rz]) {
                qpos.push((PyValue::Str((*name).to_owned()), PyValue::Float(value)));
            }
            for (name, value) in DEXGRASPNET_TRANSLATION.iter().zip([t.x, t.y, t.z]) {
                qpos.push((PyValue::Str((*name).to_owned()), PyValue::Float(value)));
            }
            let mut record = vec![
                ("scale", PyValue::Float(grasp.object_scale.unwrap_or(1.0))),
                ("qpos", PyValue::Dict(qpos)),
            ];
            for (theirs, ours) in DEXGRASPNET_ENERGIES {
                if let Some(&value) = grasp.energy.get(ours) {
                    record.push((theirs, PyValue::Float(value)));
                }
            }
            let approach = grasp.approach(hand).map_err(|e| in_grasp(index, e))?;
            let by_name = |q: &[f64]| {
                PyValue::Dict(
                    (0..hand.dof())
                        .map(|k| {
                            (
                                PyValue::Str(hand.dof_joint(k).name.clone()),
                                PyValue::Float(q[k]),
                            )
                        })
                        .collect(),
                )
            };
            if let Some(pregrasp) = &approach.pregrasp {
                record.push(("pregrasp_qpos", by_name(pregrasp)));
            }
            if let Some(squeeze) = &approach.squeeze {
                record.push(("squeeze_qpos", by_name(squeeze)));
            }
            Ok(PyValue::dict(record))
        })
        .collect::<Result<Vec<_>>>()?;
    write_npy_objects(&[records.len()], records)
}

/// `[x, y, z, qw, qx, qy, qz]` as an isometry.
fn pose7(values: &[f64], what: &str) -> Result<Isometry3<f64>> {
    let pose = RootPose {
        position: [values[0], values[1], values[2]],
        quat_wxyz: [values[3], values[4], values[5], values[6]],
    };
    pose.to_isometry()
        .map_err(|e| invalid(format!("{what}: {}", e.message)))
}

fn to_pose7(pose: &Isometry3<f64>) -> [f64; 7] {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

/// A float array's rows of `width`: `(rows, width)` or one row `(width,)`.
fn rows<'a>(value: &'a PyValue, width: usize, what: &str) -> Result<Vec<&'a [f64]>> {
    let PyValue::Array(NdArray {
        shape,
        elements: Elements::Numbers(values),
    }) = value
    else {
        return Err(invalid(format!(
            "`{what}` is a {}, not a numeric array",
            value.type_name()
        )));
    };
    if shape.last() != Some(&width) || shape.len() > 2 {
        return Err(invalid(format!(
            "`{what}` has shape {shape:?}; the hand's records are {width} wide (7 for the \
             pose, then {} joints in the hand file's order)",
            width - 7
        )));
    }
    Ok(values.chunks_exact(width).collect())
}

/// One grasp of the BODex layout: the three hand qpos vectors and the object pose.
struct BodexGrasp<'a> {
    pregrasp: &'a [f64],
    grasp: &'a [f64],
    squeeze: &'a [f64],
    object: Isometry3<f64>,
    scale: f64,
}

/// Reads one BODex or DexGraspBench `.npy` (see the module doc for the three layouts).
pub fn read_bodex(hand: &HandModel, bytes: &[u8]) -> Result<Converted> {
    let array = read_npy_objects(bytes)?;
    let dict = match &array.elements {
        Elements::Objects(objects) if objects.len() == 1 && array.shape.is_empty() => &objects[0],
        _ => {
            return Err(invalid(format!(
                "a BODex record file holds one dict (np.save of a dict); this holds an array \
                 of shape {:?}",
                array.shape
            )));
        }
    };
    let width = 7 + hand.dof();
    let scale = match dict.get("obj_scale") {
        Some(value) => number(Some(value), "obj_scale")?,
        None => 1.0,
    };
    let object = match dict.get("obj_pose") {
        Some(value) => pose7(rows(value, 7, "obj_pose")?[0], "obj_pose")?,
        None => Isometry3::identity(),
    };
    let mut grasps = Vec::new();
    if let Some(robot_pose) = dict.get("robot_pose") {
        // BODex's raw output: (1, N, 3, 7 + n), stages pregrasp, grasp, squeeze.
        let PyValue::Array(NdArray {
            shape,
            elements: Elements::Numbers(values),
        }) = robot_pose
        else {
            return Err(invalid("`robot_pose` is not a numeric array"));
        };
        if shape.len() != 4 || shape[0] != 1 || shape[2] != 3 || shape[3] != width {
            return Err(invalid(format!(
                "`robot_pose` has shape {shape:?}, not (1, N, 3, {width}) for this hand"
            )));
        }
        for grasp in values.chunks_exact(3 * width) {
            grasps.push(BodexGrasp {
                pregrasp: &grasp[..width],
                grasp: &grasp[width..2 * width],
                squeeze: &grasp[2 * width..],
                object,
                scale,
            });
        }
    } else {
        let stage = |key: &str| {
            dict.get(key)
                .ok_or_else(|| invalid(format!("no `{key}` (nor BODex's `robot_pose`)")))
                .and_then(|v| rows(v, width, key))
        };
        let (pregrasp, grasp, squeeze) = (
            stage("pregrasp_qpos")?,
            stage("grasp_qpos")?,
            stage("squeeze_qpos")?,
        );
        if pregrasp.len() != grasp.len() || squeeze.len() != grasp.len() {
            return Err(invalid(
                "`pregrasp_qpos`, `grasp_qpos` and `squeeze_qpos` have different counts",
            ));
        }
        for k in 0..grasp.len() {
            grasps.push(BodexGrasp {
                pregrasp: pregrasp[k],
                grasp: grasp[k],
                squeeze: squeeze[k],
                object,
                scale,
            });
        }
    }
    let mut converted = Converted::default();
    let mut moved_wrists = 0;
    let mut largest_move: f64 = 0.0;
    for (index, grasp) in grasps.iter().enumerate() {
        let record = bodex_record(hand, grasp).map_err(|e| in_grasp(index, e))?;
        for stage in [grasp.pregrasp, grasp.squeeze] {
            let moved = stage[..7]
                .iter()
                .zip(&grasp.grasp[..7])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if moved > 1e-9 {
                moved_wrists += 1;
                largest_move = largest_move.max(moved);
            }
        }
        converted.grasps.push(record);
    }
    if moved_wrists > 0 {
        converted.warnings.push(format!(
            "{moved_wrists} pregrasp or squeeze poses move the wrist from the grasp's (by up to \
             {largest_move:.3e} in a pose coordinate); holdfast keeps the grasp's wrist and \
             their joints"
        ));
    }
    Ok(converted)
}

fn bodex_joints(hand: &HandModel, qpos: &[f64]) -> Result<BTreeMap<String, f64>> {
    checked_joints(
        hand,
        (0..hand.dof()).map(|k| (hand.dof_joint(k).name.clone(), qpos[7 + k])),
    )
}

fn bodex_record(hand: &HandModel, grasp: &BodexGrasp<'_>) -> Result<GraspRecord> {
    if grasp.scale <= 0.0 {
        return Err(invalid(format!(
            "`obj_scale` is {}, not positive",
            grasp.scale
        )));
    }
    if let Some(bad) = [grasp.pregrasp, grasp.grasp, grasp.squeeze]
        .iter()
        .flat_map(|stage| stage.iter())
        .find(|v| !v.is_finite())
    {
        return Err(invalid(format!("a qpos value is {bad}")));
    }
    let hand_in_world = pose7(grasp.grasp, "grasp_qpos")?;
    let frame = grasp.object.inverse() * hand_in_world;
    Ok(GraspRecord {
        root: root_from_frame(hand, &frame),
        joints: bodex_joints(hand, grasp.grasp)?,
        contacts: Vec::new(),
        energy: BTreeMap::new(),
        passed_filter: None,
        pregrasp_joints: Some(bodex_joints(hand, grasp.pregrasp)?),
        squeeze_joints: Some(bodex_joints(hand, grasp.squeeze)?),
        object_scale: Some(grasp.scale),
    })
}

/// Writes each grasp as DexGraspBench's per-grasp `.npy` (what its evaluator loads), the
/// object at the origin of the world; `object_path` fills `obj_path`. A grasp without a
/// pregrasp or squeeze gets its grasp joints there, with a warning.
pub fn write_bodex(
    hand: &HandModel,
    grasps: &[GraspRecord],
    object_path: &str,
) -> Result<(Vec<Vec<u8>>, Vec<String>)> {
    let mut files = Vec::with_capacity(grasps.len());
    let mut without_approach = 0;
    for (index, grasp) in grasps.iter().enumerate() {
        let (_, q) = grasp.configuration(hand).map_err(|e| in_grasp(index, e))?;
        let approach = grasp.approach(hand).map_err(|e| in_grasp(index, e))?;
        let frame = frame_from_root(hand, &grasp.root).map_err(|e| in_grasp(index, e))?;
        let pose = to_pose7(&frame);
        let qpos = |joints: &[f64]| {
            let values: Vec<f64> = pose.iter().chain(joints).copied().collect();
            PyValue::float_array(vec![values.len()], values)
        };
        if approach.pregrasp.is_none() || approach.squeeze.is_none() {
            without_approach += 1;
        }
        let record = PyValue::dict([
            (
                "obj_pose",
                PyValue::float_array(vec![7], to_pose7(&Isometry3::identity()).to_vec()),
            ),
            (
                "obj_scale",
                PyValue::Float(grasp.object_scale.unwrap_or(1.0)),
            ),
            ("obj_path", PyValue::Str(object_path.to_owned())),
            (
                "pregrasp_qpos",
                qpos(approach.pregrasp.as_deref().unwrap_or(&q)),
            ),
            ("grasp_qpos", qpos(&q)),
            (
                "squeeze_qpos",
                qpos(approach.squeeze.as_deref().unwrap_or(&q)),
            ),
        ]);
        files.push(write_npy_objects(&[], vec![record])?);
    }
    let mut warnings = Vec::new();
    if without_approach > 0 {
        warnings.push(format!(
            "{without_approach} grasps have no pregrasp_joints or squeeze_joints: their grasp \
             joints were written there"
        ));
    }
    Ok((files, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dexgraspnet_euler_angles_are_static_xyz() {
        // transforms3d's euler2mat(0.3, -0.2, 1.1, 'sxyz') = Rz(1.1)·Ry(-0.2)·Rx(0.3).
        let r = Rotation3::from_euler_angles(0.3_f64, -0.2, 1.1);
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), 1.1)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), -0.2)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        assert!((r.matrix() - expected.matrix()).norm() < 1e-15);
        let (x, y, z) = r.euler_angles();
        assert!((x - 0.3).abs() < 1e-14 && (y + 0.2).abs() < 1e-14 && (z - 1.1).abs() < 1e-14);
    }

    #[test]
    fn quaternion_order_is_wxyz() {
        let pose = pose7(&[0.1, 0.2, 0.3, 0.0, 1.0, 0.0, 0.0], "p").unwrap();
        // w = 0, x = 1: a half turn about x.
        let turned = pose.rotation * Vector3::y();
        assert!((turned + Vector3::y()).norm() < 1e-12);
        assert_eq!(to_pose7(&pose)[4].abs(), 1.0);
    }
}
