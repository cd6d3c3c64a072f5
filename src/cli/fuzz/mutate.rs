//! The mutator of `holdfast fuzz`: byte-level mutations of any input and format-aware ones of
//! line-based text (OBJ, ASCII STL and PLY headers), XML (URDF, MJCF) and JSON (grasps, jobs).
//!
//! Hand-written rather than taken from a crate: `mutatis` mutates typed Rust values and
//! `arbitrary` builds values from unstructured bytes; neither knows numeric tokens in text,
//! XML elements and attributes or JSON members, which is where these parsers' bugs live, so
//! the format-aware half would have to be written here anyway, and the byte-level half is a
//! few dozen lines. Randomness comes from `rand_chacha` (already a dependency).
//!
//! Input `i` of a campaign is a pure function of (seed, target, i): its generator is ChaCha8
//! keyed by the seed and target with stream `i`. A campaign can so resume after an abort at
//! the next index, and `--seed S --start I --execs 1` reproduces one input.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How a seed input is structured, which decides the mutations that apply beyond bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Binary (binary STL and PLY): bytes and machine words.
    Binary,
    /// Line-based text (OBJ, ASCII STL, ASCII PLY).
    Lines,
    /// XML (URDF, MJCF).
    Xml,
    /// JSON (grasp files, job requests).
    Json,
}

/// One input of the seed corpus.
#[derive(Debug, Clone)]
pub struct Seed {
    /// Where it came from (a file path or a name for those written in code).
    pub name: String,
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// How it is structured.
    pub shape: Shape,
}

/// Numbers put in place of numeric tokens: limits of the float and integer types, their
/// neighbours, non-finite spellings and malformed numbers.
const TEXT_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "0.5",
    "-0.5",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "-1e309",
    "1e999",
    "5e-324",
    "1e-320",
    "3.4028235e38",
    "1e39",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "-Infinity",
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "-9223372036854775809",
    "4294967295",
    "4294967296",
    "2147483647",
    "-2147483648",
    "65535",
    "65536",
    "255",
    "256",
    "1000000",
    "1e9",
    "1e12",
    "99999999999999999999999999999999999999",
    "0x10",
    "1_000",
    "00001",
    "1.",
    "-.5",
    ".",
    "-",
    "+",
    "e5",
    "1e",
    "1e+",
    "",
];

/// Machine words written over binary inputs (counts, indices, float bit patterns).
const WORDS_32: &[u32] = &[
    0,
    1,
    2,
    3,
    0xff,
    0x100,
    0xffff,
    0x1_0000,
    1 << 20,
    1 << 24,
    1 << 28,
    1 << 30,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
    0x7fc0_0000, // f32 NaN
    0x7f80_0000, // f32 +inf
    0xff80_0000, // f32 -inf
    0x7f7f_ffff, // f32 MAX
    0x0000_0001, // f32 smallest subnormal
    0x8000_0000, // f32 -0
];

/// 64-bit words: f64 special values and integer limits.
const WORDS_64: &[u64] = &[
    0,
    u64::MAX,
    i64::MAX as u64,
    1 << 32,
    0x7ff8_0000_0000_0000, // f64 NaN
    0x7ff0_0000_0000_0000, // f64 +inf
    0xfff0_0000_0000_0000, // f64 -inf
    0x7fef_ffff_ffff_ffff, // f64 MAX
    0x0000_0000_0000_0001, // f64 smallest subnormal
];

/// Bytes that are not UTF-8: a lone continuation byte, an overlong encoding, a surrogate, a
/// truncated sequence, bytes never used.
const NOT_UTF8: &[&[u8]] = &[
    b"\x80",
    b"\xc0\xaf",
    b"\xed\xa0\x80",
    b"\xe2\x82",
    b"\xff\xfe",
    b"\xf8\x88\x80\x80\x80",
    b"\xc3\x28",
];

/// Attribute values written into XML: number lists of the wrong length, non-finite numbers,
/// paths that leave an upload or name the description itself, empty and odd strings.
const XML_VALUES: &[&str] = &[
    "",
    " ",
    "0",
    "-1",
    "1e308",
    "nan",
    "inf",
    "-inf",
    "0 0 0",
    "0 0 0 0",
    "1 2",
    "1 2 3 4 5 6 7",
    "nan nan nan",
    "1e308 1e308 1e308",
    "0 0 0 0 0 0",
    "-1 -1 -1",
    "1 0 0 0",
    "0 0 0 0 0 0 0 0 0 0",
    "true",
    "false",
    "auto",
    "radian",
    "degree",
    "hinge",
    "slide",
    "ball",
    "free",
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
    "mesh",
    "box",
    "sphere",
    "capsule",
    "cylinder",
    "ellipsoid",
    "plane",
    "hfield",
    "sdf",
    "hand.xml",
    "hand.urdf",
    "meshes/box.stl",
    "meshes/tetra.obj",
    "meshes/part.xml",
    "box.stl",
    "package://fuzz/meshes/box.stl",
    "package://fuzz/../../etc/passwd",
    "file:///etc/passwd",
    "/etc/passwd",
    "/dev/zero",
    "../../../../etc/passwd",
    "meshes",
    ".",
    "..",
    "meshes/",
    "&amp;&lt;&gt;",
    "&#0;",
    "&#xD800;",
    "&undefined;",
    "\u{0}",
    "é∂ƒ©",
];

