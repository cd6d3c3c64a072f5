//! Format-independent assembly: a loader fills a [`RawHand`] (links and joints by name);
//! [`assemble`] checks the tree (unknown links, two parents, cycles, roots), cuts the
//! subtree at `root_link`, orders links and joints, resolves couplings and computes the
//! self-collision pairs and surface points.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use crate::error::Result;

use super::{
    Actuator, CollisionShape, Coupling, HandFormat, HandLoadOptions, HandModel, Inertial, Joint,
    JointKind, Link, LoopConstraint, LoopKind, Transmission, invalid, rigid_groups, surface,
};

/// A link as a loader reads it.
pub(crate) struct RawLink {
    pub name: String,
    pub shapes: Vec<CollisionShape>,
    pub inertial: Option<Inertial>,
}

/// A joint as a loader reads it: links by name; `joint.parent`, `joint.child` and
/// `joint.dof_index` are filled in by [`assemble`].
pub(crate) struct RawJoint {
    pub parent: String,
    pub child: String,
    pub joint: Joint,
}

impl RawJoint {
    /// A joint from `parent` to `child` (link names) with the given kinematics (rad or m).
    pub fn new(parent: String, child: String, joint: JointSpec) -> Self {
        let JointSpec {
            name,
            kind,
            origin,
            axis,
            child_offset,
            lower,
            upper,
        } = joint;
        RawJoint {
            parent,
            child,
            joint: Joint {
                name,
                kind,
                parent: 0,
                child: 0,
                origin,
                axis,
                child_offset,
                lower,
                upper,
                effort: None,
                velocity: None,
                armature: None,
                damping: None,
                spring: None,
                dof_index: None,
            },
        }
    }

    /// A fixed joint welding `child` to `parent` at `origin`.
    pub fn fixed(name: String, parent: String, child: String, origin: Isometry3<f64>) -> Self {
        RawJoint::new(
            parent,
            child,
            JointSpec {
                name,
                kind: JointKind::Fixed,
                origin,
                axis: Vector3::x_axis(),
                child_offset: Isometry3::identity(),
                lower: 0.0,
                upper: 0.0,
            },
        )
    }
}

/// The kinematic part of a joint every format has (fields as in [`Joint`]).
pub(crate) struct JointSpec {
    pub name: String,
    pub kind: JointKind,
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    pub child_offset: Isometry3<f64>,
    pub lower: f64,
    pub upper: f64,
}

/// A coupling as a loader reads it (joints by name); fields as in [`Coupling`].
pub(crate) enum RawCoupling {
    Mimic {
        follower: String,
        leader: String,
        multiplier: f64,
        offset: f64,
    },
    FixedTendon {
        name: Option<String>,
        terms: Vec<(String, f64)>,
        range: Option<[f64; 2]>,
    },
    JointEquality {
        name: Option<String>,
        follower: String,
        leader: Option<String>,
        polycoef: [f64; 5],
    },
}

/// A closed loop as a loader reads it (links by name; fields as in [`LoopConstraint`]).
pub(crate) struct RawLoop {
    pub name: Option<String>,
    pub kind: LoopKind,
    pub link_a: String,
    /// `None`: the world, i.e. the root link the hand is held by.
    pub link_b: Option<String>,
    /// In `link_a`'s frame (m).
    pub anchor_a: Point3<f64>,
    /// For a weld, the pose of `link_b` in `link_a`'s frame the file gives.
    pub relative: Option<Isometry3<f64>>,
}

/// An actuator as a loader reads it (its joint or tendon by name; fields as in
/// [`Actuator`]).
pub(crate) struct RawActuator {
    pub name: Option<String>,
    pub kind: &'static str,
    pub joint: Option<String>,
    pub tendon: Option<String>,
    pub gear: f64,
    pub gain: f64,
    pub bias: [f64; 3],
    pub ctrl_range: Option<[f64; 2]>,
    pub force_range: Option<[f64; 2]>,
}

