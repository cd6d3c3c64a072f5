//! What `holdfast fuzz` drives: per target, its seed corpus and one execution, through the
//! same entry points and bounds the service applies to a client's input.

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::{formats, parse_grasps};
use crate::hand::{FileConfinement, HandLoadOptions, HandModel};
use crate::jobs::catalog::Catalog;
use crate::jobs::request::JobRequest;
use crate::mesh::{MeshFormat, ObjectModel};
use crate::service::Limits;
use crate::service::routes::parse_json;

use super::mutate::{Seed, Shape};

/// A parser `holdfast fuzz` drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FuzzTarget {
    /// URDF hand uploads.
    Urdf,
    /// MJCF hand uploads.
    Mjcf,
    /// OBJ object uploads.
    Obj,
    /// STL object uploads (ASCII and binary).
    Stl,
    /// PLY object uploads (ASCII and binary).
    Ply,
    /// Grasp record files (`validate --grasps`, a validate job's grasps).
    Grasps,
    /// Job requests (`POST /v1/jobs` bodies).
    Job,
    /// The datasets' `.npy` grasp files (`validate --grasps-format`, `convert`).
    Npy,
    /// Every target above, one after the other.
    All,
}

impl FuzzTarget {
    /// Every target but `All`, in the order `all` runs them.
    pub const EACH: [FuzzTarget; 8] = [
        FuzzTarget::Urdf,
        FuzzTarget::Mjcf,
        FuzzTarget::Obj,
        FuzzTarget::Stl,
        FuzzTarget::Ply,
        FuzzTarget::Grasps,
        FuzzTarget::Job,
        FuzzTarget::Npy,
    ];

    /// The targets this one stands for.
    pub fn expand(self) -> Vec<FuzzTarget> {
        match self {
            FuzzTarget::All => Self::EACH.to_vec(),
            one => vec![one],
        }
    }

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FuzzTarget::Urdf => "urdf",
            FuzzTarget::Mjcf => "mjcf",
            FuzzTarget::Obj => "obj",
            FuzzTarget::Stl => "stl",
            FuzzTarget::Ply => "ply",
            FuzzTarget::Grasps => "grasps",
            FuzzTarget::Job => "job",
            FuzzTarget::Npy => "npy",
            FuzzTarget::All => "all",
        }
    }

    /// The file extension of saved inputs.
    pub fn extension(self) -> &'static str {
        match self {
            FuzzTarget::Urdf => "urdf",
            FuzzTarget::Mjcf => "xml",
            FuzzTarget::Obj => "obj",
            FuzzTarget::Stl => "stl",
            FuzzTarget::Ply => "ply",
            FuzzTarget::Npy => "npy",
            FuzzTarget::Grasps | FuzzTarget::Job | FuzzTarget::All => "json",
        }
    }

    /// Distinguishes the targets' input streams under one seed.
    pub fn salt(self) -> u64 {
        Self::EACH
            .iter()
            .position(|&t| t == self)
            .unwrap_or(Self::EACH.len()) as u64
            + 1
    }
}

/// Where the seed corpus comes from.
#[derive(Debug, Clone)]
pub struct CorpusDirs {
    /// The repository's fixtures (`hands/`, `objects/`).
    pub fixtures: PathBuf,
    /// The shared reference hands (MJCF), when present.
    pub shared_hands: PathBuf,
}

/// One target's execution, with what it keeps between executions (the upload directory, the
/// hands grasps are read against).
pub enum Harness {
    /// A hand upload: the description written into its upload directory, loaded as the
    /// service loads an upload (confined to that directory, meshes resolving there).
    Hand {
        /// The upload directory (removed when the harness is dropped).
        dir: PathBuf,
        /// The description's path in it.
        file: PathBuf,
    },
    /// A mesh upload: parsed under the triangle limit, then made an object.
    Mesh {
        /// The upload's format.
        format: MeshFormat,
        /// `Limits::max_triangles`.
        max_triangles: usize,
    },
    /// A grasp file: parsed, then each record's configuration, approach and kinematics for
    /// each of these hands.
    Grasps {
        /// Fixture hands.
        hands: Vec<HandModel>,
        /// The input is a dataset's `.npy` (read as DexGraspNet's and as BODex's), not JSON.
        npy: bool,
    },
    /// A job request body: deserialised and planned as at submission, then as the runner
    /// re-plans it from the stored request.
    Job {
        /// The service's default limits.
        limits: Limits,
    },
}