/// Elements inserted into XML: the URDF and MJCF constructs the loaders handle specially.
const XML_SNIPPETS: &[&str] = &[
    r#"<link name="extra"/>"#,
    r#"<link name="palm"/>"#,
    r#"<joint name="j" type="revolute"><parent link="palm"/><child link="palm"/><axis xyz="0 0 0"/><limit lower="1" upper="-1" effort="-1" velocity="nan"/></joint>"#,
    r#"<joint name="loop" type="fixed"><parent link="extra"/><child link="extra"/></joint>"#,
    r#"<mimic joint="nonexistent" multiplier="1e308" offset="nan"/>"#,
    r#"<collision><geometry><mesh filename="package://fuzz/meshes/box.stl" scale="1 1 1"/></geometry></collision>"#,
    r#"<collision><geometry><mesh filename="meshes/tetra.obj" scale="0 0 0"/></geometry></collision>"#,
    r#"<collision><geometry><cylinder radius="-1" length="nan"/></geometry></collision>"#,
    r#"<collision><origin xyz="1 2" rpy="nan 0 0"/><geometry><sphere radius="0"/></geometry></collision>"#,
    r#"<visual><geometry><mesh filename="missing.dae"/></geometry></visual>"#,
    r#"<inertial><mass value="-1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"#,
    r#"<include file="hand.xml"/>"#,
    r#"<include file="meshes/part.xml"/>"#,
    r#"<include file="/dev/zero"/>"#,
    r#"<compiler meshdir="meshes" angle="radian" autolimits="true"/>"#,
    r#"<compiler assetdir="/etc" texturedir=".."/>"#,
    r#"<asset><mesh name="m" file="box.stl" scale="1 1 1"/></asset>"#,
    r#"<asset><mesh name="v" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/></asset>"#,
    r#"<asset><mesh name="e" vertex="0 0 0"/></asset>"#,
    r#"<geom type="mesh" mesh="m"/>"#,
    r#"<geom type="mesh" mesh="missing"/>"#,
    r#"<geom type="box" size="1e308 1e308 1e308"/>"#,
    r#"<geom type="ellipsoid" size="0 0 0"/>"#,
    r#"<geom type="capsule" size="-1" fromto="0 0 0 0 0 0"/>"#,
    r#"<geom type="cylinder" fromto="nan 0 0 0 0 1" size="0.01"/>"#,
    r#"<geom type="plane" size="0 0 0"/>"#,
    r#"<geom type="hfield"/>"#,
    r#"<body name="b"><joint type="slide" range="1 -1" axis="0 0 0"/><geom type="sphere" size="0.01"/></body>"#,
    r#"<body name="b2"><joint type="ball"/><joint type="free"/><geom size="0.01"/></body>"#,
    r#"<body><body><body><geom size="0.01"/></body></body></body>"#,
    r#"<frame pos="0 0 1" euler="90 0 0"><geom size="0.01"/></frame>"#,
    r#"<replicate count="100000" offset="0 0 0.01"><geom size="0.01"/></replicate>"#,
    r#"<tendon><fixed name="t" limited="true" range="1 0"><joint joint="x" coef="1e308"/></fixed></tendon>"#,
    r#"<equality><joint joint1="a" joint2="a" polycoef="0 1 0 0 0"/></equality>"#,
    r#"<actuator><position joint="x" kp="-1" forcerange="1 -1" gear="nan"/></actuator>"#,
    r#"<default class="c"><default class="c"/></default>"#,
    r#"<default class="main"><geom size="-1"/></default>"#,
    r#"<contact><exclude body1="b" body2="b"/></contact>"#,
    r#"<!-- comment --><?pi x?><![CDATA[<robot>]]>"#,
    r#"<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]>"#,
];

/// Lines inserted into line-based mesh text.
const MESH_LINES: &[&str] = &[
    "f 1 2 3",
    "f -1 -2 -3",
    "f 1/1/1 2/2/2 3/3/3",
    "f 1//1 2//2 3//3",
    "f 0 0 0",
    "f 1 1 1",
    "f 4294967295 1 2",
    "f -4294967296 1 2",
    "f 1 2 3 4 5 6 7 8 9 10",
    "f 1 2",
    "f",
    "v nan 0 0",
    "v 1e308 1e308 1e308",
    "v 1 2",
    "v 0 0 0 1 1",
    "vn 0 0 1",
    "vt 0 0",
    "o x",
    "g",
    "mtllib x.mtl",
    "usemtl m",
    "s off",
    "l 1 2",
    "p 1",
    "solid x",
    "facet normal 0 0 1",
    "outer loop",
    "vertex 0 0 0",
    "vertex nan inf -inf",
    "endloop",
    "endfacet",
    "endsolid x",
    "ply",
    "format ascii 1.0",
    "format binary_little_endian 1.0",
    "format binary_big_endian 1.0",
    "element vertex 4294967295",
    "element face 4294967295",
    "element vertex 0",
    "element face 1000000000",
    "element edge 1",
    "property float x",
    "property double z",
    "property uchar red",
    "property list uchar int vertex_indices",
    "property list uint uint vertex_indices",
    "property list int int vertex_index",
    "property list uchar float vertex_indices",
    "end_header",
    "comment x",
    "obj_info x",
    "3 0 1 2",
    "255 0 1 2",
    "4 0 1 2 3",
    "0",
];

/// Makes the inputs of one campaign from its seed corpus.
#[derive(Debug)]
pub struct Mutator {
    corpus: Vec<Seed>,
    /// Cumulative pick weights of the corpus entries.
    weights: Vec<f64>,
    /// Object keys seen in the JSON seeds, to rename members to.
    json_keys: Vec<String>,
    seed: u64,
    salt: u64,
    max_len: usize,
}