/// Everything a loader extracts from a file.
pub(crate) struct RawHand {
    pub name: String,
    pub format: HandFormat,
    pub file: Option<PathBuf>,
    pub links: Vec<RawLink>,
    pub joints: Vec<RawJoint>,
    pub couplings: Vec<RawCoupling>,
    pub loops: Vec<RawLoop>,
    pub actuators: Vec<RawActuator>,
    /// Link pairs the file excludes from collision (MJCF `<contact><exclude>`).
    pub excluded_pairs: Vec<(String, String)>,
    /// MJCF joint reference positions by joint name (rad or m), for joint equalities.
    pub joint_refs: HashMap<String, f64>,
    /// Pose of each root link (no parent joint) in the file's world frame, where it is not
    /// the identity (an MJCF root body's `pos`/`quat`).
    pub root_offsets: HashMap<String, Isometry3<f64>>,
    pub warnings: Vec<String>,
}

/// Checks the raw description and builds the hand model.
pub(crate) fn assemble(raw: RawHand, opts: &HandLoadOptions) -> Result<HandModel> {
    let RawHand {
        name,
        format,
        file,
        links: raw_links,
        joints: raw_joints,
        couplings: raw_couplings,
        loops: raw_loops,
        actuators: raw_actuators,
        excluded_pairs,
        joint_refs,
        root_offsets,
        mut warnings,
    } = raw;

    let link_ids = unique_names(raw_links.iter().map(|l| l.name.as_str()), "link")?;
    unique_names(raw_joints.iter().map(|j| j.joint.name.as_str()), "joint")?;

    // Parent and child links must exist; a link has at most one parent joint.
    let mut parent_joint: Vec<Option<usize>> = vec![None; raw_links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); raw_links.len()];
    let mut ends = Vec::with_capacity(raw_joints.len());
    for (ji, j) in raw_joints.iter().enumerate() {
        let lookup = |link: &str, role: &str| {
            link_ids.get(link).copied().ok_or_else(|| {
                invalid(format!(
                    "joint '{}' names {role} link '{link}', which does not exist",
                    j.joint.name
                ))
            })
        };
        let (p, c) = (lookup(&j.parent, "parent")?, lookup(&j.child, "child")?);
        if let Some(other) = parent_joint[c] {
            return Err(invalid(format!(
                "link '{}' has two parents: joints '{}' and '{}' both name it as child",
                j.child, raw_joints[other].joint.name, j.joint.name
            )));
        }
        // NaN limits fail this comparison too.
        if j.joint
            .lower
            .partial_cmp(&j.joint.upper)
            .is_none_or(|o| o.is_gt())
        {
            return Err(invalid(format!(
                "joint '{}' has invalid limits: lower {} must not exceed upper {}",
                j.joint.name, j.joint.lower, j.joint.upper
            )));
        }
        parent_joint[c] = Some(ji);
        children[p].push(ji);
        ends.push((p, c));
    }

    let roots: Vec<usize> = (0..raw_links.len())
        .filter(|&l| parent_joint[l].is_none())
        .collect();
    if let Some(cycle) = find_cycle(&parent_joint, &ends, &roots) {
        let names: Vec<&str> = cycle.iter().map(|&l| raw_links[l].name.as_str()).collect();
        return Err(invalid(format!(
            "kinematic cycle through links {}",
            names.join(" → ")
        )));
    }
    let root = match &opts.root_link {
        Some(wanted) => *link_ids.get(wanted.as_str()).ok_or_else(|| {
            invalid(format!(
                "root link '{wanted}' does not exist (links: {})",
                name_list(raw_links.iter().map(|l| l.name.as_str()))
            ))
        })?,
        None => match roots.as_slice() {
            [only] => *only,
            [] => return Err(invalid("the hand has no links")),
            many => {
                return Err(invalid(format!(
                    "the description has {} root links ({}); pick one with root_link",
                    many.len(),
                    name_list(many.iter().map(|&l| raw_links[l].name.as_str()))
                )));
            }
        },
    };

    // Depth-first order from the root, children in file order: links[0] is the root,
    // joints come after their parent link's joint.
    let mut link_order = vec![root];
    let mut joint_order = Vec::new();
    let mut stack: Vec<usize> = children[root].iter().rev().copied().collect();
    while let Some(ji) = stack.pop() {
        joint_order.push(ji);
        let c = ends[ji].1;
        link_order.push(c);
        stack.extend(children[c].iter().rev().copied());
    }
    let mut new_link = vec![usize::MAX; raw_links.len()];
    for (new, &old) in link_order.iter().enumerate() {
        new_link[old] = new;
    }

    let mut raw_links: Vec<Option<RawLink>> = raw_links.into_iter().map(Some).collect();
    let mut raw_joints: Vec<Option<RawJoint>> = raw_joints.into_iter().map(Some).collect();
    let mut links: Vec<Link> = link_order
        .iter()
        .map(|&old| {
            let l = raw_links[old].take().expect("each link is ordered once");
            Link {
                name: l.name,
                shapes: l.shapes,
                inertial: l.inertial,
                parent_joint: None,
            }
        })
        .collect();
    let mut joints = Vec::with_capacity(joint_order.len());
    let mut movable_joints = Vec::new();
    for (new, &old) in joint_order.iter().enumerate() {
        let j = raw_joints[old]
            .take()
            .expect("each joint is ordered once")
            .joint;
        let child = new_link[ends[old].1];
        links[child].parent_joint = Some(new);
        let dof_index = j.kind.is_movable().then(|| {
            movable_joints.push(new);
            movable_joints.len() - 1
        });
        joints.push(Joint {
            parent: new_link[ends[old].0],
            child,
            dof_index,
            ..j
        });
    }
    let topological_order: Vec<usize> = (0..joints.len()).collect();

    if links.iter().all(|l| l.shapes.is_empty()) {
        return Err(invalid(format!(
            "the hand has no collision geometry (links: {})",
            name_list(links.iter().map(|l| l.name.as_str()))
        )));
    }

    let dof_by_name: HashMap<&str, Option<usize>> = joints
        .iter()
        .map(|j| (j.name.as_str(), j.dof_index))
        .collect();
    let couplings = resolve_couplings(raw_couplings, &dof_by_name, &joint_refs, &mut warnings)?;
    let actuators = resolve_actuators(raw_actuators, &dof_by_name, &couplings, &mut warnings);

    let mut link_chains: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
    for j in &joints {
        let mut chain = link_chains[j.parent].clone();
        chain.extend(j.dof_index);
        link_chains[j.child] = chain;
    }

    let rigid_groups = rigid_groups(&links, &joints);
    let new_ids: HashMap<&str, usize> = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let mut excluded = HashSet::new();
    for (a, b) in &excluded_pairs {
        match (new_ids.get(a.as_str()), new_ids.get(b.as_str())) {
            (Some(&x), Some(&y)) => {
                excluded.insert((x.min(y), x.max(y)));
            }
            _ => warnings.push(format!(
                "contact exclude names '{a}' and '{b}', not both links of the hand; ignored"
            )),
        }
    }
    let self_collision_pairs = self_collision_pairs(&links, &joints, &rigid_groups, &excluded);

    let root_offset = root_offsets
        .get(links[0].name.as_str())
        .copied()
        .unwrap_or_else(Isometry3::identity);
    let mut model = HandModel {
        root_offset,
        name,
        format,
        file,
        links,
        joints,
        root: 0,
        topological_order,
        movable_joints,
        couplings,
        loops: Vec::new(),
        loop_closure: None,
        actuators,
        self_collision_pairs,
        contact_candidates: Vec::new(),
        penetration_keypoints: Vec::new(),
        warnings,
        link_chains,
    };
    let (loops, loop_warnings) = resolve_loops(&model, raw_loops, &joint_refs, opts)?;
    model.loops = loops;
    model.warnings.extend(loop_warnings);
    match model.build_loop_closure() {
        Some(Ok(closure)) => model.loop_closure = Some(closure),
        Some(Err(reason)) => {
            if !opts.allow_unsupported {
                return Err(invalid(format!(
                    "{reason}; the mechanism cannot be built (allow_unsupported drops its loops)"
                )));
            }
            model
                .warnings
                .push(format!("{reason}; every loop dropped (allow_unsupported)"));
            model.loops.clear();
        }
        None => {}
    }
    model.contact_candidates =
        surface::automatic_candidates(&model, &rigid_groups, opts.candidates_per_link, opts.seed);
    model.penetration_keypoints =
        surface::penetration_keypoints(&model, &rigid_groups, opts.keypoints_per_link, opts.seed);
    Ok(model)
}

