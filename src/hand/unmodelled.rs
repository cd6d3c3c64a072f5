//! What a description says that the hand model does not keep. Every element and attribute
//! outside the model gets a warning naming it, where it first occurs and what was done
//! instead (one warning per element or attribute kind, with a count); those that would
//! change the mechanism (its loops, couplings or actuation) are refused unless
//! `allow_unsupported`, since a hand built without them is another mechanism.

use std::collections::BTreeMap;

use crate::error::Result;

use super::invalid;

/// How the model treats an element.
#[derive(Clone, Copy)]
enum Rule {
    /// Kept, with these attributes (others are reported).
    Modelled(&'static [&'static str]),
    /// Kept as a container of the elements below it; its attributes are reported.
    Container,
    /// Not kept; harmless to the mechanism: a warning, with what was done.
    Ignored(&'static str),
    /// Not kept, and the mechanism differs without it: refused unless allowed.
    Mechanism(&'static str),
}

/// A placement: position and any of MJCF's rotation alternatives (modelled wherever an
/// element is placed: bodies, frames, inertials, geoms).
const POSE: &[&str] = &["pos", "quat", "euler", "axisangle", "xyaxes", "zaxis"];

/// Elements that take a [`POSE`].
const PLACED: &[&str] = &["body", "frame", "inertial", "geom"];

const BODY: &[&str] = &["name", "childclass"];
const INERTIAL: &[&str] = &["mass", "diaginertia", "fullinertia"];
const JOINT: &[&str] = &[
    "name",
    "class",
    "type",
    "pos",
    "axis",
    "range",
    "limited",
    "ref",
    "damping",
    "armature",
    "stiffness",
    "springref",
];
const GEOM: &[&str] = &[
    "name",
    "class",
    "type",
    "size",
    "fromto",
    "mesh",
    "contype",
    "conaffinity",
];
const ACTUATOR: &[&str] = &[
    "name",
    "class",
    "joint",
    "tendon",
    "gear",
    "gainprm",
    "biasprm",
    "gaintype",
    "biastype",
    "dyntype",
    "kp",
    "kv",
    "ctrlrange",
    "ctrllimited",
    "forcerange",
    "forcelimited",
];

/// Why an attribute of a modelled element is not needed, where a reason is known.
fn attribute_note(element: &str, attribute: &str) -> &'static str {
    match (element, attribute) {
        (_, "rgba" | "material" | "group") => "appearance is not modelled; ignored",
        (
            "geom" | "pair",
            "friction" | "condim" | "solref" | "solimp" | "solmix" | "priority" | "margin" | "gap",
        ) => "contact friction and softness are the protocol's; ignored",
        ("geom", "mass" | "density" | "shellinertia") => {
            "link masses come from <inertial>, else the protocol's link density; ignored"
        }
        ("joint", "solreflimit" | "solimplimit" | "margin") => {
            "joint limits are rigid in simulation; ignored"
        }
        ("joint", "frictionloss") => "joint dry friction is not modelled; ignored",
        ("mesh", _) => "the mesh is used as its file stores it, scaled; ignored",
        ("compiler", _) => {
            "this compiler setting does not change the hand's geometry here; ignored"
        }
        _ => "not modelled; ignored",
    }
}