/// A JSON value that keeps what `serde_json::Value` cannot hold: duplicate keys and number
/// tokens out of any type's range.
#[derive(Debug, Clone)]
enum Json {
    Null,
    Bool(bool),
    /// A number token, written as is.
    Number(String),
    String(String),
    Array(Vec<Json>),
    Object(Vec<(String, Json)>),
}

impl Json {
    fn from_value(value: serde_json::Value) -> Json {
        use serde_json::Value;
        match value {
            Value::Null => Json::Null,
            Value::Bool(b) => Json::Bool(b),
            Value::Number(n) => Json::Number(n.to_string()),
            Value::String(s) => Json::String(s),
            Value::Array(items) => Json::Array(items.into_iter().map(Json::from_value).collect()),
            Value::Object(map) => Json::Object(
                map.into_iter()
                    .map(|(k, v)| (k, Json::from_value(v)))
                    .collect(),
            ),
        }
    }

    /// Writes the value without recursion, so that a nesting of any depth serialises.
    fn write(&self, out: &mut Vec<u8>) {
        enum Step<'a> {
            Value(&'a Json),
            Raw(&'static [u8]),
            Key(&'a str),
        }
        let mut stack = vec![Step::Value(self)];
        while let Some(step) = stack.pop() {
            match step {
                Step::Raw(bytes) => out.extend_from_slice(bytes),
                Step::Key(key) => {
                    write_json_string(key, out);
                    out.push(b':');
                }
                Step::Value(Json::Null) => out.extend_from_slice(b"null"),
                Step::Value(Json::Bool(b)) => {
                    out.extend_from_slice(if *b { b"true" } else { b"false" })
                }
                Step::Value(Json::Number(n)) => out.extend_from_slice(n.as_bytes()),
                Step::Value(Json::String(s)) => write_json_string(s, out),
                Step::Value(Json::Array(items)) => {
                    out.push(b'[');
                    stack.push(Step::Raw(b"]"));
                    for (k, item) in items.iter().enumerate().rev() {
                        stack.push(Step::Value(item));
                        if k > 0 {
                            stack.push(Step::Raw(b","));
                        }
                    }
                }
                Step::Value(Json::Object(members)) => {
                    out.push(b'{');
                    stack.push(Step::Raw(b"}"));
                    for (k, (key, value)) in members.iter().enumerate().rev() {
                        stack.push(Step::Value(value));
                        stack.push(Step::Key(key));
                        if k > 0 {
                            stack.push(Step::Raw(b","));
                        }
                    }
                }
            }
        }
    }

    /// The number of values in the tree (every node, itself included), without recursion.
    fn count(&self) -> usize {
        let mut n = 0;
        let mut stack = vec![self];
        while let Some(v) = stack.pop() {
            n += 1;
            match v {
                Json::Array(items) => stack.extend(items.iter()),
                Json::Object(members) => stack.extend(members.iter().map(|(_, v)| v)),
                _ => {}
            }
        }
        n
    }

    /// The `k`-th node in depth-first pre-order, mutably.
    fn nth_mut(&mut self, k: usize) -> Option<&mut Json> {
        let mut remaining = k;
        let mut stack = vec![self];
        while let Some(v) = stack.pop() {
            if remaining == 0 {
                return Some(v);
            }
            remaining -= 1;
            match v {
                Json::Array(items) => stack.extend(items.iter_mut().rev()),
                Json::Object(members) => stack.extend(members.iter_mut().rev().map(|(_, v)| v)),
                _ => {}
            }
        }
        None
    }

    /// The `k`-th node, cloned.
    fn nth(&self, k: usize) -> Option<Json> {
        let mut remaining = k;
        let mut stack = vec![self];
        while let Some(v) = stack.pop() {
            if remaining == 0 {
                return Some(v.clone());
            }
            remaining -= 1;
            match v {
                Json::Array(items) => stack.extend(items.iter().rev()),
                Json::Object(members) => stack.extend(members.iter().rev().map(|(_, v)| v)),
                _ => {}
            }
        }
        None
    }
}

impl Drop for Json {
    /// Frees a deep tree without recursion (the derived drop recurses per level).
    fn drop(&mut self) {
        let mut pending = Vec::new();
        match self {
            Json::Array(items) => pending.append(items),
            Json::Object(members) => pending.extend(members.drain(..).map(|(_, v)| v)),
            _ => return,
        }
        while let Some(mut v) = pending.pop() {
            match &mut v {
                Json::Array(items) => pending.append(items),
                Json::Object(members) => pending.extend(members.drain(..).map(|(_, v)| v)),
                _ => {}
            }
        }
    }
}

fn write_json_string(s: &str, out: &mut Vec<u8>) {
    let quoted = serde_json::to_string(s).expect("strings serialise");
    out.extend_from_slice(quoted.as_bytes());
}

/// One element of an XML text: byte offsets of `<`, of the end of its start tag, and of the
/// end of its end tag (or of the start tag for `<x/>`), and its name.
#[derive(Debug, Clone)]
struct Element {
    start: usize,
    tag_end: usize,
    end: usize,
    name: String,
}

/// One attribute: the byte range of `name="value"` and of the value inside the quotes.
#[derive(Debug, Clone, Copy)]
struct Attribute {
    whole: (usize, usize),
    value: (usize, usize),
}

/// The elements and attributes of `text`, found by a forgiving scan (mutated inputs are
/// rarely well-formed): start tags are matched with the nearest open element of their name.
fn xml_structure(text: &[u8]) -> (Vec<Element>, Vec<Attribute>) {
    let find = |from: usize, pattern: &[u8]| {
        text.get(from..)
            .and_then(|rest| rest.windows(pattern.len()).position(|w| w == pattern))
            .map(|p| from + p)
    };
    let mut elements: Vec<Element> = Vec::new();
    let mut attributes = Vec::new();
    let mut open: Vec<usize> = Vec::new();
    let mut i = 0;
    while let Some(lt) = find(i, b"<") {
        let rest = &text[lt..];
        let skip = |pattern: &[u8]| find(lt, pattern).map(|p| p + pattern.len());
        let next = if rest.starts_with(b"<!--") {
            skip(b"-->")
        } else if rest.starts_with(b"<?") {
            skip(b"?>")
        } else if rest.starts_with(b"<!") {
            skip(b">")
        } else if rest.starts_with(b"</") {
            let end = skip(b">");
            let name_end = end.map_or(text.len(), |e| e - 1);
            let name = String::from_utf8_lossy(&text[lt + 2..name_end.max(lt + 2)])
                .trim()
                .to_string();
            if let Some(pos) = open.iter().rposition(|&e| elements[e].name == name) {
                for &e in &open[pos + 1..] {
                    // Unclosed children end where their parent does.
                    elements[e].end = elements[e].tag_end;
                }
                elements[open[pos]].end = end.unwrap_or(text.len());
                open.truncate(pos);
            }
            end
        } else {
            start_tag(text, lt, &mut attributes).map(|(tag_end, name, self_closing)| {
                elements.push(Element {
                    start: lt,
                    tag_end,
                    end: tag_end,
                    name,
                });
                if !self_closing {
                    open.push(elements.len() - 1);
                }
                tag_end
            })
        };
        match next {
            Some(n) if n > i => i = n,
            _ => break,
        }
    }
    (elements, attributes)
}

/// The start tag at `lt`: where it ends, its name and whether it closes itself; its
/// attributes go to `out`.
fn start_tag(text: &[u8], lt: usize, out: &mut Vec<Attribute>) -> Option<(usize, String, bool)> {
    let name_end = |b: u8| b.is_ascii_whitespace() || b == b'/' || b == b'>';
    let mut k = lt + 1;
    while k < text.len() && !name_end(text[k]) {
        k += 1;
    }
    let name = String::from_utf8_lossy(&text[lt + 1..k]).into_owned();
    loop {
        while k < text.len() && text[k].is_ascii_whitespace() {
            k += 1;
        }
        match *text.get(k)? {
            b'>' => return Some((k + 1, name, false)),
            b'/' => return Some((k + 2, name, true)).filter(|_| text.get(k + 1) == Some(&b'>')),
            _ => {}
        }
        let attr_start = k;
        while k < text.len() && text[k] != b'=' && !name_end(text[k]) {
            k += 1;
        }
        if text.get(k) != Some(&b'=') {
            return None;
        }
        k += 1;
        let quote = *text.get(k)?;
        if quote != b'"' && quote != b'\'' {
            return None;
        }
        let value_start = k + 1;
        let value_end = value_start + text.get(value_start..)?.iter().position(|&b| b == quote)?;
        out.push(Attribute {
            whole: (attr_start, value_end + 1),
            value: (value_start, value_end),
        });
        k = value_end + 1;
    }
}

/// Byte ranges of the numeric tokens of `text`: an optional sign, digits with an optional
/// fraction and exponent, not inside a word.
fn numeric_tokens(text: &[u8]) -> Vec<(usize, usize)> {
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let starts = text[i].is_ascii_digit()
            || (matches!(text[i], b'-' | b'+' | b'.')
                && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        let in_word = i > 0 && (text[i - 1].is_ascii_alphanumeric() || text[i - 1] == b'_');
        if !starts || in_word {
            i += 1;
            continue;
        }
        let begin = i;
        i += 1;
        while i < text.len()
            && (text[i].is_ascii_digit()
                || text[i] == b'.'
                || ((text[i] == b'e' || text[i] == b'E')
                    && text
                        .get(i + 1)
                        .is_some_and(|b| b.is_ascii_digit() || *b == b'-' || *b == b'+'))
                || ((text[i] == b'-' || text[i] == b'+') && matches!(text[i - 1], b'e' | b'E')))
        {
            i += 1;
        }
        tokens.push((begin, i));
    }
    tokens
}

/// Line ranges of `text` (without their newline).
fn lines(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            out.push((start, i));
            start = i + 1;
        }
    }
    if start < text.len() {
        out.push((start, text.len()));
    }
    out
}