/// Loops by link index, closed at the file's reference configuration (every joint at its
/// `ref`, followers from their leaders), and the warnings they gave. A loop between two links
/// the hand does not contain (both cut off by `root_link`) is irrelevant to it: a warning. One
/// that names a single absent link, or ties a link to itself, cannot be honoured: an error
/// unless `allow_unsupported`, then a warning and dropped.
fn resolve_loops(
    model: &HandModel,
    raw: Vec<RawLoop>,
    joint_refs: &HashMap<String, f64>,
    opts: &HandLoadOptions,
) -> Result<(Vec<LoopConstraint>, Vec<String>)> {
    let ids: HashMap<&str, usize> = model
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let mut reference: Vec<f64> = model
        .movable_joints
        .iter()
        .map(|&j| {
            joint_refs
                .get(&model.joints[j].name)
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    model.apply_couplings(&mut reference);
    let mut poses = Vec::new();
    model.forward_kinematics(&Isometry3::identity(), &reference, &mut poses)?;
    let mut loops = Vec::new();
    let mut warnings = Vec::new();
    for l in raw {
        let label = format!(
            "{} equality {}between '{}' and '{}'",
            l.kind.as_str(),
            l.name
                .as_deref()
                .map(|n| format!("'{n}' "))
                .unwrap_or_default(),
            l.link_a,
            l.link_b.as_deref().unwrap_or("the world")
        );
        let a = ids.get(l.link_a.as_str()).copied();
        let b = match &l.link_b {
            Some(name) => ids.get(name.as_str()).copied(),
            None => Some(model.root),
        };
        let problem = match (a, b) {
            (None, None) => {
                warnings.push(format!(
                    "{label}: neither body is part of the hand; the loop is ignored"
                ));
                continue;
            }
            (Some(a), Some(b)) if a == b => format!("{label} ties a body to itself"),
            (Some(a), Some(b)) => {
                loops.push(LoopConstraint::closed_at(
                    l.name,
                    l.kind,
                    (a, b),
                    l.anchor_a,
                    l.relative,
                    &poses,
                ));
                continue;
            }
            (None, _) => format!("{label}: body '{}' is not part of the hand", l.link_a),
            (_, None) => format!(
                "{label}: body '{}' is not part of the hand",
                l.link_b.as_deref().unwrap_or_default()
            ),
        };
        if !opts.allow_unsupported {
            return Err(invalid(format!(
                "{problem}; the mechanism cannot be built without it (allow_unsupported \
                 drops it)"
            )));
        }
        warnings.push(format!("{problem}; dropped (allow_unsupported)"));
    }
    Ok((loops, warnings))
}

/// Actuators by configuration index. One whose joint or tendon the hand does not have (a
/// joint cut off by `root_link`, a name the file does not define) drives nothing here: a
/// warning, and dropped.
fn resolve_actuators(
    raw: Vec<RawActuator>,
    dof_by_name: &HashMap<&str, Option<usize>>,
    couplings: &[Coupling],
    warnings: &mut Vec<String>,
) -> Vec<Actuator> {
    let mut actuators = Vec::new();
    for a in raw {
        let label = format!("actuator '{}'", a.name.as_deref().unwrap_or("(unnamed)"));
        let transmission = match (&a.joint, &a.tendon) {
            (Some(joint), _) => match dof_by_name.get(joint.as_str()) {
                Some(Some(k)) => Transmission::Joint(*k),
                _ => {
                    warnings.push(format!(
                        "{label} names joint '{joint}', which the hand does not contain or \
                         cannot move; ignored"
                    ));
                    continue;
                }
            },
            (None, Some(tendon)) => {
                let found = couplings.iter().find_map(|c| match c {
                    Coupling::FixedTendon { name, terms, .. }
                        if name.as_deref() == Some(tendon.as_str()) =>
                    {
                        Some(terms.clone())
                    }
                    _ => None,
                });
                match found {
                    Some(terms) => Transmission::Tendon {
                        name: Some(tendon.clone()),
                        terms,
                    },
                    None => {
                        warnings.push(format!(
                            "{label} names tendon '{tendon}', which the hand does not contain; \
                             ignored"
                        ));
                        continue;
                    }
                }
            }
            (None, None) => continue, // the loader refused or dropped it
        };
        actuators.push(Actuator {
            name: a.name,
            kind: a.kind,
            transmission,
            gear: a.gear,
            gain: a.gain,
            bias: a.bias,
            ctrl_range: a.ctrl_range,
            force_range: a.force_range,
        });
    }
    actuators
}

/// Name → index, rejecting duplicates.
fn unique_names<'a>(
    names: impl Iterator<Item = &'a str>,
    what: &str,
) -> Result<HashMap<&'a str, usize>> {
    let mut ids = HashMap::new();
    for (i, n) in names.enumerate() {
        if ids.insert(n, i).is_some() {
            return Err(invalid(format!("two {what}s are named '{n}'")));
        }
    }
    Ok(ids)
}