/// The rule for MJCF element `node` whose parent is `parent`.
fn mjcf_rule(parent: &str, node: &roxmltree::Node) -> Rule {
    match (parent, node.tag_name().name()) {
        (_, "mujoco") => Rule::Modelled(&["model"]),
        (_, "compiler") => Rule::Modelled(&[
            "angle",
            "autolimits",
            "meshdir",
            "assetdir",
            "eulerseq",
            "texturedir",
        ]),
        (_, "include") => Rule::Modelled(&["file"]),
        (_, "default") => Rule::Modelled(&["class"]),
        ("asset", "mesh") | ("default", "mesh") => {
            Rule::Modelled(&["name", "file", "scale", "class", "content_type"])
        }
        ("equality", "tendon") => Rule::Mechanism("a tendon equality couples tendon lengths"),
        (_, "asset" | "worldbody" | "contact" | "equality" | "tendon" | "actuator") => {
            Rule::Container
        }
        ("contact", "exclude") => Rule::Modelled(&["name", "body1", "body2"]),
        ("equality", "connect") => {
            Rule::Modelled(&["name", "class", "body1", "body2", "anchor", "active"])
        }
        ("equality", "weld") => Rule::Modelled(&[
            "name", "class", "body1", "body2", "relpose", "anchor", "active",
        ]),
        ("equality", "joint") => {
            Rule::Modelled(&["name", "class", "joint1", "joint2", "polycoef", "active"])
        }
        ("tendon", "fixed") => Rule::Modelled(&["name", "class", "range", "limited"]),
        ("fixed", "joint") => Rule::Modelled(&["joint", "coef"]),
        ("worldbody" | "body" | "frame", "body") => Rule::Modelled(BODY),
        ("worldbody" | "body" | "frame", "frame") => Rule::Modelled(BODY),
        ("body", "inertial") => Rule::Modelled(INERTIAL),
        ("body" | "default", "joint") => Rule::Modelled(JOINT),
        ("body", "freejoint") => Rule::Modelled(&["name"]),
        ("worldbody" | "body" | "frame" | "default", "geom") => Rule::Modelled(GEOM),
        (
            "actuator" | "default",
            "motor" | "position" | "velocity" | "general" | "intvelocity" | "damper" | "cylinder"
            | "muscle" | "adhesion",
        ) => Rule::Modelled(ACTUATOR),
        ("contact", "pair") => Rule::Ignored(
            "explicit contact pairs are not modelled (hand and object collide by the protocol's \
             rules); ignored",
        ),
        ("equality", "flex") => Rule::Mechanism("a flex equality constrains a deformable body"),
        ("tendon", "spatial") => {
            Rule::Mechanism("a spatial tendon routes through sites and couples the joints it spans")
        }
        (_, "flex" | "flexcomp" | "composite" | "deformable" | "skin") => {
            Rule::Mechanism("deformable bodies are not modelled")
        }
        (_, "site") => Rule::Ignored("sites are markers; ignored"),
        (_, "camera" | "light") => {
            Rule::Ignored("cameras and lights are not part of a hand; ignored")
        }
        (_, "material" | "texture" | "hfield" | "visual") => {
            Rule::Ignored("appearance is not modelled; ignored")
        }
        (_, "sensor") => Rule::Ignored("sensors are not modelled; ignored"),
        (_, "keyframe") => {
            Rule::Ignored("keyframes are not used: the grasp gives the pose; ignored")
        }
        (_, "option" | "size" | "statistic") => {
            Rule::Ignored("simulation settings are the protocol's; ignored")
        }
        (_, "custom" | "extension" | "plugin") => Rule::Ignored("not modelled; ignored"),
        _ => Rule::Ignored("not modelled; ignored"),
    }
}