/// `data` with `range` replaced by `with`.
fn splice(data: &[u8], range: (usize, usize), with: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() - (range.1 - range.0) + with.len());
    out.extend_from_slice(&data[..range.0]);
    out.extend_from_slice(with);
    out.extend_from_slice(&data[range.1..]);
    out
}

/// `n` repeats of `unit` bytes, fewer if they would not fit in `room`; `None` if none fits.
fn fit(n: usize, unit: usize, room: usize) -> Option<usize> {
    let n = n.min(room / unit.max(1));
    (n > 0).then_some(n)
}

/// A uniform index below `n` (`n > 0`).
fn below(rng: &mut ChaCha8Rng, n: usize) -> usize {
    rng.random_range(0..n)
}

fn pick<'a, T>(rng: &mut ChaCha8Rng, items: &'a [T]) -> &'a T {
    &items[below(rng, items.len())]
}

/// A random range of `len` bytes, at most `max` long (`len > 0`).
fn range_in(rng: &mut ChaCha8Rng, len: usize, max: usize) -> (usize, usize) {
    let start = below(rng, len);
    let n = 1 + below(rng, max.min(len - start));
    (start, start + n)
}

/// How often a repeated piece is repeated: mostly a few times, sometimes very many.
fn repeats(rng: &mut ChaCha8Rng) -> usize {
    large(rng, &[1, 1, 2, 3, 8], &[64, 255, 256, 300, 1000, 10_000])
}

