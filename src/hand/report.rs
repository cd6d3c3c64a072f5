//! The serialisable summary printed by `holdfast inspect-hand`.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::{Value, json};

use super::{Coupling, HandFormat, HandModel, JointKind, Transmission};

/// Summary of a hand; serialises with exactly the keys `name`, `format`, `links`, `joints`,
/// `movable_joints`, `dof`, `actuated_dof`, `actuators`, `springs`, `couplings`, `loops`,
/// `contact_candidates`, `self_collision_pairs`, `warnings`.
#[derive(Debug, Clone, Serialize)]
pub struct HandReport {
    /// Model name.
    pub name: String,
    /// `urdf` or `mjcf`.
    pub format: HandFormat,
    /// Every link with its collision shapes.
    pub links: Vec<LinkReport>,
    /// Every joint (fixed ones included).
    pub joints: Vec<JointReport>,
    /// Number of movable joints (the length of the configuration vector).
    pub movable_joints: usize,
    /// Independent degrees of freedom: movable joints less coupling followers and the rank
    /// of the closed loops' constraints.
    pub dof: usize,
    /// Degrees of freedom the file's actuators drive (the rank of their moment arms over the
    /// independent joints); `null` when the file declares no actuator.
    pub actuated_dof: Option<usize>,
    /// The actuators: `{"name", "kind", "joint" | "tendon", "gear", "gain", "bias",
    /// "ctrl_range", "force_range"}` (MuJoCo's affine form, see [`super::Actuator`]).
    pub actuators: Vec<Value>,
    /// Joint springs: `{"joint", "stiffness", "reference"}` (N·m/rad or N/m; rad or m).
    pub springs: Vec<Value>,
    /// Couplings with joints by name (`{"type": "mimic" | "fixed_tendon" | "joint_equality", ...}`).
    pub couplings: Vec<Value>,
    /// `{"total": n, "per_link": {link: count}}` for links with candidates.
    pub contact_candidates: Value,
    /// Closed loops: `{"constraints": [{"type": "connect" | "weld", "name", "link_a",
    /// "link_b", "anchor_a"}], "dependent_joints": [...]}` (anchors in `link_a`'s frame, m;
    /// the dependent joints are those the loops set from the others).
    pub loops: Value,
    /// Link name pairs that may collide with each other.
    pub self_collision_pairs: Vec<[String; 2]>,
    /// Problems that did not stop loading.
    pub warnings: Vec<String>,
}

/// One link of a [`HandReport`].
#[derive(Debug, Clone, Serialize)]
pub struct LinkReport {
    /// Link name.
    pub name: String,
    /// Number of collision shapes.
    pub collision_shapes: usize,
    /// Kind of each collision shape (`box`, `sphere`, `capsule`, `cylinder`, `convex_mesh`).
    pub shape_kinds: Vec<&'static str>,
    /// Collision surface area (m²).
    pub surface_area: f64,
}

/// One joint of a [`HandReport`].
#[derive(Debug, Clone, Serialize)]
pub struct JointReport {
    /// Joint name.
    pub name: String,
    /// `revolute`, `continuous`, `prismatic` or `fixed`.
    #[serde(rename = "type")]
    pub kind: JointKind,
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// `[lower, upper]` (rad or m) for limited movable joints, else `null`.
    pub limits: Option<[f64; 2]>,
    /// Parent link name.
    pub parent: String,
    /// Child link name.
    pub child: String,
}

impl HandModel {
    /// The `inspect-hand` summary.
    pub fn report(&self) -> HandReport {
        let link_name = |l: usize| self.links[l].name.clone();
        let space = super::JointSpace::new(self);
        let dof_name = |k: usize| self.dof_joint(k).name.clone();
        let mut per_link = BTreeMap::new();
        for c in &self.contact_candidates {
            *per_link.entry(link_name(c.link)).or_insert(0usize) += 1;
        }
        HandReport {
            name: self.name.clone(),
            format: self.format,
            links: self
                .links
                .iter()
                .map(|l| LinkReport {
                    name: l.name.clone(),
                    collision_shapes: l.shapes.len(),
                    shape_kinds: l.shapes.iter().map(|s| s.kind.name()).collect(),
                    surface_area: l.shapes.iter().fold(0.0, |total, s| total + s.area()),
                })
                .collect(),
            joints: self
                .joints
                .iter()
                .map(|j| JointReport {
                    name: j.name.clone(),
                    kind: j.kind,
                    axis: [j.axis.x, j.axis.y, j.axis.z],
                    limits: (j.kind.is_movable() && j.lower.is_finite() && j.upper.is_finite())
                        .then_some([j.lower, j.upper]),
                    parent: link_name(j.parent),
                    child: link_name(j.child),
                })
                .collect(),
            movable_joints: self.dof(),
            dof: space.mobility(),
            actuated_dof: space.actuated(),
            actuators: self
                .actuators
                .iter()
                .map(|a| {
                    let drives = match &a.transmission {
                        Transmission::Joint(k) => json!({"joint": dof_name(*k)}),
                        Transmission::Tendon { name, .. } => json!({"tendon": name}),
                    };
                    let mut entry = json!({"name": a.name, "kind": a.kind, "gear": a.gear,
                        "gain": a.gain, "bias": a.bias, "ctrl_range": a.ctrl_range,
                        "force_range": a.force_range});
                    if let (Some(entry), Value::Object(drives)) = (entry.as_object_mut(), drives) {
                        entry.extend(drives);
                    }
                    entry
                })
                .collect(),
            springs: self
                .joints
                .iter()
                .filter_map(|j| {
                    j.spring.map(|s| json!({"joint": j.name, "stiffness": s.stiffness,
                        "reference": s.reference}))
                })
                .collect(),
            couplings: self
                .couplings
                .iter()
                .map(|c| match c {
                    Coupling::Mimic {
                        follower,
                        leader,
                        multiplier,
                        offset,
                    } => json!({"type": "mimic", "follower": dof_name(*follower),
                        "leader": dof_name(*leader), "multiplier": multiplier, "offset": offset}),
                    Coupling::FixedTendon { name, terms, range } => json!({"type": "fixed_tendon",
                        "name": name, "range": range,
                        "terms": terms.iter().map(|(k, coef)| json!({"joint": dof_name(*k), "coef": coef})).collect::<Vec<_>>()}),
                    Coupling::JointEquality {
                        name,
                        follower,
                        leader,
                        polycoef,
                        refs,
                    } => json!({"type": "joint_equality", "name": name,
                        "follower": dof_name(*follower), "leader": leader.map(dof_name),
                        "polycoef": polycoef, "refs": refs}),
                })
                .collect(),
            loops: json!({
                "constraints": self.loops.iter().map(|l| json!({
                    "type": l.kind.as_str(),
                    "name": l.name,
                    "link_a": link_name(l.link_a),
                    "link_b": link_name(l.link_b),
                    "anchor_a": [l.anchor_a.x, l.anchor_a.y, l.anchor_a.z],
                })).collect::<Vec<_>>(),
                "dependent_joints": self.loop_dependent().iter().map(|&k| dof_name(k)).collect::<Vec<_>>(),
            }),
            contact_candidates: json!({
                "total": self.contact_candidates.len(),
                "per_link": per_link,
            }),
            self_collision_pairs: self
                .self_collision_pairs
                .iter()
                .map(|&(a, b)| [link_name(a), link_name(b)])
                .collect(),
            warnings: self.warnings.clone(),
        }
    }
}