impl Drop for Harness {
    fn drop(&mut self) {
        if let Harness::Hand { dir, .. } = self {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> HoldfastError + '_ {
    move |e| HoldfastError::io(path, &e)
}

/// A small OBJ tetrahedron, also a mesh file of the hand uploads.
const TETRA_OBJ: &str =
    "v 0 0 0\nv 0.02 0 0\nv 0 0.02 0\nv 0 0 0.02\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

/// An MJCF fragment the hand uploads carry, for `<include>`.
const PART_XML: &str = "<mujoco><geom name=\"inc\" type=\"sphere\" size=\"0.01\"/></mujoco>\n";

impl Harness {
    /// The harness of `target` (not `All`); `work` is a fresh directory it may use.
    pub fn new(target: FuzzTarget, dirs: &CorpusDirs, work: &Path) -> Result<Harness> {
        Ok(match target {
            FuzzTarget::Urdf | FuzzTarget::Mjcf => {
                let dir = work.join("upload");
                let meshes = dir.join("meshes");
                std::fs::create_dir_all(&meshes).map_err(io_error(&meshes))?;
                let box_stl = dirs.fixtures.join("objects/box.stl");
                for (to, bytes) in [
                    (meshes.join("box.stl"), std::fs::read(&box_stl).ok()),
                    (dir.join("box.stl"), std::fs::read(&box_stl).ok()),
                    (
                        meshes.join("tetra.obj"),
                        Some(TETRA_OBJ.as_bytes().to_vec()),
                    ),
                    (meshes.join("part.xml"), Some(PART_XML.as_bytes().to_vec())),
                    (dir.join("part.xml"), Some(PART_XML.as_bytes().to_vec())),
                ] {
                    if let Some(bytes) = bytes {
                        std::fs::write(&to, bytes).map_err(io_error(&to))?;
                    }
                }
                // The Shadow hand's meshes, flat in the upload as a client would send them.
                let shadow = dirs.shared_hands.join("shadow_dexgraspnet/meshes");
                for entry in std::fs::read_dir(&shadow).into_iter().flatten().flatten() {
                    let to = dir.join(entry.file_name());
                    std::fs::copy(entry.path(), &to).map_err(io_error(&to))?;
                }
                let file = dir.join(format!("hand.{}", target.extension()));
                Harness::Hand { dir, file }
            }
            FuzzTarget::Obj | FuzzTarget::Stl | FuzzTarget::Ply => Harness::Mesh {
                format: match target {
                    FuzzTarget::Obj => MeshFormat::Obj,
                    FuzzTarget::Stl => MeshFormat::Stl,
                    _ => MeshFormat::Ply,
                },
                max_triangles: Limits::default().max_triangles,
            },
            FuzzTarget::Grasps | FuzzTarget::Npy => Harness::Grasps {
                hands: grasp_hands(&dirs.fixtures)?,
                npy: target == FuzzTarget::Npy,
            },
            FuzzTarget::Job => Harness::Job {
                limits: Limits::default(),
            },
            FuzzTarget::All => {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    "'all' is run one target at a time",
                ));
            }
        })
    }