/// Mostly one of `small`, one time in twenty one of `huge`: a huge input costs as much as
/// hundreds of small ones, and a campaign should spend its time on both.
fn large<T: Copy>(rng: &mut ChaCha8Rng, small: &[T], huge: &[T]) -> T {
    if rng.random_bool(0.05) {
        *pick(rng, huge)
    } else {
        *pick(rng, small)
    }
}

impl Mutator {
    /// A mutator over `corpus` (not empty) for the campaign `seed` of target `salt`; no input
    /// grows past `max_len` bytes or twice its seed, whichever is more.
    pub fn new(corpus: Vec<Seed>, seed: u64, salt: u64, max_len: usize) -> Mutator {
        assert!(
            !corpus.is_empty(),
            "a campaign needs at least one seed input"
        );
        // Seeds are picked in inverse proportion to their size beyond 4 KiB: a large fixture
        // costs as much to parse as dozens of small seeds, which reach the same code with each
        // mutation nearer the structure; the large ones still come up every few hundred inputs.
        let mut total = 0.0;
        let weights = corpus
            .iter()
            .map(|s| {
                total += 1.0 / (1.0 + s.bytes.len() as f64 / 4096.0);
                total
            })
            .collect();
        let mut json_keys: Vec<String> = corpus
            .iter()
            .filter(|s| s.shape == Shape::Json)
            .filter_map(|s| serde_json::from_slice::<serde_json::Value>(&s.bytes).ok())
            .flat_map(|v| {
                let mut keys = Vec::new();
                let mut stack = vec![v];
                while let Some(v) = stack.pop() {
                    match v {
                        serde_json::Value::Object(map) => {
                            for (k, v) in map {
                                keys.push(k);
                                stack.push(v);
                            }
                        }
                        serde_json::Value::Array(items) => stack.extend(items),
                        _ => {}
                    }
                }
                keys
            })
            .collect();
        json_keys.sort();
        json_keys.dedup();
        json_keys.push("unknown_field".into());
        json_keys.push(String::new());
        Mutator {
            corpus,
            weights,
            json_keys,
            seed,
            salt,
            max_len,
        }
    }

    /// The corpus.
    pub fn corpus(&self) -> &[Seed] {
        &self.corpus
    }

    /// Input `index` of the campaign: the corpus entry it mutates and its bytes.
    pub fn input(&self, index: u64) -> (usize, Vec<u8>) {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&self.seed.to_le_bytes());
        key[8..16].copy_from_slice(&self.salt.to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(index);
        let total = *self.weights.last().expect("a corpus");
        let at = rng.random_range(0.0..total);
        let which = self
            .weights
            .partition_point(|&w| w <= at)
            .min(self.corpus.len() - 1);
        let seed = &self.corpus[which];
        let limit = self.max_len.max(2 * seed.bytes.len());
        let mut data = seed.bytes.clone();
        // Mostly one or two mutations, sometimes a stack of them.
        let stack = *pick(&mut rng, &[1, 1, 1, 1, 2, 2, 3, 4, 8, 16]);
        for _ in 0..stack {
            let room = limit.saturating_sub(data.len());
            let next = self.mutate_once(&mut rng, &data, seed.shape, room);
            if let Some(next) = next.filter(|n| n.len() <= limit) {
                data = next;
            }
        }
        (which, data)
    }

    /// One mutation of `data`: format-aware, a numeric token replaced, or bytes edited.
    /// `room`: how many bytes the input may grow by (growing mutations build nothing larger).
    fn mutate_once(
        &self,
        rng: &mut ChaCha8Rng,
        data: &[u8],
        shape: Shape,
        room: usize,
    ) -> Option<Vec<u8>> {
        // XML and JSON break at most byte edits (a parse error is all that follows), so
        // they get mostly format-aware ones, which keep them parsing and reach the loaders.
        let structured_share = match shape {
            Shape::Xml | Shape::Json => 0.75,
            Shape::Binary | Shape::Lines => 0.5,
        };
        if rng.random_bool(structured_share) {
            let structured = match shape {
                Shape::Binary => self.mutate_words(rng, data),
                Shape::Lines => self.mutate_lines(rng, data, room),
                Shape::Xml => self.mutate_xml(rng, data, room),
                Shape::Json => self.mutate_json(rng, data, room),
            };
            if structured.is_some() {
                return structured;
            }
        }
        if shape != Shape::Binary
            && rng.random_bool(0.4)
            && let Some(out) = self.replace_number(rng, data)
        {
            return Some(out);
        }
        self.mutate_bytes(rng, data, room)
    }

