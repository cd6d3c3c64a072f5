//! What a job is: the request (kind, hand, object and the CLI's parameters) as the service
//! stores it, its checks at submission (limits, absurd values), and its run, whole on one
//! process or in parts that workers share ([`Job`]).

use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::grasp::formats::{self, Converted, GraspFormat};
use crate::grasp::{GraspRecord, parse_grasps};
use crate::hand::HandModel;
use crate::mesh::ObjectModel;
use crate::sim::ProtocolParams;
use crate::synth::{ChainSetup, SynthParams};

use super::catalog::Catalog;
use super::parts::{
    CHAINS_PER_PART, GRASPS_PER_PART, assemble_synthesis, part_count, part_params, part_range,
    synthesis_part, synthesis_part_with,
};
use super::{
    GraspsInput, HeldRounds, HeldTarget, Limits, SynthOptions, Target, ValidateOptions,
    assemble_validation, synthesize_until_held, validate_at_object_scales, validate_grasp_range,
};

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    /// Synthesize grasps (the `holdfast synthesize` document).
    Synthesize,
    /// Validate the given grasps (the `holdfast validate` document).
    Validate,
    /// Synthesize, then validate the grasps that passed the filter.
    SynthesizeAndValidate,
}

impl JobKind {
    /// The kind's name as stored and shown.
    pub fn name(self) -> &'static str {
        match self {
            JobKind::Synthesize => "synthesize",
            JobKind::Validate => "validate",
            JobKind::SynthesizeAndValidate => "synthesize_and_validate",
        }
    }
}

/// `POST /v1/jobs` body: the kind, the hand and object (ids or built-in names) and the CLI's
/// parameters. `synth_params` / `protocol_params` set any other library parameter (every field
/// optional; the flat fields override them).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "kind": "synthesize_and_validate", "hand": "three_finger", "object": "sphere",
    "count": 8, "seed": 0
}))]
pub struct JobRequest {
    /// What to run.
    pub kind: JobKind,
    /// Hand id (from `POST /v1/hands`) or built-in name (e.g. `three_finger`).
    pub hand: String,
    /// Object id (from `POST /v1/objects`) or built-in name (e.g. `sphere`).
    pub object: String,
    /// Grasps to synthesize (default 64).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
    /// Random seed (default 0): same seed, same grasps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Contacts per grasp (default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<usize>,
    /// Sampler steps per chain (default: the sampler's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
    /// Only these links may carry contacts (at most as many as a hand has links).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "at_most_max_links"
    )]
    pub contact_links: Option<Vec<String>>,
    /// Validation protocol: a name (`six_axis_gravity`, the default, `drop`, or an anchor's:
    /// `dexgraspbench`, `dexgraspnet`, `liu2021_drop`), optionally with a version suffix `/vN`
    /// (without one: the current version; every earlier version reproduces its results).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol: Option<String>,
    /// Coulomb friction of hand and object (default 0.6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    /// Object mass (kg, default 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<f64>,
    /// Grasp records to validate (kind `validate` with `grasps_format` `holdfast`, the
    /// default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Object>>)]
    pub grasps: Option<Vec<Value>>,
    /// Format of the grasps to validate: `holdfast` (the default: records in `grasps`),
    /// `dexgraspnet` or `bodex` (`.npy` files in `grasp_files`; see `holdfast convert`).
    /// Joints are matched by name (BODex's vectors: in the hand file's order); each grasp
    /// is validated on the object at its dataset scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<String>, example = "dexgraspnet")]
    pub grasps_format: Option<GraspFormat>,
    /// The dataset's `.npy` files, each as base64 (standard alphabet, padded): one
    /// DexGraspNet file of records, or BODex's per-grasp files (or a batched one), in
    /// order. At most `max_grasps_per_job` files.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "at_most_max_grasp_files"
    )]
    pub grasp_files: Option<Vec<String>>,
    /// Any synthesis parameter (`SynthParams` as JSON).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub synth_params: Option<SynthParams>,
    /// What `count` counts (kind `synthesize_and_validate`): `grasps` (default) or `held`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<Target>,
    /// With `target: "held"`: most grasps synthesized over all rounds (default 10 × count;
    /// at most `max_grasps_per_job`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_attempts: Option<usize>,
    /// Any validation protocol parameter (`ProtocolParams` fields as JSON); the fields not
    /// given take the defaults of `protocol`'s version.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "scalar_parameters"
    )]
    #[schema(value_type = Option<Object>)]
    pub protocol_params: Option<serde_json::Map<String, Value>>,
    /// Longest time one run may take (s, default and at most the server's
    /// `max_job_seconds`): a run still going then is stopped and the job fails
    /// (`deadline_exceeded`) with the progress it made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_s: Option<f64>,
}

/// Most entries of `grasp_files` a request may hold before it is refused as it is read
/// (each holds at least one grasp; the plan then checks `max_grasps_per_job`).
const MAX_GRASP_FILES: usize = 1 << 16;