    /// Runs one input. Errors are the expected answer to most inputs.
    pub fn run(&self, input: &[u8]) -> Result<()> {
        match self {
            Harness::Hand { dir, file } => load_upload(dir, file, input),
            Harness::Mesh {
                format,
                max_triangles,
            } => {
                let name = format!("object.{}", format.name());
                let raw = match Catalog::parse_mesh(input, *format, &name, *max_triangles) {
                    Ok(raw) => raw,
                    Err(Ok(triangles)) => {
                        return Err(HoldfastError::new(
                            ErrorKind::InvalidMesh,
                            format!("{triangles} triangles, over max_triangles"),
                        ));
                    }
                    Err(Err(e)) => return Err(e),
                };
                // What `Catalog::add_object` does before it stores anything.
                let model = ObjectModel::from_raw(&raw).map_err(|e| e.in_file(&name))?;
                serde_json::to_string(model.report()).expect("reports serialise");
                Ok(())
            }
            Harness::Grasps { hands, npy: true } => {
                // Accepted when one of the hands reads it in one of the formats.
                let mut outcome = Ok(());
                for hand in hands {
                    for read in [formats::read_dexgraspnet, formats::read_bodex] {
                        match read(hand, input) {
                            Ok(converted) => {
                                for grasp in &converted.grasps {
                                    grasp.configuration(hand)?;
                                    grasp.approach(hand)?;
                                }
                                return Ok(());
                            }
                            Err(e) => outcome = Err(e),
                        }
                    }
                }
                outcome
            }
            Harness::Grasps { hands, npy: false } => {
                // `validate --grasps` reads the file as text, as a job's grasps are text.
                let text = std::str::from_utf8(input)
                    .map_err(|e| HoldfastError::new(ErrorKind::Parse, format!("not UTF-8: {e}")))?;
                let grasps = parse_grasps(text)?;
                // Accepted when one of the hands takes every record (joint names are a hand's).
                let mut poses = Vec::new();
                let mut outcome = Ok(());
                for hand in hands {
                    let taken = grasps.iter().try_for_each(|grasp| {
                        let (root, q) = grasp.configuration(hand)?;
                        grasp.approach(hand)?;
                        hand.forward_kinematics(&root, &q, &mut poses)
                    });
                    match taken {
                        Ok(()) => return Ok(()),
                        Err(e) => outcome = Err(e),
                    }
                }
                outcome
            }
            Harness::Job { limits } => {
                // Malformed JSON (400) is a parse error, JSON of the wrong shape (422) an
                // invalid argument, as are the plan's refusals.
                let request: JobRequest = parse_json(input).map_err(|p| {
                    let kind = if p.status == 400 {
                        ErrorKind::Parse
                    } else {
                        ErrorKind::InvalidArgument
                    };
                    HoldfastError::new(kind, p.detail.clone())
                })?;
                let plan = request.plan(limits).map_err(HoldfastError::from)?;
                // The runner re-reads the stored request and plans it again: a request that
                // was accepted must still plan the same way from what was stored.
                let stored = serde_json::to_string(&request).expect("requests serialise");
                let again: JobRequest = serde_json::from_str(&stored)
                    .unwrap_or_else(|e| panic!("an accepted job request does not re-read: {e}"));
                let replanned = again.plan(limits).unwrap_or_else(|r| {
                    panic!(
                        "an accepted job request is refused when re-planned: {}",
                        HoldfastError::from(r).message
                    )
                });
                assert_eq!(plan.total, replanned.total, "a re-planned job's total");
                Ok(())
            }
        }
    }
}

/// A hand upload as `Catalog::add_hand` takes it: UTF-8 text that is not blank, written into
/// the upload's directory, loaded confined to it with the default load options and, for some
/// inputs, a root link.
fn load_upload(dir: &Path, file: &Path, description: &[u8]) -> Result<()> {
    let text = std::str::from_utf8(description).map_err(|e| {
        HoldfastError::new(
            ErrorKind::Parse,
            format!("the hand description is not UTF-8 text: {e}"),
        )
    })?;
    if text.trim().is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            "the hand description is empty",
        ));
    }
    std::fs::write(file, description).map_err(io_error(file))?;
    let model = HandModel::load(
        file,
        &HandLoadOptions {
            root_link: root_link_of(text),
            mesh_dir: Some(dir.to_path_buf()),
            confinement: Some(FileConfinement::new(dir)),
            ..HandLoadOptions::default()
        },
    )?;
    serde_json::to_string(&model.report()).expect("reports serialise");
    Ok(())
}