    /// Byte-level mutations, for any input.
    fn mutate_bytes(&self, rng: &mut ChaCha8Rng, data: &[u8], room: usize) -> Option<Vec<u8>> {
        let len = data.len();
        let mut out = data.to_vec();
        match below(rng, 10) {
            0 if len > 0 => {
                let i = below(rng, len);
                out[i] ^= 1 << below(rng, 8);
            }
            1 if len > 0 => {
                let i = below(rng, len);
                out[i] = if rng.random_bool(0.5) {
                    rng.random()
                } else {
                    *pick(rng, b"\0\xff\x7f\x80<>\"'/=&;\n\r\t -.e0123456789")
                };
            }
            2 => {
                let n = 1 + below(rng, 16);
                let at = below(rng, len + 1);
                let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                out = splice(data, (at, at), &bytes);
            }
            3 if len > 0 => {
                let range = range_in(rng, len, 1 + len / 4);
                out = splice(data, range, b"");
            }
            4 if len > 0 => {
                let range = range_in(rng, len, 256);
                let piece = &data[range.0..range.1];
                let piece = piece.repeat(fit(repeats(rng), piece.len(), room)?);
                let at = below(rng, len + 1);
                out = splice(data, (at, at), &piece);
            }
            5 => {
                let other = &pick(rng, &self.corpus).bytes;
                if other.is_empty() {
                    return None;
                }
                let at = below(rng, len + 1);
                let from = below(rng, other.len());
                if rng.random_bool(0.5) {
                    // This input's head, the other's tail.
                    out.truncate(at);
                    out.extend_from_slice(&other[from..]);
                } else {
                    let (a, b) = range_in(rng, other.len(), 4096);
                    out = splice(data, (at, at), &other[a..b]);
                }
            }
            6 if len > 0 => out.truncate(below(rng, len)),
            7 => return self.mutate_words(rng, data),
            8 => {
                let at = below(rng, len + 1);
                let bad = NOT_UTF8[below(rng, NOT_UTF8.len())];
                out = splice(data, (at, at), bad);
            }
            9 => {
                let at = below(rng, len + 1);
                const UNITS: [&[u8]; 7] = [b"A", b"9", b" ", b"\n", b"<", b"[", b"{"];
                let unit = UNITS[below(rng, UNITS.len())];
                let n = fit(
                    large(rng, &[256, 1024, 4096], &[65_536, 300_000]),
                    unit.len(),
                    room,
                )?;
                out = splice(data, (at, at), &unit.repeat(n));
            }
            _ => return None,
        }
        Some(out)
    }

    /// A machine word over the input: 1, 2, 4 or 8 bytes, little or big endian.
    fn mutate_words(&self, rng: &mut ChaCha8Rng, data: &[u8]) -> Option<Vec<u8>> {
        let width = *pick(rng, &[1usize, 2, 4, 4, 4, 8]);
        if data.len() < width {
            return None;
        }
        // Binary STL's triangle count sits at 80; elsewhere anywhere, or word-aligned.
        let at = match below(rng, 4) {
            0 if data.len() >= 84 && width == 4 => 80,
            1 => below(rng, (data.len() - width) / width + 1) * width,
            _ => below(rng, data.len() - width + 1),
        };
        let mut bytes: Vec<u8> = if width == 8 {
            pick(rng, WORDS_64).to_le_bytes().to_vec()
        } else {
            let word = *pick(rng, WORDS_32);
            let word = if rng.random_bool(0.2) {
                word.wrapping_add(rng.random_range(0..3)).wrapping_sub(1)
            } else {
                word
            };
            word.to_le_bytes()[..width].to_vec()
        };
        if rng.random_bool(0.3) {
            bytes.reverse();
        }
        let mut out = data.to_vec();
        out[at..at + width].copy_from_slice(&bytes);
        Some(out)
    }

    /// One numeric token replaced by an interesting number.
    fn replace_number(&self, rng: &mut ChaCha8Rng, data: &[u8]) -> Option<Vec<u8>> {
        let tokens = numeric_tokens(data);
        if tokens.is_empty() {
            return None;
        }
        let token = *pick(rng, &tokens);
        Some(splice(data, token, pick(rng, TEXT_NUMBERS).as_bytes()))
    }

    /// Line mutations: duplicate, delete, swap, or insert a line that means something to one
    /// of the mesh formats.
    fn mutate_lines(&self, rng: &mut ChaCha8Rng, data: &[u8], room: usize) -> Option<Vec<u8>> {
        // Binary PLY bodies follow a text header: only the header is line-based.
        let header_end = data
            .windows(10)
            .position(|w| w == b"end_header")
            .map_or(data.len(), |p| p + 10);
        let all = lines(&data[..header_end]);
        if all.is_empty() {
            return None;
        }
        let line = *pick(rng, &all);
        let with_newline = (line.0, (line.1 + 1).min(data.len()));
        match below(rng, 5) {
            0 => {
                let piece = &data[with_newline.0..with_newline.1];
                let piece = piece.repeat(fit(repeats(rng), piece.len(), room)?);
                Some(splice(data, (with_newline.1, with_newline.1), &piece))
            }
            1 => Some(splice(data, with_newline, b"")),
            2 => {
                let other = *pick(rng, &all);
                let (first, second) = if other.0 < line.0 {
                    (other, line)
                } else {
                    (line, other)
                };
                if first.1 > second.0 {
                    return None;
                }
                let mut out = data[..first.0].to_vec();
                out.extend_from_slice(&data[second.0..second.1]);
                out.extend_from_slice(&data[first.1..second.0]);
                out.extend_from_slice(&data[first.0..first.1]);
                out.extend_from_slice(&data[second.1..]);
                Some(out)
            }
            3 => {
                let mut piece = pick(rng, MESH_LINES).as_bytes().to_vec();
                piece.push(b'\n');
                let piece = piece.repeat(fit(repeats(rng).min(1000), piece.len(), room)?);
                Some(splice(data, (line.0, line.0), &piece))
            }
            _ => {
                // One whitespace-separated token of the line replaced by another line's.
                let tokens = |r: (usize, usize)| -> Vec<(usize, usize)> {
                    let mut out = Vec::new();
                    let mut i = r.0;
                    while i < r.1 {
                        while i < r.1 && data[i].is_ascii_whitespace() {
                            i += 1;
                        }
                        let s = i;
                        while i < r.1 && !data[i].is_ascii_whitespace() {
                            i += 1;
                        }
                        if i > s {
                            out.push((s, i));
                        }
                    }
                    out
                };
                let here = tokens(line);
                let there = tokens(*pick(rng, &all));
                if here.is_empty() || there.is_empty() {
                    return None;
                }
                let target = *pick(rng, &here);
                let source = *pick(rng, &there);
                Some(splice(data, target, &data[source.0..source.1]))
            }
        }
    }