/// `grasp_files`, refused past [`MAX_GRASP_FILES`] entries while it is read.
fn at_most_max_grasp_files<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<Vec<String>>, D::Error> {
    struct Files;
    impl<'de> serde::de::Visitor<'de> for Files {
        type Value = Vec<String>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "a list of at most {MAX_GRASP_FILES} base64 strings")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(
            self,
            mut seq: A,
        ) -> std::result::Result<Vec<String>, A::Error> {
            let mut files = Vec::new();
            while let Some(file) = seq.next_element::<String>()? {
                if files.len() == MAX_GRASP_FILES {
                    return Err(serde::de::Error::custom(format!(
                        "more than {MAX_GRASP_FILES} grasp files"
                    )));
                }
                files.push(file);
            }
            Ok(files)
        }
    }
    struct Optional(Vec<String>);
    impl<'de> Deserialize<'de> for Optional {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
            d.deserialize_seq(Files).map(Optional)
        }
    }
    Ok(Option::<Optional>::deserialize(deserializer)?.map(|f| f.0))
}

/// A list of link names, refused as soon as it holds more than [`crate::hand::MAX_LINKS`]
/// (no hand has more links), so that millions of names are not held only to be refused.
fn at_most_max_links<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<Vec<String>>, D::Error> {
    Ok(Option::<LinkNames>::deserialize(deserializer)?.map(|n| n.0))
}

/// The list [`at_most_max_links`] reads.
struct LinkNames(Vec<String>);

impl<'de> Deserialize<'de> for LinkNames {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_seq(LinkNamesVisitor).map(LinkNames)
    }
}

/// Most entries of `protocol_params` (the protocols have about sixty parameters).
const MAX_PROTOCOL_PARAMETERS: usize = 256;

/// `protocol_params`: an object of at most [`MAX_PROTOCOL_PARAMETERS`] numbers, booleans,
/// strings or nulls (every protocol parameter is one), refused at the first list or object
/// inside it, so that a body of millions of nested values is not built to be refused.
fn scalar_parameters<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<serde_json::Map<String, Value>>, D::Error> {
    Ok(Option::<Parameters>::deserialize(deserializer)?.map(|p| p.0))
}

/// The map [`scalar_parameters`] reads.
struct Parameters(serde_json::Map<String, Value>);

impl<'de> Deserialize<'de> for Parameters {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_map(ParametersVisitor).map(Parameters)
    }
}

struct ParametersVisitor;

impl<'de> serde::de::Visitor<'de> for ParametersVisitor {
    type Value = serde_json::Map<String, Value>;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "an object of protocol parameters")
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<Self::Value, A::Error> {
        let mut parameters = serde_json::Map::new();
        while let Some(name) = map.next_key::<String>()? {
            if parameters.len() == MAX_PROTOCOL_PARAMETERS {
                return Err(serde::de::Error::custom(format!(
                    "more than {MAX_PROTOCOL_PARAMETERS} protocol parameters"
                )));
            }
            let value = map.next_value::<Scalar>()?.0;
            parameters.insert(name, value);
        }
        Ok(parameters)
    }
}

/// A JSON number, boolean, string or null.
struct Scalar(Value);

impl<'de> Deserialize<'de> for Scalar {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct ScalarVisitor;
        impl<'de> serde::de::Visitor<'de> for ScalarVisitor {
            type Value = Value;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(
                    f,
                    "a number, boolean, string or null (a protocol parameter)"
                )
            }
            fn visit_bool<E>(self, v: bool) -> std::result::Result<Value, E> {
                Ok(Value::Bool(v))
            }
            fn visit_i64<E>(self, v: i64) -> std::result::Result<Value, E> {
                Ok(Value::from(v))
            }
            fn visit_u64<E>(self, v: u64) -> std::result::Result<Value, E> {
                Ok(Value::from(v))
            }
            fn visit_f64<E>(self, v: f64) -> std::result::Result<Value, E> {
                Ok(Value::from(v))
            }
            fn visit_str<E>(self, v: &str) -> std::result::Result<Value, E> {
                Ok(Value::from(v))
            }
            fn visit_unit<E>(self) -> std::result::Result<Value, E> {
                Ok(Value::Null)
            }
        }
        d.deserialize_any(ScalarVisitor).map(Scalar)
    }
}

/// At most [`crate::hand::MAX_LINKS`] strings.
struct LinkNamesVisitor;

impl<'de> serde::de::Visitor<'de> for LinkNamesVisitor {
    type Value = Vec<String>;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a list of at most {} link names", crate::hand::MAX_LINKS)
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Vec<String>, A::Error> {
        let mut names = Vec::new();
        while let Some(name) = seq.next_element::<String>()? {
            if names.len() == crate::hand::MAX_LINKS {
                return Err(serde::de::Error::custom(format!(
                    "more than {} link names (max_links)",
                    crate::hand::MAX_LINKS
                )));
            }
            names.push(name);
        }
        Ok(names)
    }
}

/// Why a job request was refused.
#[derive(Debug)]
pub enum Rejection {
    /// The request is inconsistent or names something unknown.
    Invalid(HoldfastError),
    /// It asks for more work than the limit `name` (value `value`) allows.
    Limit {
        /// Limit name.
        name: &'static str,
        /// Its configured value.
        value: u64,
        /// What was asked.
        detail: String,
    },
}

/// A refusal as a library error (a stored request planned again, a fuzz input): a limit's
/// refusal is an invalid argument that says which limit.
impl From<Rejection> for HoldfastError {
    fn from(r: Rejection) -> Self {
        match r {
            Rejection::Invalid(e) => e,
            Rejection::Limit { detail, .. } => {
                HoldfastError::new(ErrorKind::InvalidArgument, detail)
            }
        }
    }
}