/// The `?root_link=` of an upload, chosen by the description's bytes (so the input alone
/// decides it): one upload in four is cut at the name of one of its `name="..."` attributes
/// (a link, body, joint or anything else, so that a wrong pick is refused too).
fn root_link_of(text: &str) -> Option<String> {
    // FNV-1a: any cheap, fixed hash of the bytes.
    let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    if hash % 4 != 0 {
        return None;
    }
    let names: Vec<&str> = text
        .split("name=\"")
        .skip(1)
        .filter_map(|rest| rest.split('"').next())
        .collect();
    let pick = (hash / 4) as usize % names.len().max(1);
    names.get(pick).map(|n| n.to_string())
}

/// The fixture hands grasp records are read against: one without couplings, one with mimic
/// joints and one with MJCF equalities and tendons.
fn grasp_hands(fixtures: &Path) -> Result<Vec<HandModel>> {
    [
        "hands/parallel_jaw.urdf",
        "hands/three_finger.urdf",
        "hands/five_finger.xml",
    ]
    .iter()
    .map(|file| super::super::load_hand_to_simulate(&fixtures.join(file), &Default::default()))
    .collect()
}

fn seed(name: impl Into<String>, bytes: impl Into<Vec<u8>>, shape: Shape) -> Seed {
    Seed {
        name: name.into(),
        bytes: bytes.into(),
        shape,
    }
}

/// Files of `dir` with `extension`, sorted (a campaign's inputs depend on the corpus order):
/// the built-ins' listing, one extension at a time so no two share a stem.
fn files(dir: &Path, extension: &str) -> Vec<PathBuf> {
    crate::jobs::builtins::files_by_stem(dir, &[extension])
        .into_values()
        .collect()
}

fn file_seeds(paths: &[PathBuf], shape: impl Fn(&[u8]) -> Shape) -> Result<Vec<Seed>> {
    paths
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p).map_err(io_error(p))?;
            Ok(seed(p.display().to_string(), bytes.clone(), shape(&bytes)))
        })
        .collect()
}

/// Binary mesh files (binary STL, binary PLY) are mutated as bytes and words; text ones by
/// lines too.
fn mesh_shape(bytes: &[u8]) -> Shape {
    let head = &bytes[..bytes.len().min(512)];
    let binary_ply = head.windows(6).any(|w| w == b"binary");
    let binary_stl = !bytes.starts_with(b"solid") && !bytes.starts_with(b"ply");
    if (bytes.starts_with(b"ply") && binary_ply) || (binary_stl && !is_text(bytes)) {
        Shape::Binary
    } else {
        Shape::Lines
    }
}

fn is_text(bytes: &[u8]) -> bool {
    bytes[..bytes.len().min(4096)]
        .iter()
        .all(|&b| b.is_ascii_graphic() || b.is_ascii_whitespace())
}