    /// XML mutations: elements duplicated, deleted, nested in themselves, moved into others;
    /// attributes duplicated, deleted, their values swapped or replaced; known elements
    /// inserted.
    fn mutate_xml(&self, rng: &mut ChaCha8Rng, data: &[u8], room: usize) -> Option<Vec<u8>> {
        let (elements, attributes) = xml_structure(data);
        if elements.is_empty() {
            return None;
        }
        let el = pick(rng, &elements).clone();
        let whole = (el.start, el.end.max(el.tag_end));
        match below(rng, 10) {
            0 => {
                let piece = &data[whole.0..whole.1];
                let piece = piece.repeat(fit(repeats(rng), piece.len(), room)?);
                Some(splice(data, (whole.1, whole.1), &piece))
            }
            1 => Some(splice(data, whole, b"")),
            2 => {
                // The element inside copies of itself: deep nesting of one structure.
                let open = &data[el.start..el.tag_end];
                let open = if open.ends_with(b"/>") {
                    [&open[..open.len() - 2], b">"].concat()
                } else {
                    open.to_vec()
                };
                let close = format!("</{}>", el.name).into_bytes();
                let n = fit(repeats(rng), open.len() + close.len(), room)?;
                let mut piece = open.repeat(n);
                piece.extend_from_slice(&data[whole.0..whole.1]);
                piece.extend_from_slice(&close.repeat(n));
                Some(splice(data, whole, &piece))
            }
            3 => {
                // A copy of another element inside this one (or after it when it is empty).
                let other = pick(rng, &elements);
                let piece = data[other.start..other.end.max(other.tag_end)].to_vec();
                let at = if el.end > el.tag_end {
                    el.tag_end
                } else {
                    el.end
                };
                Some(splice(data, (at, at), &piece))
            }
            4 => {
                let snippet = pick(rng, XML_SNIPPETS).as_bytes();
                let snippet = snippet.repeat(fit(repeats(rng).min(300), snippet.len(), room)?);
                let at = if el.end > el.tag_end && rng.random_bool(0.7) {
                    el.tag_end
                } else {
                    el.end.max(el.tag_end)
                };
                Some(splice(data, (at, at), &snippet))
            }
            k => {
                let own: Vec<Attribute> = attributes
                    .iter()
                    .filter(|a| a.whole.0 > el.start && a.whole.1 <= el.tag_end)
                    .copied()
                    .collect();
                let attr = if own.is_empty() || rng.random_bool(0.3) {
                    *attributes.get(below(rng, attributes.len().max(1)))?
                } else {
                    *pick(rng, &own)
                };
                match k {
                    5 => {
                        let mut piece = vec![b' '];
                        piece.extend_from_slice(&data[attr.whole.0..attr.whole.1]);
                        Some(splice(data, (attr.whole.1, attr.whole.1), &piece))
                    }
                    6 => Some(splice(data, attr.whole, b"")),
                    7 => {
                        // Swap with another attribute's value.
                        let other = *pick(rng, &attributes);
                        let (a, b) = if other.value.0 < attr.value.0 {
                            (other.value, attr.value)
                        } else {
                            (attr.value, other.value)
                        };
                        if a.1 > b.0 {
                            return None;
                        }
                        let mut out = data[..a.0].to_vec();
                        out.extend_from_slice(&data[b.0..b.1]);
                        out.extend_from_slice(&data[a.1..b.0]);
                        out.extend_from_slice(&data[a.0..a.1]);
                        out.extend_from_slice(&data[b.1..]);
                        Some(out)
                    }
                    8 => Some(splice(data, attr.value, pick(rng, XML_VALUES).as_bytes())),
                    _ => {
                        let unit = pick(rng, &["a", "0 ", "../", "&amp;"]);
                        let long = unit.repeat(fit(
                            large(rng, &[100, 1000], &[65_536]),
                            unit.len(),
                            room,
                        )?);
                        Some(splice(data, attr.value, long.as_bytes()))
                    }
                }
            }
        }
    }

    /// JSON mutations on the parsed tree: values replaced by interesting ones, members
    /// deleted, duplicated (also as duplicate keys), renamed, nested deeply, swapped.
    fn mutate_json(&self, rng: &mut ChaCha8Rng, data: &[u8], room: usize) -> Option<Vec<u8>> {
        let value: serde_json::Value = serde_json::from_slice(data).ok()?;
        let mut tree = Json::from_value(value);
        let count = tree.count();
        let k = below(rng, count);
        let donor = tree.nth(below(rng, count));
        let node = tree.nth_mut(k)?;
        match below(rng, 7) {
            0 => *node = self.interesting_json(rng),
            1 => match node {
                Json::Array(items) if !items.is_empty() => {
                    items.remove(below(rng, items.len()));
                }
                Json::Object(members) if !members.is_empty() => {
                    members.remove(below(rng, members.len()));
                }
                _ => *node = Json::Null,
            },
            2 => match node {
                Json::Array(items) if !items.is_empty() => {
                    let i = below(rng, items.len());
                    let copy = items[i].clone();
                    let mut written = Vec::new();
                    copy.write(&mut written);
                    let n = fit(repeats(rng).min(5000), written.len() + 1, room)?;
                    items.splice(i..i, std::iter::repeat_n(copy, n));
                }
                Json::Object(members) if !members.is_empty() => {
                    // A duplicate key: the JSON text may hold one, a map may not.
                    let i = below(rng, members.len());
                    let copy = members[i].clone();
                    members.insert(i + 1, copy);
                }
                _ => return None,
            },
            3 => {
                let depth = large(rng, &[2, 10, 126, 127, 128, 129, 200], &[10_000]);
                let inner = std::mem::replace(node, Json::Null);
                let mut wrapped = inner;
                for _ in 0..depth {
                    wrapped = if rng.random_bool(0.5) {
                        Json::Array(vec![wrapped])
                    } else {
                        Json::Object(vec![("a".into(), wrapped)])
                    };
                }
                *node = wrapped;
            }
            4 => *node = donor?,
            5 => match node {
                Json::Object(members) if !members.is_empty() => {
                    let i = below(rng, members.len());
                    members[i].0 = pick(rng, &self.json_keys).clone();
                }
                _ => return None,
            },
            _ => {
                let unit = pick(rng, &["x", "é", "\u{0}", "\\", "0", "three_finger"]);
                let n = fit(
                    large(rng, &[1, 100, 1000], &[65_536, 1 << 20]),
                    6 * unit.len() + 1,
                    room,
                )?;
                *node = Json::String(unit.repeat(n))
            }
        }
        let mut out = Vec::new();
        tree.write(&mut out);
        Some(out)
    }