impl From<HoldfastError> for Rejection {
    fn from(e: HoldfastError) -> Self {
        Rejection::Invalid(e)
    }
}

/// A request turned into library parameters.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Synthesis parameters (synthesis kinds).
    pub synth: Option<SynthParams>,
    /// Validation parameters (validation kinds).
    pub protocol: Option<ProtocolParams>,
    /// Grasps to validate (kind `validate`, format `holdfast`).
    pub grasps: Vec<GraspRecord>,
    /// Format of the grasps to validate.
    pub grasps_format: GraspFormat,
    /// The dataset files to validate, decoded (kind `validate`, other formats).
    pub grasp_files: Vec<Vec<u8>>,
    /// Progress units known up front (chains, grasps to validate, or grasps to hold).
    pub total: u64,
    /// Rounds until this many grasps held (`target: "held"`).
    pub held: Option<HeldTarget>,
}

/// How errors name the `index`th of a request's `grasp_files`.
fn grasp_file_name(index: usize) -> String {
    format!("grasp_files[{index}]")
}

impl Plan {
    /// The grasps to validate, read for `hand` (dataset files are converted by joint name);
    /// errors name the file.
    pub fn grasps_for(&self, hand: &HandModel) -> Result<Converted> {
        if self.grasps_format == GraspFormat::Holdfast {
            return Ok(Converted {
                grasps: self.grasps.clone(),
                warnings: Vec::new(),
            });
        }
        formats::read_files(
            hand,
            self.grasps_format,
            self.grasp_files
                .iter()
                .enumerate()
                .map(|(index, bytes)| (grasp_file_name(index), &bytes[..])),
        )
    }
}

fn invalid(message: impl Into<String>) -> Rejection {
    Rejection::Invalid(HoldfastError::new(ErrorKind::InvalidArgument, message))
}