fn name_list<'a>(names: impl Iterator<Item = &'a str>) -> String {
    let names: Vec<&str> = names.collect();
    if names.len() > 12 {
        format!("{}, ... ({} in all)", names[..12].join(", "), names.len())
    } else {
        names.join(", ")
    }
}

/// A cycle of links, if one exists. Every link has at most one parent, so a link not
/// reachable from any root lies on (or below) a cycle: walking up from it repeats a link.
fn find_cycle(
    parent_joint: &[Option<usize>],
    ends: &[(usize, usize)],
    roots: &[usize],
) -> Option<Vec<usize>> {
    let n = parent_joint.len();
    let mut reachable = vec![false; n];
    let mut stack = roots.to_vec();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &(p, c) in ends {
        children[p].push(c);
    }
    while let Some(l) = stack.pop() {
        if !std::mem::replace(&mut reachable[l], true) {
            stack.extend(&children[l]);
        }
    }
    let start = (0..n).find(|&l| !reachable[l])?;
    let mut path = vec![start];
    let mut seen = HashSet::from([start]);
    let mut current = start;
    while let Some(j) = parent_joint[current] {
        current = ends[j].0;
        if !seen.insert(current) {
            let first = path.iter().position(|&l| l == current).unwrap_or(0);
            let mut cycle: Vec<usize> = path[first..].iter().rev().copied().collect();
            cycle.push(cycle[0]);
            return Some(cycle);
        }
        path.push(current);
    }
    None
}