    fn interesting_json(&self, rng: &mut ChaCha8Rng) -> Json {
        match below(rng, 6) {
            0 => Json::Null,
            1 => Json::Bool(rng.random_bool(0.5)),
            2 | 3 => Json::Number(
                pick(
                    rng,
                    &[
                        "0",
                        "-0",
                        "-1",
                        "1",
                        "1e308",
                        "-1e308",
                        "1e309",
                        "5e-324",
                        "18446744073709551615",
                        "18446744073709551616",
                        "-9223372036854775809",
                        "4294967296",
                        "1e30",
                        "0.5",
                        "100001",
                        "4097",
                        "1.0",
                    ],
                )
                .to_string(),
            ),
            4 => Json::String(
                pick(
                    rng,
                    &[
                        "",
                        "NaN",
                        "inf",
                        "held",
                        "grasps",
                        "drop/v1",
                        "x/v999999999999",
                    ],
                )
                .to_string(),
            ),
            _ => {
                if rng.random_bool(0.5) {
                    Json::Array(Vec::new())
                } else {
                    Json::Object(Vec::new())
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corpus() -> Vec<Seed> {
        vec![
            Seed {
                name: "xml".into(),
                bytes: br#"<robot name="r"><link name="a"><collision><geometry><box size="1 2 3"/></geometry></collision></link></robot>"#.to_vec(),
                shape: Shape::Xml,
            },
            Seed {
                name: "json".into(),
                bytes: br#"{"kind": "synthesize", "hand": "h", "count": 2, "synth_params": {"sampler": {"steps": 10}}}"#.to_vec(),
                shape: Shape::Json,
            },
            Seed {
                name: "lines".into(),
                bytes: b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(),
                shape: Shape::Lines,
            },
            Seed {
                name: "binary".into(),
                bytes: (0..200u8).collect(),
                shape: Shape::Binary,
            },
        ]
    }

    #[test]
    fn inputs_are_a_function_of_seed_and_index() {
        let a = Mutator::new(corpus(), 7, 1, 1 << 20);
        let b = Mutator::new(corpus(), 7, 1, 1 << 20);
        let first: Vec<_> = (0..500).map(|i| a.input(i)).collect();
        // Another mutator, the indices in another order: the same inputs.
        for i in (0..500).rev() {
            assert_eq!(b.input(i), first[i as usize], "input {i}");
        }
        // Another seed or target: other inputs.
        let c = Mutator::new(corpus(), 8, 1, 1 << 20);
        let d = Mutator::new(corpus(), 7, 2, 1 << 20);
        let differ = |m: &Mutator| {
            (0..500)
                .filter(|&i| m.input(i) != first[i as usize])
                .count()
        };
        assert!(differ(&c) > 400 && differ(&d) > 400);
        // The inputs are mutations, not copies of the seeds.
        let unchanged = first
            .iter()
            .filter(|(which, bytes)| *bytes == corpus()[*which].bytes)
            .count();
        assert!(unchanged < 50, "{unchanged} of 500 inputs were seeds");
    }

    #[test]
    fn xml_scan_finds_nested_elements_and_attributes() {
        let text = br#"<a x="1"><b y='2'/><c>t</c></a>"#;
        let (elements, attributes) = xml_structure(text);
        let spans: Vec<_> = elements
            .iter()
            .map(|e| (e.name.as_str(), e.start, e.end))
            .collect();
        assert_eq!(spans, [("a", 0, 31), ("b", 9, 19), ("c", 19, 27)]);
        let values: Vec<&[u8]> = attributes
            .iter()
            .map(|a| &text[a.value.0..a.value.1])
            .collect();
        assert_eq!(values, [b"1" as &[u8], b"2"]);
    }

    #[test]
    fn numeric_tokens_skip_words() {
        let text = b"v1 -2.5e-3 x 7 joint_2";
        let found: Vec<&[u8]> = numeric_tokens(text)
            .into_iter()
            .map(|(a, b)| &text[a..b])
            .collect();
        assert_eq!(found, [b"-2.5e-3" as &[u8], b"7"]);
    }

    #[test]
    fn deep_json_serialises_and_drops_without_recursion() {
        let mut tree = Json::Null;
        for _ in 0..1_000_000 {
            tree = Json::Array(vec![tree]);
        }
        let mut out = Vec::new();
        tree.write(&mut out);
        assert_eq!(out.len(), 2_000_004);
        drop(tree);
    }
}