/// The seed corpus of `target`: the repository's fixtures, the shared hands when present, and
/// small inputs written here that reach what the fixtures do not (mesh references, includes,
/// binary variants, every job kind).
pub fn corpus(target: FuzzTarget, dirs: &CorpusDirs) -> Result<Vec<Seed>> {
    let hands = dirs.fixtures.join("hands");
    let objects = dirs.fixtures.join("objects");
    let mut seeds = match target {
        FuzzTarget::Urdf => {
            let mut s = file_seeds(&files(&hands, "urdf"), |_| Shape::Xml)?;
            s.push(seed("mesh_urdf", MESH_URDF, Shape::Xml));
            s
        }
        FuzzTarget::Mjcf => {
            let mut s = file_seeds(&files(&hands, "xml"), |_| Shape::Xml)?;
            let shared = [
                "allegro_right/right_hand.xml",
                "shadow_dexgraspnet/shadow_hand_wrist_free.xml",
            ]
            .map(|f| dirs.shared_hands.join(f));
            let present: Vec<PathBuf> = shared.into_iter().filter(|p| p.is_file()).collect();
            s.extend(file_seeds(&present, |_| Shape::Xml)?);
            s.push(seed("mesh_mjcf", MESH_MJCF, Shape::Xml));
            s
        }
        FuzzTarget::Obj => {
            let mut s = file_seeds(&files(&objects, "obj"), mesh_shape)?;
            s.push(seed("tetra.obj", TETRA_OBJ, Shape::Lines));
            s.push(seed("quad.obj", QUAD_OBJ, Shape::Lines));
            s
        }
        FuzzTarget::Stl => {
            let mut s = file_seeds(&files(&objects, "stl"), mesh_shape)?;
            s.push(seed("tetra_ascii.stl", tetra_ascii_stl(), Shape::Lines));
            s.push(seed("tetra_binary.stl", tetra_binary_stl(), Shape::Binary));
            s
        }
        FuzzTarget::Ply => {
            let mut s = file_seeds(&files(&objects, "ply"), mesh_shape)?;
            s.push(seed("tetra_ascii.ply", tetra_ascii_ply(), Shape::Lines));
            s.push(seed("tetra_le.ply", tetra_binary_ply(false), Shape::Binary));
            s.push(seed("tetra_be.ply", tetra_binary_ply(true), Shape::Binary));
            s
        }
        FuzzTarget::Grasps => grasp_seeds(&grasp_hands(&dirs.fixtures)?),
        FuzzTarget::Job => job_seeds(&grasp_hands(&dirs.fixtures)?),
        FuzzTarget::Npy => file_seeds(&files(&dirs.fixtures.join("formats"), "npy"), |_| {
            Shape::Binary
        })?,
        FuzzTarget::All => Vec::new(),
    };
    seeds.retain(|s| !s.bytes.is_empty());
    if seeds.is_empty() {
        return Err(HoldfastError::new(
            ErrorKind::MissingFile,
            format!(
                "no seed inputs for target {} (fixtures in {})",
                target.name(),
                dirs.fixtures.display()
            ),
        ));
    }
    Ok(seeds)
}

/// A URDF with mesh collisions (found in the upload), a mimic joint and a visual mesh that
/// is not there.
const MESH_URDF: &str = r#"<?xml version="1.0"?>
<robot name="mesh_hand">
  <link name="palm">
    <inertial><origin xyz="0 0 0"/><mass value="0.2"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://fuzz/meshes/box.stl" scale="0.5 0.5 0.5"/></geometry></collision>
    <visual><geometry><mesh filename="package://fuzz/meshes/palm.dae"/></geometry></visual>
  </link>
  <link name="left">
    <collision><geometry><mesh filename="meshes/tetra.obj"/></geometry></collision>
  </link>
  <link name="right">
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.005" length="0.03"/></geometry></collision>
  </link>
  <joint name="left_joint" type="prismatic">
    <parent link="palm"/><child link="left"/><origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>
  <joint name="right_joint" type="prismatic">
    <parent link="palm"/><child link="right"/><origin xyz="-0.02 0 0"/>
    <axis xyz="-1 0 0"/><limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
    <mimic joint="left_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
"#;