/// Couplings by configuration index; unknown or fixed joints are warnings (the coupling is
/// dropped). Determining couplings come first in an order where every leader is computed
/// before its follower; a cycle of followers is an error.
fn resolve_couplings(
    raw: Vec<RawCoupling>,
    dof_by_name: &HashMap<&str, Option<usize>>,
    joint_refs: &HashMap<String, f64>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Coupling>> {
    let mut determining = Vec::new();
    let mut constraints = Vec::new();
    for c in raw {
        let (label, names) = match &c {
            RawCoupling::Mimic {
                follower, leader, ..
            } => (
                format!("mimic of joint '{follower}'"),
                vec![follower.clone(), leader.clone()],
            ),
            RawCoupling::FixedTendon { name, terms, .. } => (
                format!("tendon '{}'", name.as_deref().unwrap_or("(unnamed)")),
                terms.iter().map(|(n, _)| n.clone()).collect(),
            ),
            RawCoupling::JointEquality {
                name,
                follower,
                leader,
                ..
            } => (
                format!(
                    "joint equality '{}'",
                    name.as_deref().unwrap_or("(unnamed)")
                ),
                std::iter::once(follower.clone())
                    .chain(leader.clone())
                    .collect(),
            ),
        };
        let mut resolved = Vec::new();
        for n in &names {
            match dof_by_name.get(n.as_str()) {
                Some(Some(k)) => resolved.push(*k),
                Some(None) => {
                    warnings.push(format!("{label} names fixed joint '{n}'; coupling ignored"))
                }
                None => warnings.push(format!(
                    "{label} names joint '{n}', which the hand does not contain; coupling ignored"
                )),
            }
        }
        if resolved.len() != names.len() {
            continue;
        }
        let reference = |n: &str| joint_refs.get(n).copied().unwrap_or(0.0);
        match c {
            RawCoupling::Mimic {
                multiplier, offset, ..
            } => determining.push(Coupling::Mimic {
                follower: resolved[0],
                leader: resolved[1],
                multiplier,
                offset,
            }),
            RawCoupling::FixedTendon {
                name, terms, range, ..
            } => constraints.push(Coupling::FixedTendon {
                name,
                terms: resolved
                    .iter()
                    .zip(&terms)
                    .map(|(&k, (_, coef))| (k, *coef))
                    .collect(),
                range,
            }),
            RawCoupling::JointEquality {
                name,
                follower,
                leader,
                polycoef,
            } => determining.push(Coupling::JointEquality {
                name,
                follower: resolved[0],
                leader: resolved.get(1).copied(),
                polycoef,
                refs: [
                    reference(&follower),
                    leader.as_deref().map_or(0.0, reference),
                ],
            }),
        }
    }

    // Order determining couplings leader-first; a follower named twice keeps the first.
    let mut by_follower: HashMap<usize, Coupling> = HashMap::new();
    let mut followers = Vec::new();
    for c in determining {
        let f = follower_of(&c);
        if by_follower.contains_key(&f) {
            warnings.push(format!(
                "configuration entry {f} is the follower of two couplings; the second is ignored"
            ));
            continue;
        }
        followers.push(f);
        by_follower.insert(f, c);
    }
    let mut ordered = Vec::new();
    let mut state: HashMap<usize, u8> = HashMap::new(); // 1 visiting, 2 done
    fn visit(
        f: usize,
        by_follower: &HashMap<usize, Coupling>,
        state: &mut HashMap<usize, u8>,
        ordered: &mut Vec<Coupling>,
    ) -> std::result::Result<(), usize> {
        match state.get(&f) {
            Some(2) => return Ok(()),
            Some(_) => return Err(f),
            None => {}
        }
        let Some(c) = by_follower.get(&f) else {
            return Ok(());
        };
        state.insert(f, 1);
        if let Some(l) = leader_of(c) {
            visit(l, by_follower, state, ordered)?;
        }
        state.insert(f, 2);
        ordered.push(c.clone());
        Ok(())
    }
    for f in followers {
        visit(f, &by_follower, &mut state, &mut ordered).map_err(|k| {
            invalid(format!(
                "couplings form a cycle through configuration entry {k}: followers depend on each other"
            ))
        })?;
    }
    ordered.extend(constraints);
    Ok(ordered)
}

fn follower_of(c: &Coupling) -> usize {
    match c {
        Coupling::Mimic { follower, .. } | Coupling::JointEquality { follower, .. } => *follower,
        Coupling::FixedTendon { .. } => usize::MAX,
    }
}

fn leader_of(c: &Coupling) -> Option<usize> {
    match c {
        Coupling::Mimic { leader, .. } => Some(*leader),
        Coupling::JointEquality { leader, .. } => *leader,
        Coupling::FixedTendon { .. } => None,
    }
}

/// Pairs of links with collision geometry that may collide: not in the same rigid body, not
/// in rigid bodies joined by a movable joint, not excluded by the file. Rigid bodies without
/// collision geometry are kinematic frames (the dummy link between the two revolute joints of
/// a 2-DOF knuckle, say): a body counts as adjacent to its nearest ancestor with geometry and
/// to every geometry-free body on the way, as if the frames were one joint.
fn self_collision_pairs(
    links: &[Link],
    joints: &[Joint],
    groups: &[usize],
    excluded: &HashSet<(usize, usize)>,
) -> Vec<(usize, usize)> {
    let mut group_has_shapes = vec![false; links.len()];
    for (l, link) in links.iter().enumerate() {
        group_has_shapes[groups[l]] |= !link.shapes.is_empty();
    }
    let mut parent_group: Vec<Option<usize>> = vec![None; links.len()];
    for j in joints.iter().filter(|j| j.kind.is_movable()) {
        parent_group[groups[j.child]] = Some(groups[j.parent]);
    }
    let mut adjacent: HashSet<(usize, usize)> = HashSet::new();
    for group in (0..links.len()).filter(|&g| groups[g] == g) {
        let mut ancestor = parent_group[group];
        while let Some(a) = ancestor {
            adjacent.insert((group.min(a), group.max(a)));
            if group_has_shapes[a] {
                break;
            }
            ancestor = parent_group[a];
        }
    }
    let with_shapes: Vec<usize> = (0..links.len())
        .filter(|&l| !links[l].shapes.is_empty())
        .collect();
    let mut pairs = Vec::new();
    for (i, &a) in with_shapes.iter().enumerate() {
        for &b in &with_shapes[i + 1..] {
            let (ga, gb) = (groups[a], groups[b]);
            if ga == gb
                || adjacent.contains(&(ga.min(gb), ga.max(gb)))
                || excluded.contains(&(a, b))
            {
                continue;
            }
            pairs.push((a, b));
        }
    }
    pairs
}