/// The rule for URDF element `node` whose parent is `parent`.
fn urdf_rule(parent: &str, node: &roxmltree::Node) -> Rule {
    if node
        .tag_name()
        .namespace()
        .is_some_and(|ns| ns.contains("xacro"))
    {
        return Rule::Mechanism("an unexpanded xacro macro: run xacro on the file first");
    }
    const ORIGIN: &[&str] = &["xyz", "rpy"];
    match (parent, node.tag_name().name()) {
        ("", "robot") => Rule::Modelled(&["name"]),
        ("robot", "link") => Rule::Modelled(&["name"]),
        ("link", "collision") => Rule::Modelled(&["name"]),
        ("link", "inertial") => Rule::Container,
        ("inertial", "mass") => Rule::Modelled(&["value"]),
        ("inertial", "inertia") => Rule::Modelled(&["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]),
        ("collision", "geometry") => Rule::Container,
        ("geometry", "box") => Rule::Modelled(&["size"]),
        ("geometry", "cylinder" | "capsule") => Rule::Modelled(&["radius", "length"]),
        ("geometry", "sphere") => Rule::Modelled(&["radius"]),
        ("geometry", "mesh") => Rule::Modelled(&["filename", "scale"]),
        ("collision" | "inertial" | "joint", "origin") => Rule::Modelled(ORIGIN),
        ("robot", "joint") => Rule::Modelled(&["name", "type"]),
        ("joint", "parent" | "child") => Rule::Modelled(&["link"]),
        ("joint", "axis") => Rule::Modelled(&["xyz"]),
        ("joint", "limit") => Rule::Modelled(&["lower", "upper", "effort", "velocity"]),
        ("joint", "dynamics") => Rule::Modelled(&["damping"]),
        ("joint", "mimic") => Rule::Modelled(&["joint", "multiplier", "offset"]),
        ("link", "visual") | ("robot", "material") => {
            Rule::Ignored("appearance is not modelled; ignored")
        }
        ("joint", "calibration" | "safety_controller") => {
            Rule::Ignored("not used by kinematics or simulation; ignored")
        }
        ("robot", "gazebo") => Rule::Ignored("Gazebo settings are not modelled; ignored"),
        ("robot", "transmission") => {
            let kind = node
                .children()
                .find(|c| c.has_tag_name("type"))
                .and_then(|t| t.text())
                .unwrap_or_default();
            if kind.ends_with("SimpleTransmission") {
                Rule::Ignored(
                    "a simple transmission drives one joint, as the protocol's motors do; ignored",
                )
            } else {
                Rule::Mechanism(
                    "a transmission other than a simple one couples the joints it drives",
                )
            }
        }
        _ => Rule::Ignored("not modelled; ignored"),
    }
}

/// One kind of unmodelled content, counted.
struct Finding {
    count: usize,
    /// Where it first occurs.
    first: String,
    note: &'static str,
    mechanism: bool,
}

/// The findings of one or more documents, keyed by what they are about.
#[derive(Default)]
pub(crate) struct Audit {
    findings: BTreeMap<String, Finding>,
}

impl Audit {
    /// Counts `what`; `at` says where only for its first occurrence (it costs a line
    /// lookup).
    fn note(
        &mut self,
        what: String,
        at: impl FnOnce() -> String,
        note: &'static str,
        mechanism: bool,
    ) {
        self.findings
            .entry(what)
            .and_modify(|f| f.count += 1)
            .or_insert_with(|| Finding {
                count: 1,
                first: at(),
                note,
                mechanism,
            });
    }

    /// Audits MJCF document `text` (named `document` in messages). Elements under an
    /// ignored one are not reported again; `<default>` templates are audited as the
    /// elements they configure, ignored templates not at all (their instances are).
    pub fn mjcf(&mut self, document: &str, text: &str) {
        self.walk(document, text, mjcf_rule);
    }

    /// Audits URDF document `text` (named `document` in messages).
    pub fn urdf(&mut self, document: &str, text: &str) {
        self.walk(document, text, urdf_rule);
    }

    fn walk(&mut self, document: &str, text: &str, rule: fn(&str, &roxmltree::Node) -> Rule) {
        let Ok(doc) = roxmltree::Document::parse(text) else {
            return; // the parser reports malformed markup
        };
        // Byte offsets where lines start: a node's line by binary search (roxmltree's own
        // lookup scans the text from its start, quadratic over a long description).
        let line_starts: Vec<usize> = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        let mut stack = vec![(doc.root_element(), "")];
        while let Some((node, parent)) = stack.pop() {
            let name = node.tag_name().name();
            let in_default = parent == "default";
            let at = || {
                let line = line_starts.partition_point(|&start| start <= node.range().start);
                let named = node
                    .attribute("name")
                    .map(|n| format!(" '{n}'"))
                    .unwrap_or_default();
                format!("<{name}>{named}, {document} line {line}")
            };
            let attributes: &[&str] = match rule(parent, &node) {
                Rule::Modelled(attributes) => attributes,
                Rule::Container => &[],
                Rule::Ignored(note) => {
                    if !in_default {
                        self.note(format!("<{name}>"), at, note, false);
                    }
                    continue;
                }
                Rule::Mechanism(note) => {
                    if !in_default {
                        self.note(format!("<{name}> in <{parent}>"), at, note, true);
                    }
                    continue;
                }
            };
            for attribute in node.attributes() {
                let a = attribute.name();
                let placed = PLACED.contains(&name) && POSE.contains(&a);
                if attribute.namespace().is_some() || attributes.contains(&a) || placed {
                    continue;
                }
                self.note(
                    format!("attribute '{a}' of <{name}>"),
                    at,
                    attribute_note(name, a),
                    false,
                );
            }
            let context = if name == "default" { "default" } else { name };
            for child in node.children().filter(|c| c.is_element()).rev() {
                stack.push((child, context));
            }
        }
    }

    /// The warnings, or the error listing what changes the mechanism when that is not
    /// allowed.
    pub fn finish(self, allow_unsupported: bool) -> Result<Vec<String>> {
        let describe = |what: &str, f: &Finding| {
            let times = if f.count > 1 {
                format!(" ({} times; first {})", f.count, f.first)
            } else {
                format!(" ({})", f.first)
            };
            format!("{what}{times}: {}", f.note)
        };
        let refused: Vec<String> = self
            .findings
            .iter()
            .filter(|(_, f)| f.mechanism)
            .map(|(what, f)| describe(what, f))
            .collect();
        if !refused.is_empty() && !allow_unsupported {
            return Err(invalid(format!(
                "the description uses what the hand model cannot honour, so the mechanism \
                 would differ: {} (allow_unsupported loads it without them)",
                refused.join("; ")
            )));
        }
        Ok(self
            .findings
            .iter()
            .map(|(what, f)| {
                let line = describe(what, f);
                if f.mechanism {
                    format!("{line}; dropped (allow_unsupported)")
                } else {
                    line
                }
            })
            .collect())
    }
}