impl JobRequest {
    /// The library parameters of this request, checked against `limits`: grasp count and
    /// grasps list (`max_grasps_per_job`), sampler steps (`max_sampler_steps`), contacts,
    /// protocol values; fields that do not belong to the kind are refused.
    pub fn plan(&self, limits: &Limits) -> std::result::Result<Plan, Rejection> {
        let synthesizes = self.kind != JobKind::Validate;
        let validates = self.kind != JobKind::Synthesize;
        let synth_fields = [
            ("count", self.count.is_some()),
            ("seed", self.seed.is_some()),
            ("contacts", self.contacts.is_some()),
            ("steps", self.steps.is_some()),
            ("contact_links", self.contact_links.is_some()),
            ("synth_params", self.synth_params.is_some()),
        ];
        let validate_fields = [
            ("protocol", self.protocol.is_some()),
            ("mu", self.mu.is_some()),
            ("mass", self.mass.is_some()),
            ("protocol_params", self.protocol_params.is_some()),
        ];
        fn stray(fields: &[(&'static str, bool)]) -> Option<&'static str> {
            fields.iter().find(|(_, set)| *set).map(|f| f.0)
        }
        if !synthesizes && let Some(field) = stray(&synth_fields) {
            return Err(invalid(format!(
                "'{field}' is a synthesis parameter; a validate job takes grasps"
            )));
        }
        if !validates && let Some(field) = stray(&validate_fields) {
            return Err(invalid(format!(
                "'{field}' is a validation parameter; use kind synthesize_and_validate"
            )));
        }
        let grasps_format = self.grasps_format.unwrap_or(GraspFormat::Holdfast);
        let (needed, stray_field) = match grasps_format {
            GraspFormat::Holdfast => (("grasps", self.grasps.is_some()), "grasp_files"),
            _ => (("grasp_files", self.grasp_files.is_some()), "grasps"),
        };
        if self.kind != JobKind::Validate {
            if let Some(field) = stray(&[
                ("grasps", self.grasps.is_some()),
                ("grasps_format", self.grasps_format.is_some()),
                ("grasp_files", self.grasp_files.is_some()),
            ]) {
                return Err(invalid(format!("'{field}' is only for validate jobs")));
            }
        } else if !needed.1 {
            return Err(invalid(match grasps_format {
                GraspFormat::Holdfast => {
                    "a validate job needs 'grasps': a list of grasp records (or 'grasp_files' \
                     with a 'grasps_format' of dexgraspnet or bodex)"
                        .to_owned()
                }
                format => format!(
                    "a validate job of grasps_format {} needs 'grasp_files': its .npy files \
                     as base64",
                    format.name()
                ),
            }));
        } else if self.grasps.is_some() && self.grasp_files.is_some() {
            return Err(invalid(format!(
                "'{stray_field}' is not for grasps_format {}; send '{}' only",
                grasps_format.name(),
                needed.0
            )));
        }
        let max_grasps = limits.max_grasps_per_job;
        let synth = synthesizes
            .then(|| {
                SynthOptions {
                    count: self.count,
                    seed: self.seed,
                    contacts: self.contacts,
                    steps: self.steps,
                    contact_links: self.contact_links.clone(),
                }
                .apply(self.synth_params.clone().unwrap_or_default())
            })
            .map(|p| check_synth(&p, limits).map(|()| p))
            .transpose()?;
        let protocol = validates
            .then(|| {
                ValidateOptions {
                    protocol: self.protocol.clone(),
                    mu: self.mu,
                    mass: self.mass,
                }
                .apply(self.protocol_params.as_ref())
            })
            .transpose()?;
        let grasps = match &self.grasps {
            Some(list) if list.len() > max_grasps => {
                return Err(Rejection::Limit {
                    name: "max_grasps_per_job",
                    value: max_grasps as u64,
                    detail: format!(
                        "{} grasps to validate exceed the limit of {max_grasps} per job",
                        list.len()
                    ),
                });
            }
            Some(list) if list.is_empty() => return Err(invalid("'grasps' is empty")),
            Some(list) => parse_grasps(&serde_json::json!({ "grasps": list }).to_string())?,
            None => Vec::new(),
        };
        let (grasp_files, file_grasps) = self.decoded_grasp_files(grasps_format, max_grasps)?;
        let held = self.held_target(synth.as_ref(), limits)?;
        self.time_limit(limits)?;
        let total = match (&held, &synth) {
            (Some(target), _) => target.count,
            (None, Some(p)) => p.count,
            (None, None) => grasps.len() + file_grasps,
        } as u64;
        Ok(Plan {
            synth,
            protocol,
            grasps,
            grasps_format,
            grasp_files,
            total,
            held,
        })
    }

    /// `grasp_files` decoded, and how many grasps they hold, at most `max_grasps` in all;
    /// errors name the file by its index.
    fn decoded_grasp_files(
        &self,
        format: GraspFormat,
        max_grasps: usize,
    ) -> std::result::Result<(Vec<Vec<u8>>, usize), Rejection> {
        use base64::Engine as _;
        let Some(files) = &self.grasp_files else {
            return Ok((Vec::new(), 0));
        };
        if files.is_empty() {
            return Err(invalid("'grasp_files' is empty"));
        }
        let mut decoded = Vec::with_capacity(files.len().min(max_grasps));
        let mut count = 0usize;
        for (index, text) in files.iter().enumerate() {
            let name = grasp_file_name(index);
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(text)
                .map_err(|e| invalid(format!("{name} is not base64: {e}")))?;
            count += formats::count_grasps(format, &bytes).map_err(|e| e.in_file(&name))?;
            if count > max_grasps {
                return Err(Rejection::Limit {
                    name: "max_grasps_per_job",
                    value: max_grasps as u64,
                    detail: format!(
                        "the grasp files hold more than {max_grasps} grasps to validate (the \
                         limit per job) by {name}"
                    ),
                });
            }
            decoded.push(bytes);
        }
        Ok((decoded, count))
    }

    /// How long one run may take: `deadline_s`, else the server's `max_job_seconds`; a
    /// deadline that is not a positive number of seconds within that cap is refused.
    pub fn time_limit(
        &self,
        limits: &Limits,
    ) -> std::result::Result<std::time::Duration, Rejection> {
        let cap = limits.max_job_seconds as f64;
        match self.deadline_s {
            None => Ok(std::time::Duration::from_secs(
                limits.max_job_seconds as u64,
            )),
            Some(d) if !(d.is_finite() && d > 0.0) => Err(invalid(format!(
                "deadline_s must be a positive number of seconds, not {d}"
            ))),
            Some(d) if d > cap => Err(Rejection::Limit {
                name: "max_job_seconds",
                value: limits.max_job_seconds as u64,
                detail: format!("deadline_s {d} exceeds the limit of {cap} s per job run"),
            }),
            Some(d) => Ok(std::time::Duration::from_secs_f64(d)),
        }
    }

    /// The held target of a `target: "held"` request, its attempts bounded by
    /// `max_grasps_per_job`; `None` for `target: "grasps"` (or none).
    fn held_target(
        &self,
        synth: Option<&SynthParams>,
        limits: &Limits,
    ) -> std::result::Result<Option<HeldTarget>, Rejection> {
        let held = self.target == Some(Target::Held);
        if (self.target.is_some() || self.max_attempts.is_some())
            && self.kind != JobKind::SynthesizeAndValidate
        {
            return Err(invalid(
                "'target' and 'max_attempts' are for kind synthesize_and_validate",
            ));
        }
        if self.max_attempts.is_some() && !held {
            return Err(invalid("'max_attempts' needs target \"held\""));
        }
        let (Some(synth), true) = (synth, held) else {
            return Ok(None);
        };
        let limit = limits.max_grasps_per_job;
        let target = HeldTarget::new(synth.count, self.max_attempts, limit);
        let max_attempts = target.max_attempts;
        if max_attempts < synth.count {
            return Err(invalid(format!(
                "max_attempts {max_attempts} is below count {}: fewer attempts cannot hold that many",
                synth.count
            )));
        }
        if max_attempts > limit {
            return Err(Rejection::Limit {
                name: "max_grasps_per_job",
                value: limit as u64,
                detail: format!(
                    "max_attempts {max_attempts} exceeds the limit of {limit} grasps per job"
                ),
            });
        }
        Ok(Some(target))
    }
}

fn check_synth(p: &SynthParams, limits: &Limits) -> std::result::Result<(), Rejection> {
    if p.count == 0 {
        return Err(invalid("count must be at least 1"));
    }
    if p.count > limits.max_grasps_per_job {
        return Err(Rejection::Limit {
            name: "max_grasps_per_job",
            value: limits.max_grasps_per_job as u64,
            detail: format!(
                "count {} exceeds the limit of {} grasps per job",
                p.count, limits.max_grasps_per_job
            ),
        });
    }
    // Every descent the request sizes: annealing, the estimate refinement and the margin
    // refinement, each per chain and run.
    let descents = [
        ("steps", p.sampler.steps),
        ("sampler.refine_steps", p.sampler.refine_steps),
        (
            "sampler.margin_refinement.steps",
            p.sampler.margin_refinement.steps,
        ),
    ];
    for (name, steps) in descents {
        if steps > limits.max_sampler_steps {
            return Err(Rejection::Limit {
                name: "max_sampler_steps",
                value: limits.max_sampler_steps as u64,
                detail: format!(
                    "{name} {steps} exceed the limit of {} sampler steps per chain",
                    limits.max_sampler_steps
                ),
            });
        }
    }
    if p.contacts == 0 {
        return Err(invalid("contacts must be at least 1"));
    }
    p.validate()?;
    Ok(())
}

/// Grasps one run synthesized, validated and saw hold: what the metrics count of it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunCounts {
    /// Grasps synthesized.
    pub synthesized: usize,
    /// Grasps validated.
    pub validated: usize,
    /// Validated grasps that held.
    pub held: usize,
}

impl RunCounts {
    /// What the result document `doc` of a `kind` job counts.
    pub fn of(kind: JobKind, doc: &Value) -> RunCounts {
        let length = |v: &Value| v.as_array().map_or(0, Vec::len);
        let held = |v: &Value| {
            v.as_array()
                .map_or(0, |a| a.iter().filter(|e| e["success"] == true).count())
        };
        let number = |key: &str| doc[key].as_u64().unwrap_or(0) as usize;
        match kind {
            JobKind::Synthesize => RunCounts {
                synthesized: length(&doc["grasps"]),
                ..RunCounts::default()
            },
            JobKind::Validate => RunCounts {
                synthesized: 0,
                validated: length(&doc["results"]),
                held: held(&doc["results"]),
            },
            JobKind::SynthesizeAndValidate if doc.get("target").is_some() => RunCounts {
                synthesized: number("attempts"),
                validated: number("validated"),
                held: number("succeeded"),
            },
            JobKind::SynthesizeAndValidate => RunCounts {
                synthesized: length(&doc["synthesis"]["grasps"]),
                validated: length(&doc["contact_sets"]),
                held: held(&doc["contact_sets"]),
            },
        }
    }
}

/// Progress of a job's run: `(phase, done, total)` in the job's progress units.
pub type JobProgress<'a> = &'a (dyn Fn(&'static str, u64, u64) + Sync);

/// How a job's work splits into parts.
enum Split<'a> {
    /// Chains of synthesis (validated after, with a protocol).
    Chains(&'a SynthParams, Option<&'a ProtocolParams>),
    /// A validate job's grasps: the protocol and how many.
    Grasps(&'a ProtocolParams, usize),
    /// One part: the whole job (`target: "held"`, whose rounds depend on the ones before).
    Whole,
}

/// One part of a validate job: the results of its grasps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ValidationPart {
    /// Index of the part's first grasp in the job's.
    pub first_grasp: usize,
    /// One result per grasp of the part, in order.
    pub results: Vec<crate::sim::GraspResult>,
}

/// One part of a round of a `target: "held"` job, as its chunk's spec says: the round's
/// seed and chain count ([`HeldRounds::next_round`]) and which part of its chains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoundPart {
    /// The round's seed.
    pub seed: u64,
    /// Chains the round synthesizes.
    pub count: usize,
    /// The part of them ([`CHAINS_PER_PART`] chains each).
    pub part: usize,
}

/// A stored job request with its plan: run whole on one process ([`Job::run`]), or in parts
/// that workers claim ([`Job::run_part`]) and that are assembled in order when the last ends
/// ([`Job::assemble`]), into the same bytes.
#[derive(Debug, Clone)]
pub struct Job {
    /// The request as submitted.
    pub request: JobRequest,
    /// Its library parameters.
    pub plan: Plan,
}

impl Job {
    /// The stored request `text` planned against `limits` (checked again: they may have
    /// changed since submission).
    pub fn parse(text: &str, limits: &Limits) -> Result<Job> {
        let request: JobRequest = serde_json::from_str(text).map_err(|e| {
            HoldfastError::new(ErrorKind::Io, format!("stored request does not parse: {e}"))
        })?;
        let plan = request.plan(limits).map_err(HoldfastError::from)?;
        Ok(Job { request, plan })
    }

    /// How the job splits into parts.
    fn split(&self) -> Split<'_> {
        match (self.request.kind, &self.plan.synth, &self.plan.held) {
            (JobKind::Synthesize, Some(synth), _) => Split::Chains(synth, None),
            (JobKind::SynthesizeAndValidate, Some(synth), None) => {
                Split::Chains(synth, self.plan.protocol.as_ref())
            }
            (JobKind::Validate, _, _) => match &self.plan.protocol {
                Some(protocol) => Split::Grasps(protocol, self.plan.total as usize),
                None => Split::Whole,
            },
            _ => Split::Whole,
        }
    }

    /// The rounds of a `target: "held"` job, none done (`None` for other jobs).
    pub fn held_rounds(&self) -> Option<HeldRounds> {
        match (&self.plan.held, &self.plan.synth, &self.plan.protocol) {
            (Some(target), Some(synth), Some(protocol)) => {
                Some(HeldRounds::new(synth, protocol, *target))
            }
            _ => None,
        }
    }

    /// The specs of the chunks of the round `params` of a `target: "held"` job.
    pub fn round_specs(params: &SynthParams) -> Vec<Option<String>> {
        (0..part_count(params.count, CHAINS_PER_PART))
            .map(|part| {
                let spec = RoundPart {
                    seed: params.seed,
                    count: params.count,
                    part,
                };
                Some(serde_json::to_string(&spec).expect("specs serialise"))
            })
            .collect()
    }

    /// Runs the part of a `target: "held"` job's round that `spec` ([`RoundPart`]'s JSON)
    /// names: its chains synthesized and those that pass the filter validated, as
    /// [`SynthesisPart`](super::parts::SynthesisPart) JSON.
    pub fn run_round_part(
        &self,
        catalog: &Catalog,
        spec: &str,
        progress: JobProgress<'_>,
        cancel: &AtomicBool,
    ) -> Result<String> {
        let bad = |m: String| HoldfastError::new(ErrorKind::Parse, format!("chunk spec: {m}"));
        let spec: RoundPart = serde_json::from_str(spec).map_err(|e| bad(e.to_string()))?;
        let Some(rounds) = self.held_rounds() else {
            return Err(bad("the job has no rounds".into()));
        };
        let chains = part_range(spec.count, CHAINS_PER_PART, spec.part);
        if chains.is_empty() || spec.count > self.plan.held.map_or(0, |t| t.max_attempts) {
            return Err(bad(format!(
                "no part {} of {} chains",
                spec.part, spec.count
            )));
        }
        let params = SynthParams {
            count: spec.count,
            seed: spec.seed,
            ..self.plan.synth.clone().unwrap_or_default()
        };
        let hand = catalog.hand(&self.request.hand)?;
        let object = catalog.object(&self.request.object)?;
        let part = synthesis_part(
            &hand,
            &object,
            &params,
            Some(rounds.protocol()),
            chains,
            &|phase, done, total| progress(phase, done as u64, total as u64),
            cancel,
        )?;
        Ok(serde_json::to_string(&part).expect("parts serialise"))
    }

    /// A `target: "held"` job's result document from its rounds, naming the hand and
    /// object as the request does.
    pub fn held_document(&self, rounds: HeldRounds) -> (String, RunCounts) {
        let mut doc = rounds.document();
        doc["hand"] = Value::from(self.request.hand.as_str());
        doc["object"] = Value::from(self.request.object.as_str());
        let counts = RunCounts::of(self.request.kind, &doc);
        (
            serde_json::to_string(&doc).expect("documents serialise"),
            counts,
        )
    }

    /// Whether a part's progress in `phase` is the job's progress: a part of chains counts
    /// its chains (its validation comes after them), a part of grasps its grasps, a job of
    /// one part every phase in the job's own units.
    pub fn counts_progress_of(&self, phase: &str) -> bool {
        match self.split() {
            Split::Chains(..) => phase == "synthesize",
            Split::Grasps(..) => phase == "validate",
            Split::Whole => true,
        }
    }

    /// How many parts the job has: [`CHAINS_PER_PART`] chains each for the synthesizing
    /// kinds counting grasps, [`GRASPS_PER_PART`] grasps each for `validate`, else 1.
    pub fn part_count(&self) -> usize {
        match self.split() {
            Split::Chains(synth, _) => part_count(synth.count, CHAINS_PER_PART),
            Split::Grasps(_, grasps) => part_count(grasps, GRASPS_PER_PART),
            Split::Whole => 1,
        }
    }

    /// Whether the job's parts are ranges of its chains.
    pub fn splits_into_chains(&self) -> bool {
        matches!(self.split(), Split::Chains(..))
    }

    /// The setup the job's chain parts share, on `hand` and `object` (the request's, loaded),
    /// for [`Job::run_chain_part`]; `None` for a job whose parts are not chains.
    pub fn chain_setup<'a>(
        &self,
        hand: &'a HandModel,
        object: &'a ObjectModel,
    ) -> Result<Option<ChainSetup<'a>>> {
        match self.split() {
            Split::Chains(synth, protocol) => Ok(Some(ChainSetup::new(
                hand,
                object,
                &part_params(synth, protocol),
            )?)),
            _ => Ok(None),
        }
    }

    /// Part `index` of a job of chain parts with its [`Job::chain_setup`], as
    /// [`Job::run_part`] runs it.
    pub fn run_chain_part(
        &self,
        setup: &ChainSetup<'_>,
        index: usize,
        progress: JobProgress<'_>,
        cancel: &AtomicBool,
    ) -> Result<String> {
        let Split::Chains(synth, protocol) = self.split() else {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                "the job's parts are not chains",
            ));
        };
        let chains = part_range(synth.count, CHAINS_PER_PART, index);
        if chains.is_empty() {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("the job has no part {index}"),
            ));
        }
        let part = synthesis_part_with(
            setup,
            protocol,
            chains,
            &|phase, done, total| progress(phase, done as u64, total as u64),
            cancel,
        )?;
        Ok(serde_json::to_string(&part).expect("parts serialise"))
    }

    /// Runs part `index` and returns it as stored: a [`super::parts::SynthesisPart`]'s or a
    /// [`ValidationPart`]'s JSON, or the whole result document of a job of one part.
    /// Progress as [`Job::counts_progress_of`] says.
    pub fn run_part(
        &self,
        catalog: &Catalog,
        index: usize,
        progress: JobProgress<'_>,
        cancel: &AtomicBool,
    ) -> Result<String> {
        let no_part = || {
            HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("the job has no part {index}"),
            )
        };
        match self.split() {
            Split::Whole => Ok(self.run(catalog, progress, cancel)?.0),
            Split::Chains(..) => {
                let hand = catalog.hand(&self.request.hand)?;
                let object = catalog.object(&self.request.object)?;
                let setup = self.chain_setup(&hand, &object)?.ok_or_else(no_part)?;
                self.run_chain_part(&setup, index, progress, cancel)
            }
            Split::Grasps(protocol, count) => {
                let grasps = part_range(count, GRASPS_PER_PART, index);
                if grasps.is_empty() {
                    return Err(no_part());
                }
                let hand = catalog.hand(&self.request.hand)?;
                let converted = self.plan.grasps_for(&hand)?;
                let object_at = |scale: f64| catalog.object_at_scale(&self.request.object, scale);
                let results = validate_grasp_range(
                    &hand,
                    &object_at,
                    &self.grasps_input(&converted),
                    grasps.clone(),
                    protocol,
                    &|done, total| progress("validate", done as u64, total as u64),
                    cancel,
                )?;
                let part = ValidationPart {
                    first_grasp: grasps.start,
                    results,
                };
                Ok(serde_json::to_string(&part).expect("parts serialise"))
            }
        }
    }

    /// The grasps a validate job validates, as converted.
    fn grasps_input<'a>(&self, converted: &'a Converted) -> GraspsInput<'a> {
        GraspsInput {
            grasps: &converted.grasps,
            format: self.plan.grasps_format,
            warnings: &converted.warnings,
        }
    }

    /// The result document of the job from its stored parts, in order, and what it counted
    /// (`catalog`: a validate job's grasps are read for its hand again).
    pub fn assemble(&self, catalog: &Catalog, parts: &[String]) -> Result<(String, RunCounts)> {
        fn read<T: serde::de::DeserializeOwned>(parts: &[String]) -> Result<Vec<T>> {
            parts
                .iter()
                .enumerate()
                .map(|(index, text)| {
                    serde_json::from_str::<T>(text).map_err(|e| {
                        HoldfastError::new(ErrorKind::Parse, format!("stored part {index}: {e}"))
                    })
                })
                .collect()
        }
        let doc = match self.split() {
            Split::Whole => {
                let [doc] = parts else {
                    return Err(HoldfastError::new(
                        ErrorKind::Parse,
                        format!("a job of one part has {} stored", parts.len()),
                    ));
                };
                let value: Value = serde_json::from_str(doc).map_err(|e| {
                    HoldfastError::new(ErrorKind::Parse, format!("a stored result: {e}"))
                })?;
                return Ok((doc.clone(), RunCounts::of(self.request.kind, &value)));
            }
            Split::Chains(synth, protocol) => assemble_synthesis(
                &self.request.hand,
                &self.request.object,
                synth,
                protocol,
                read(parts)?,
            )?,
            Split::Grasps(protocol, _) => {
                let hand = catalog.hand(&self.request.hand)?;
                let converted = self.plan.grasps_for(&hand)?;
                let mut results = Vec::with_capacity(converted.grasps.len());
                for part in read::<ValidationPart>(parts)? {
                    if part.first_grasp != results.len() {
                        return Err(HoldfastError::new(
                            ErrorKind::Parse,
                            format!(
                                "a part starting at grasp {} does not follow grasp {}",
                                part.first_grasp,
                                results.len()
                            ),
                        ));
                    }
                    results.extend(part.results);
                }
                assemble_validation(&self.grasps_input(&converted), protocol, results)?.document
            }
        };
        let counts = RunCounts::of(self.request.kind, &doc);
        Ok((
            serde_json::to_string(&doc).expect("documents serialise"),
            counts,
        ))
    }

    /// Runs the whole job here: its result document and what it counted. A synthesizing
    /// job's progress counts chains, then (validating) the validated grasps after them.
    pub fn run(
        &self,
        catalog: &Catalog,
        progress: JobProgress<'_>,
        cancel: &AtomicBool,
    ) -> Result<(String, RunCounts)> {
        let (request, plan) = (&self.request, &self.plan);
        let hand = catalog.hand(&request.hand)?;
        if let Split::Chains(synth, protocol) = self.split() {
            let object = catalog.object(&request.object)?;
            let chains = synth.count as u64;
            let part = synthesis_part(
                &hand,
                &object,
                synth,
                protocol,
                0..synth.count,
                // One scale for both phases: chains, then the validated grasps.
                &|phase, done, total| match phase {
                    "synthesize" => progress(phase, done as u64, chains),
                    _ => progress(phase, chains + done as u64, chains + total as u64),
                },
                cancel,
            )?;
            let doc =
                assemble_synthesis(&request.hand, &request.object, synth, protocol, vec![part])?;
            let counts = RunCounts::of(request.kind, &doc);
            return Ok((
                serde_json::to_string(&doc).expect("documents serialise"),
                counts,
            ));
        }
        let doc = match (request.kind, plan.held) {
            (JobKind::Validate, _) => {
                let converted = plan.grasps_for(&hand)?;
                // A validate job loads the object at the scales its grasps name.
                let object_at = |scale: f64| catalog.object_at_scale(&request.object, scale);
                validate_at_object_scales(
                    &hand,
                    &object_at,
                    &self.grasps_input(&converted),
                    plan.protocol.as_ref().expect("validation plan"),
                    &|done, total| progress("validate", done as u64, total as u64),
                    cancel,
                )?
                .document
            }
            (_, Some(target)) => {
                let object = catalog.object(&request.object)?;
                let mut doc = synthesize_until_held(
                    &hand,
                    &object,
                    plan.synth.as_ref().expect("synthesis plan"),
                    plan.protocol.as_ref().expect("validation plan"),
                    target,
                    &|phase, done, total| progress(phase, done as u64, total as u64),
                    cancel,
                )?;
                doc["hand"] = Value::from(request.hand.as_str());
                doc["object"] = Value::from(request.object.as_str());
                doc
            }
            _ => {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidArgument,
                    "the plan has no synthesis parameters for a synthesizing job",
                ));
            }
        };
        let counts = RunCounts::of(request.kind, &doc);
        Ok((
            serde_json::to_string(&doc).expect("documents serialise"),
            counts,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn catalog(dir: &std::path::Path) -> Catalog {
        let store = Arc::new(crate::store::Store::open(dir).unwrap());
        Catalog::new(
            store,
            std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures")),
        )
    }

    fn job(request: Value) -> Job {
        Job::parse(&request.to_string(), &Limits::default()).unwrap()
    }

    /// Every kind that splits gives, run part by part (each part through its stored text)
    /// and assembled, the bytes of the job run whole: a synthesize job and a
    /// synthesize_and_validate job of 3 parts of chains, a validate job of 2 parts of grasps
    /// at two object scales (its `input` entry), and a `target: "held"` job whose rounds are
    /// run part by part from their chunks' specs.
    #[test]
    fn a_job_in_parts_gives_the_bytes_of_the_job_run_whole() {
        let dir = tempfile::tempdir().unwrap();
        let catalog = catalog(dir.path());
        let cancel = AtomicBool::new(false);
        let whole = |job: &Job| job.run(&catalog, &|_, _, _| {}, &cancel).unwrap();
        let in_parts = |job: &Job| {
            let parts: Vec<String> = (0..job.part_count())
                .map(|i| job.run_part(&catalog, i, &|_, _, _| {}, &cancel).unwrap())
                .collect();
            job.assemble(&catalog, &parts).unwrap()
        };
        let synthesis = job(
            serde_json::json!({"kind": "synthesize", "hand": "three_finger",
            "object": "sphere", "count": 20, "seed": 2, "steps": 200}),
        );
        assert_eq!(synthesis.part_count(), 3);
        let (doc, counts) = whole(&synthesis);
        assert_eq!(in_parts(&synthesis), (doc.clone(), counts));
        assert_eq!(counts.synthesized, 20);

        let both = job(serde_json::json!({"kind": "synthesize_and_validate",
            "hand": "three_finger", "object": "sphere", "count": 20, "seed": 2, "steps": 200}));
        let (both_doc, both_counts) = whole(&both);
        assert_eq!(in_parts(&both), (both_doc, both_counts));
        assert!(both_counts.validated > 0);

        let mut grasps: Vec<Value> = serde_json::from_str::<Value>(&doc).unwrap()["grasps"]
            .as_array()
            .unwrap()
            .clone();
        for grasp in grasps.iter_mut().step_by(3) {
            grasp["object_scale"] = serde_json::json!(0.9);
        }
        let validation = job(
            serde_json::json!({"kind": "validate", "hand": "three_finger",
            "object": "sphere", "grasps": grasps}),
        );
        assert_eq!(validation.part_count(), 2);
        let (validated, counts) = whole(&validation);
        assert_eq!(in_parts(&validation), (validated.clone(), counts));
        assert_eq!(counts.validated, 20);
        let document: Value = serde_json::from_str(&validated).unwrap();
        assert_eq!(
            document["input"]["object_scales"],
            serde_json::json!([0.9, 1.0])
        );

        let held = job(serde_json::json!({"kind": "synthesize_and_validate",
            "hand": "three_finger", "object": "sphere", "count": 12, "seed": 2, "steps": 200,
            "target": "held", "max_attempts": 60}));
        let mut rounds = held.held_rounds().unwrap();
        let mut specs_seen = 0;
        while let Some(params) = rounds.next_round() {
            let specs = Job::round_specs(&params);
            specs_seen += specs.len();
            let parts = specs
                .iter()
                .map(|spec| {
                    let text = held
                        .run_round_part(&catalog, spec.as_deref().unwrap(), &|_, _, _| {}, &cancel)
                        .unwrap();
                    serde_json::from_str(&text).unwrap()
                })
                .collect();
            rounds.add_round(&params, parts);
        }
        assert!(specs_seen >= 2, "the rounds were one part");
        assert_eq!(held.held_document(rounds), whole(&held));
    }
}