/// An MJCF with a mesh asset, an include, a fixed tendon, a joint equality and an actuator.
const MESH_MJCF: &str = r#"<mujoco model="mesh_hand">
  <compiler angle="radian" meshdir="meshes" autolimits="true"/>
  <default><default class="finger"><joint type="hinge" axis="1 0 0" range="0 1.5"/>
    <geom type="capsule" size="0.008"/></default></default>
  <asset><mesh name="palm" file="box.stl" scale="0.5 0.5 0.5"/>
    <mesh name="tip" vertex="0 0 0 0.01 0 0 0 0.01 0 0 0 0.01"/></asset>
  <worldbody>
    <body name="palm" pos="0 0 0.1" quat="1 0 0 0">
      <geom type="mesh" mesh="palm"/>
      <include file="meshes/part.xml"/>
      <body name="f1" pos="0 0 0.03" childclass="finger">
        <joint name="j1"/><geom fromto="0 0 0 0 0 0.04"/>
        <body name="f1b" pos="0 0 0.04" childclass="finger">
          <joint name="j2"/><geom fromto="0 0 0 0 0 0.03"/>
        </body>
      </body>
      <body name="f2" pos="0 0.02 0.03" euler="0 0 3.14159" childclass="finger">
        <joint name="j3" type="slide" axis="0 0 1" range="0 0.02"/><geom type="box" size="0.01 0.01 0.02"/>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="t" limited="true" range="-0.1 0.1"><joint joint="j1" coef="1"/><joint joint="j2" coef="-1"/></fixed></tendon>
  <equality><joint joint1="j2" joint2="j1" polycoef="0 1 0 0 0"/></equality>
  <actuator><position joint="j1" kp="10" forcerange="-1 1"/><motor joint="j3" gear="2"/></actuator>
</mujoco>
"#;

/// An OBJ of two quads with texture coordinates, normals, negative indices, groups and a
/// material library.
const QUAD_OBJ: &str = "mtllib box.mtl\no quads\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\n\
vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 -1\ng bottom\nusemtl m\ns off\nf 1/1/1 4/2/1 3/3/1 2/1/1\n\
g side\nf -5//1 -4//1 -1//1\nf 2 3 5\nf 3 4 5\nf 4 1 5\n";

