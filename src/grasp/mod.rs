//! The grasp record: the JSON form of one grasp that synthesis writes, validation reads and
//! the service stores (DESIGN.md, "Inputs and outputs").
//!
//! `{"root": {"position": [x, y, z], "quat_wxyz": [w, x, y, z]}, "joints": {name: value},
//!   "contacts": [{"link", "point", "normal", "distance"}], "energy": {"total": .., term: ..},
//!   "passed_filter": bool}` — the root pose is the hand root link's pose in the object's frame
//! (the mesh frame as uploaded), in metres; joint values in rad (revolute) or m (prismatic).

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::hand::HandModel;

pub mod formats;
pub mod pickle;

/// Pose of the hand's root link in the object frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RootPose {
    /// Position of the root link frame's origin (m).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[w, x, y, z]`.
    pub quat_wxyz: [f64; 4],
}

impl RootPose {
    /// The pose of `iso`.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Self {
            position: [t.x, t.y, t.z],
            quat_wxyz: [q.w, q.i, q.j, q.k],
        }
    }

    /// The isometry of this pose. Fails on non-finite numbers or a quaternion far from unit
    /// length (|‖q‖ − 1| > 1e-3: a sign of a wrong convention, e.g. xyzw or Euler angles);
    /// nearly unit quaternions are normalised.
    pub fn to_isometry(&self) -> Result<Isometry3<f64>> {
        let [w, x, y, z] = self.quat_wxyz;
        if !self
            .position
            .iter()
            .chain(&self.quat_wxyz)
            .all(|v| v.is_finite())
        {
            return Err(invalid("root pose has a non-finite number"));
        }
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(invalid(format!(
                "root quat_wxyz [{w}, {x}, {y}, {z}] has norm {norm:.6}, not 1"
            )));
        }
        Ok(Isometry3::from_parts(
            Translation3::from(Vector3::from(self.position)),
            UnitQuaternion::new_normalize(q),
        ))
    }
}

/// One contact of a grasp: a point on the hand's surface near the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspContact {
    /// Name of the hand link the point belongs to.
    pub link: String,
    /// The point in the object frame (m).
    pub point: [f64; 3],
    /// The object's outward surface normal at the point's projection (unit).
    pub normal: [f64; 3],
    /// Signed distance of the point to the object surface (m, negative inside).
    pub distance: f64,
}

/// One grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspRecord {
    /// Root link pose in the object frame.
    pub root: RootPose,
    /// Joint values by joint name (rad or m). Joints left out take their canonical value,
    /// coupling followers follow their leaders (see [`HandModel::joint_vector`]).
    pub joints: BTreeMap<String, f64>,
    /// The contact points the grasp was made with (may be empty for grasps from elsewhere).
    #[serde(default)]
    pub contacts: Vec<GraspContact>,
    /// Energy terms and their `total` (dimensionless, as the synthesiser weighs them).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub energy: BTreeMap<String, f64>,
    /// Whether the grasp passed the synthesiser's acceptance filter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passed_filter: Option<bool>,
    /// The hand opened before it closes on the object (joint values by name, rad or m; left
    /// out joints as in `joints`), as BODex and DexGraspBench records carry it: the approach of
    /// `dexgraspbench` starts here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pregrasp_joints: Option<BTreeMap<String, f64>>,
    /// Joint targets that squeeze the object (by name, rad or m), as BODex and DexGraspBench
    /// records carry them: `dexgraspbench` closes the hand to them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squeeze_joints: Option<BTreeMap<String, f64>>,
    /// Scale factor of the object mesh this grasp was made for (dimensionless), as the
    /// datasets record it (DexGraspNet's `scale`, DexGraspBench's `obj_scale`): validation
    /// loads the object file at this multiple of its units. Absent: 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_scale: Option<f64>,
}

impl GraspRecord {
    /// The root pose and configuration vector of this grasp for `hand`.
    pub fn configuration(&self, hand: &HandModel) -> Result<(Isometry3<f64>, Vec<f64>)> {
        let root = self.root.to_isometry()?;
        Ok((root, joint_values(hand, &self.joints)?))
    }

    /// The configuration vectors of the record's pregrasp and squeeze, where it has them.
    pub fn approach(&self, hand: &HandModel) -> Result<Approach> {
        let vector = |joints: &Option<BTreeMap<String, f64>>, what: &str| {
            joints
                .as_ref()
                .map(|j| {
                    joint_values(hand, j)
                        .map_err(|e| HoldfastError::new(e.kind, format!("{what}: {}", e.message)))
                })
                .transpose()
        };
        Ok(Approach {
            pregrasp: vector(&self.pregrasp_joints, "pregrasp_joints")?,
            squeeze: vector(&self.squeeze_joints, "squeeze_joints")?,
        })
    }
}

/// A record's pregrasp and squeeze as configuration vectors (rad or m), where it has them.
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    /// The hand opened before it closes on the object.
    pub pregrasp: Option<Vec<f64>>,
    /// The joint targets that squeeze the object.
    pub squeeze: Option<Vec<f64>>,
}

/// The configuration vector of `joints` (by name) for `hand`.
fn joint_values(hand: &HandModel, joints: &BTreeMap<String, f64>) -> Result<Vec<f64>> {
    let values: HashMap<String, f64> = joints.iter().map(|(k, v)| (k.clone(), *v)).collect();
    hand.joint_vector(&values)
}

/// A file holding grasps: the synthesize output, or any JSON object with a `grasps` list.
#[derive(Debug, Clone, Deserialize)]
struct GraspsDocument {
    grasps: Vec<serde_json::Value>,
}

/// Parses the `grasps` list of a JSON document; errors name the grasp index and the problem.
pub fn parse_grasps(text: &str) -> Result<Vec<GraspRecord>> {
    let doc: GraspsDocument = serde_json::from_str(text).map_err(|e| {
        HoldfastError::new(
            ErrorKind::Parse,
            format!("not a JSON object with a `grasps` list: {e}"),
        )
    })?;
    doc.grasps
        .into_iter()
        .enumerate()
        .map(|(i, value)| {
            let grasp: GraspRecord = serde_json::from_value(value).map_err(|e| {
                HoldfastError::new(ErrorKind::InvalidArgument, format!("grasp {i}: {e}"))
            })?;
            grasp
                .root
                .to_isometry()
                .map_err(|e| HoldfastError::new(e.kind, format!("grasp {i}: {}", e.message)))?;
            Ok(grasp)
        })
        .collect()
}

fn invalid(message: impl Into<String>) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidArgument, message)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_pose_round_trips_through_isometry() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.02, 0.3), Vector3::new(0.3, -1.2, 2.0));
        let back = RootPose::from_isometry(&iso).to_isometry().unwrap();
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
    }

    #[test]
    fn quaternion_far_from_unit_is_refused() {
        let pose = RootPose {
            position: [0.0; 3],
            quat_wxyz: [0.0, 0.0, 0.0, 0.5],
        };
        let err = pose.to_isometry().unwrap_err();
        assert!(err.message.contains("norm"), "{}", err.message);
    }

    #[test]
    fn parse_grasps_names_the_bad_grasp() {
        let text = r#"{"grasps": [
            {"root": {"position": [0, 0, 0.1], "quat_wxyz": [1, 0, 0, 0]}, "joints": {"a": 0.1}},
            {"root": {"position": [0, 0], "quat_wxyz": [1, 0, 0, 0]}, "joints": {}}
        ]}"#;
        let err = parse_grasps(text).unwrap_err();
        assert!(err.message.starts_with("grasp 1:"), "{}", err.message);
        let ok = parse_grasps(r#"{"grasps": [{"root": {"position": [0, 0, 0.1], "quat_wxyz": [1, 0, 0, 0]}, "joints": {"a": 0.1}}]}"#).unwrap();
        assert_eq!(ok[0].joints["a"], 0.1);
        assert!(ok[0].contacts.is_empty());
    }
}