/// The tetrahedron's vertices and outward faces.
const TETRA: ([[f32; 3]; 4], [[u32; 3]; 4]) = (
    [
        [0.0, 0.0, 0.0],
        [0.02, 0.0, 0.0],
        [0.0, 0.02, 0.0],
        [0.0, 0.0, 0.02],
    ],
    [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
);

fn tetra_ascii_stl() -> String {
    let (v, f) = TETRA;
    let mut s = String::from("solid tetra\n");
    for t in f {
        s.push_str("facet normal 0 0 0\n outer loop\n");
        for i in t {
            let p = v[i as usize];
            s.push_str(&format!("  vertex {} {} {}\n", p[0], p[1], p[2]));
        }
        s.push_str(" endloop\nendfacet\n");
    }
    s.push_str("endsolid tetra\n");
    s
}

fn tetra_binary_stl() -> Vec<u8> {
    let (v, f) = TETRA;
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(f.len() as u32).to_le_bytes());
    for t in f {
        out.extend_from_slice(&[0u8; 12]);
        for i in t {
            for c in v[i as usize] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

fn tetra_ascii_ply() -> String {
    let (v, f) = TETRA;
    let mut s = String::from(
        "ply\nformat ascii 1.0\ncomment fuzz seed\nelement vertex 4\nproperty float x\n\
         property float y\nproperty float z\nelement face 4\nproperty list uchar int \
         vertex_indices\nend_header\n",
    );
    for p in v {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    for t in f {
        s.push_str(&format!("3 {} {} {}\n", t[0], t[1], t[2]));
    }
    s
}

fn tetra_binary_ply(big_endian: bool) -> Vec<u8> {
    let (v, f) = TETRA;
    let endian = if big_endian { "big" } else { "little" };
    let mut out = format!(
        "ply\nformat binary_{endian}_endian 1.0\nelement vertex 4\nproperty double x\n\
         property double y\nproperty double z\nelement face 4\nproperty list uchar uint \
         vertex_indices\nend_header\n"
    )
    .into_bytes();
    for p in v {
        for c in p {
            let c = f64::from(c);
            out.extend_from_slice(&if big_endian {
                c.to_be_bytes()
            } else {
                c.to_le_bytes()
            });
        }
    }
    for t in f {
        out.push(3);
        for i in t {
            out.extend_from_slice(&if big_endian {
                i.to_be_bytes()
            } else {
                i.to_le_bytes()
            });
        }
    }
    out
}

/// A full grasp record for `hand`: every movable joint, contacts, energies, pregrasp and
/// squeeze.
fn grasp_record(hand: &HandModel, value: f64) -> serde_json::Value {
    let joints: serde_json::Map<String, serde_json::Value> = hand
        .movable_joints
        .iter()
        .map(|&j| (hand.joints[j].name.clone(), json!(value)))
        .collect();
    let link = hand.links.last().map_or("palm", |l| l.name.as_str());
    json!({
        "root": {"position": [0.0, -0.01, -0.12], "quat_wxyz": [0.8, 0.0, 0.6, 0.0]},
        "joints": joints,
        "contacts": [{"link": link, "point": [0.01, 0.0, 0.02], "normal": [0.0, 0.0, 1.0], "distance": -0.001}],
        "energy": {"total": 1.5, "fc": 0.3, "dis": 0.01, "pen": 0.0},
        "passed_filter": true,
        "pregrasp_joints": joints,
        "squeeze_joints": joints,
    })
}

fn grasp_seeds(hands: &[HandModel]) -> Vec<Seed> {
    let mut seeds: Vec<Seed> = hands
        .iter()
        .map(|hand| {
            let doc = json!({
                "hand": hand.name,
                "object": "sphere",
                "grasps": [grasp_record(hand, 0.1), grasp_record(hand, 0.0)],
            });
            seed(
                format!("grasps_{}", hand.name),
                doc.to_string(),
                Shape::Json,
            )
        })
        .collect();
    // The smallest record, as other tools write them.
    seeds.push(seed(
        "grasps_minimal",
        r#"{"grasps": [{"root": {"position": [0, 0, 0.1], "quat_wxyz": [1, 0, 0, 0]}, "joints": {}}]}"#,
        Shape::Json,
    ));
    seeds
}

/// Job requests of every kind, with every field and the full synthesis and protocol
/// parameter documents (so the mutator knows every key).
fn job_seeds(hands: &[HandModel]) -> Vec<Seed> {
    let synth = serde_json::to_value(crate::synth::SynthParams::default())
        .expect("synthesis parameters serialise");
    let protocol = serde_json::to_value(crate::sim::ProtocolParams::default())
        .expect("protocol parameters serialise");
    let grasps: Vec<serde_json::Value> = hands
        .iter()
        .take(2)
        .map(|h| grasp_record(h, 0.05))
        .collect();
    let docs = [
        json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere"}),
        json!({"kind": "synthesize", "hand": "three_finger", "object": "sphere", "count": 8,
               "seed": 3, "contacts": 4, "steps": 200, "contact_links": ["finger_a_distal"],
               "synth_params": synth}),
        json!({"kind": "validate", "hand": "parallel_jaw", "object": "box", "protocol": "drop/v2",
               "mu": 0.6, "mass": 0.1, "grasps": grasps, "protocol_params": protocol}),
        json!({"kind": "synthesize_and_validate", "hand": "five_finger", "object": "mug",
               "count": 4, "target": "held", "max_attempts": 40, "protocol": "dexgraspbench",
               "protocol_params": {"solver_iterations": 16, "settle_s": 0.5}}),
        json!({"kind": "synthesize_and_validate", "hand": "three_finger", "object": "box",
               "count": 2, "target": "grasps", "synth_params": {"sampler": {"steps": 10,
               "margin_refinement": {"steps": 0}}, "filter": {"min_squeeze_margin": 0.2}}}),
    ];
    docs.iter()
        .enumerate()
        .map(|(i, d)| seed(format!("job_{i}"), d.to_string(), Shape::Json))
        .collect()
}
