//! What a hand description may make the loader read: a bound on XML nesting (checked by an
//! iterative scan before any recursive parser sees the text) and, for descriptions a client
//! uploaded, the confinement of every file it names (MJCF `<include>`, `meshdir`,
//! `assetdir`, `texturedir` and `file=`; URDF mesh references) to the upload's directory.

use std::cell::Cell;
use std::path::{Component, Path, PathBuf};

use crate::error::{ErrorKind, HoldfastError, Result};

/// Deepest element nesting a hand description may have. Real hands nest a few levels per
/// finger joint (Shadow's MJCF: 9); the XML parsers recurse per level, so 20 000 levels
/// overflowed a thread's stack.
pub const MAX_XML_DEPTH: usize = 256;

/// Most `<include>` files one MJCF description may pull in (nested ones count too).
pub const MAX_INCLUDES: usize = 64;

/// Most elements a hand description may have (an MJCF with its includes, all together).
/// Real hands have a few hundred (Shadow's MJCF: 223); one at every count limit (512 links,
/// 512 joints, 4 096 collision shapes, each a few elements) some 30 000. The parsers keep
/// every element: urdf-rs took 9 GB and 40 s for the 15 million empty elements of a 60 MB
/// upload.
pub const MAX_XML_ELEMENTS: usize = 100_000;

/// Longest text attribute value (bytes): names, references, paths. Values that are lists of
/// numbers (MJCF's inline mesh `vertex` and `face`, `hfield` elevations) may be longer. Names
/// are repeated in reports and error messages, so a 50 MB link name made a 150 MB answer.
pub const MAX_XML_TEXT_ATTRIBUTE_BYTES: usize = 4096;

/// Where the files an uploaded hand description names must be, and how large they may be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileConfinement {
    /// The upload's directory: every named file must resolve inside it.
    pub root: PathBuf,
    /// Largest single file (bytes).
    pub max_file_bytes: u64,
    /// Largest sum of the files one load reads besides the description (bytes).
    pub max_total_bytes: u64,
}

impl FileConfinement {
    /// Default [`FileConfinement::max_file_bytes`]: 64 MiB.
    pub const DEFAULT_MAX_FILE_BYTES: u64 = 64 << 20;
    /// Default [`FileConfinement::max_total_bytes`]: 256 MiB.
    pub const DEFAULT_MAX_TOTAL_BYTES: u64 = 256 << 20;

    /// Confinement to `root` with the default byte caps.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            max_file_bytes: Self::DEFAULT_MAX_FILE_BYTES,
            max_total_bytes: Self::DEFAULT_MAX_TOTAL_BYTES,
        }
    }
}

/// The reads of one hand load: unconfined (the command line reads local files freely) or
/// confined, counting the bytes admitted.
pub(crate) struct FileAccess<'a> {
    confinement: Option<&'a FileConfinement>,
    admitted_bytes: Cell<u64>,
}

/// The refusal of a name that resolves outside the upload.
pub(crate) fn outside(named: &str) -> HoldfastError {
    // Nothing about the resolved path: whether it exists must not show.
    HoldfastError::new(
        ErrorKind::InvalidHand,
        format!(
            "the description names '{named}', which is outside its upload: files must be \
             relative paths inside the upload (no absolute paths, no '..' out of it)"
        ),
    )
}

/// `path` with `.` and `..` removed lexically (`..` above the start stays, so an escape
/// remains visible).
fn lexically_normal(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                if !matches!(out.components().next_back(), Some(Component::Normal(_))) {
                    out.push("..");
                } else {
                    out.pop();
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

impl<'a> FileAccess<'a> {
    pub(crate) fn new(confinement: Option<&'a FileConfinement>) -> Self {
        Self {
            confinement,
            admitted_bytes: Cell::new(0),
        }
    }

    /// Whether reads are confined.
    pub(crate) fn confined(&self) -> bool {
        self.confinement.is_some()
    }

    /// Whether `path` lies inside the confinement's root, judged on the path alone (always
    /// true unconfined): both made absolute and `.`/`..` resolved lexically.
    pub(crate) fn inside(&self, path: &Path) -> bool {
        self.confinement.is_none_or(|c| {
            let normal = |p: &Path| std::path::absolute(p).map(|p| lexically_normal(&p));
            matches!((normal(path), normal(&c.root)), (Ok(p), Ok(root)) if p.starts_with(&root))
        })
    }

    /// Refuses `named` (a path attribute as the description writes it) when confined and it
    /// is absolute, a URL, or resolved against `base` it leaves the root.
    pub(crate) fn check_named(&self, named: &str, base: &Path) -> Result<()> {
        if !self.confined() {
            return Ok(());
        }
        let value = Path::new(named);
        if value.is_absolute() || named.contains("://") || !self.inside(&base.join(value)) {
            return Err(outside(named));
        }
        Ok(())
    }

    /// `resolved`, the file `named` in the description resolves to, if it may be read: when
    /// confined it must lie inside the root, be a regular file (not a symlink, device or
    /// directory) and keep within the byte caps. Errors name `named`, never what lies outside.
    pub(crate) fn admit(&self, named: &str, resolved: &Path) -> Result<PathBuf> {
        let Some(confinement) = self.confinement else {
            return Ok(resolved.to_path_buf());
        };
        if !self.inside(resolved) {
            return Err(outside(named));
        }
        let not_a_file = || {
            HoldfastError::new(
                ErrorKind::MissingFile,
                format!("the description names '{named}', which is not a file of its upload"),
            )
        };
        let metadata = std::fs::symlink_metadata(resolved).map_err(|_| not_a_file())?;
        if !metadata.file_type().is_file() {
            return Err(not_a_file());
        }
        if metadata.len() > confinement.max_file_bytes {
            return Err(HoldfastError::new(
                ErrorKind::InvalidHand,
                format!(
                    "'{named}' has {} bytes, more than the {} a hand's file may have",
                    metadata.len(),
                    confinement.max_file_bytes
                ),
            ));
        }
        let total = self.admitted_bytes.get() + metadata.len();
        if total > confinement.max_total_bytes {
            return Err(HoldfastError::new(
                ErrorKind::InvalidHand,
                format!(
                    "the hand's files exceed {} bytes in all (at '{named}')",
                    confinement.max_total_bytes
                ),
            ));
        }
        self.admitted_bytes.set(total);
        Ok(resolved.to_path_buf())
    }
}

/// Checks an MJCF description `text` (its directory `base_dir`) and every file it includes,
/// before the parser reads any: each document's nesting ([`MAX_XML_DEPTH`]), at most
/// [`MAX_INCLUDES`] includes, and, when `access` is confined, every `file`, `meshdir`,
/// `assetdir` and `texturedir` inside the upload however the parser combines them (against
/// the naming document's directory and the main one, with and without each directory
/// attribute) and every included file admitted (a regular file within the byte caps).
/// Returns each included file as (the name the including document gave it, its text).
pub(crate) fn check_mjcf(
    text: &str,
    base_dir: &Path,
    access: &FileAccess<'_>,
) -> Result<Vec<(String, String)>> {
    let mut included_texts = Vec::new();
    // (directory of the document, its path attributes, how it was named)
    let first = scan_counting(text)?;
    let mut elements = first.elements;
    let mut documents = vec![(base_dir.to_path_buf(), first.paths)];
    let mut visited = std::collections::HashSet::new();
    let mut next = 0;
    while next < documents.len() {
        let dir = documents[next].0.clone();
        let includes: Vec<String> = documents[next]
            .1
            .iter()
            .filter(|a| a.element == "include" && a.attribute == "file")
            .map(|a| a.value.clone())
            .collect();
        next += 1;
        for named in includes {
            access.check_named(&named, &dir)?;
            let path = access.admit(&named, &dir.join(&named))?;
            // Unconfined, a missing or special file is the parser's to report.
            if !path.is_file() || !visited.insert(path.canonicalize().unwrap_or(path.clone())) {
                continue;
            }
            if visited.len() > MAX_INCLUDES {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidHand,
                    format!("the description includes more than {MAX_INCLUDES} files"),
                ));
            }
            let in_include = |e: HoldfastError| {
                HoldfastError::new(e.kind, format!("included file '{named}': {}", e.message))
            };
            let included = std::fs::read_to_string(&path).map_err(|e| {
                in_include(HoldfastError::new(
                    ErrorKind::Parse,
                    format!("cannot be read as text: {e}"),
                ))
            })?;
            let scanned = scan_counting(&included).map_err(in_include)?;
            elements += scanned.elements;
            if elements > MAX_XML_ELEMENTS {
                return Err(too_many_elements(&format!(
                    "the description and its includes have more than {MAX_XML_ELEMENTS} \
                     elements (at included file '{named}')"
                )));
            }
            documents.push((path.parent().unwrap_or(&dir).to_path_buf(), scanned.paths));
            included_texts.push((named, included));
        }
    }
    if !access.confined() {
        return Ok(included_texts);
    }
    let directories: Vec<&str> = documents
        .iter()
        .flat_map(|(_, attributes)| attributes.iter())
        .filter(|a| a.attribute != "file")
        .map(|a| a.value.as_str())
        .collect();
    for (dir, attributes) in &documents {
        for attribute in attributes {
            for base in [dir.as_path(), base_dir] {
                access.check_named(&attribute.value, base)?;
                if attribute.attribute == "file" {
                    for directory in &directories {
                        access.check_named(&attribute.value, &base.join(directory))?;
                    }
                }
            }
        }
    }
    Ok(included_texts)
}

/// A path-like attribute of an element, as [`scan`] reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct PathAttribute {
    /// Element name (`include`, `mesh`, `compiler`, ...).
    pub(crate) element: String,
    /// Attribute name (`file`, `meshdir`, `assetdir`, `texturedir`).
    pub(crate) attribute: String,
    /// Its value, with the five predefined entities decoded.
    pub(crate) value: String,
}

fn too_deep(text: &str, at: usize) -> HoldfastError {
    let line = text.as_bytes()[..at]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1;
    HoldfastError::new(
        ErrorKind::Parse,
        format!("elements nest deeper than {MAX_XML_DEPTH} levels (line {line})"),
    )
}

/// The refusal of `what`, `length` bytes long, beginning `text` (shown in part).
fn too_long(what: &str, length: usize, text: &str) -> HoldfastError {
    let mut end = text.len().min(32);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    HoldfastError::new(
        ErrorKind::InvalidHand,
        format!(
            "{what} has {length} bytes ('{}...'); names, references and paths may have at \
             most {MAX_XML_TEXT_ATTRIBUTE_BYTES}",
            &text[..end]
        ),
    )
}

fn too_many_elements(message: &str) -> HoldfastError {
    HoldfastError::new(ErrorKind::InvalidHand, message)
}

/// Whether an attribute value is a list of numbers (digits, signs, points, exponents and
/// whitespace), which may be longer than [`MAX_XML_TEXT_ATTRIBUTE_BYTES`].
fn is_numeric_list(value: &[u8]) -> bool {
    value
        .iter()
        .all(|b| b.is_ascii_digit() || b.is_ascii_whitespace() || b"+-.eE".contains(b))
}

fn decode_entities(value: &str) -> String {
    value
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// What [`scan_counting`] found in one document.
pub(crate) struct Scanned {
    /// Every `file`, `meshdir`, `assetdir` and `texturedir` attribute.
    pub(crate) paths: Vec<PathAttribute>,
    /// Elements.
    pub(crate) elements: usize,
}

/// Scans XML `text` without recursion: errors when elements nest deeper than
/// [`MAX_XML_DEPTH`], there are more than [`MAX_XML_ELEMENTS`] or a text attribute is longer
/// than [`MAX_XML_TEXT_ATTRIBUTE_BYTES`], and returns every `file`, `meshdir`, `assetdir` and
/// `texturedir` attribute. Malformed markup ends the scan quietly: the real parser reports it.
pub(crate) fn scan(text: &str) -> Result<Vec<PathAttribute>> {
    scan_counting(text).map(|s| s.paths)
}

/// [`scan`], also counting the elements.
pub(crate) fn scan_counting(text: &str) -> Result<Scanned> {
    let bytes = text.as_bytes();
    let find = |from: usize, pattern: &[u8]| {
        bytes
            .get(from..)
            .and_then(|rest| rest.windows(pattern.len()).position(|w| w == pattern))
            .map(|p| from + p)
    };
    let mut found = Vec::new();
    let mut depth = 0usize;
    let mut elements = 0usize;
    let mut i = 0;
    while let Some(open) = find(i, b"<") {
        let rest = &bytes[open..];
        let skip_past = |pattern: &[u8]| find(open, pattern).map(|p| p + pattern.len());
        let next = if rest.starts_with(b"<!--") {
            skip_past(b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            skip_past(b"]]>")
        } else if rest.starts_with(b"<?") {
            skip_past(b"?>")
        } else if rest.starts_with(b"<!") {
            // A declaration, perhaps with an internal subset in brackets.
            let mut brackets = 0usize;
            let mut end = None;
            for (k, &b) in rest.iter().enumerate() {
                match b {
                    b'[' => brackets += 1,
                    b']' => brackets = brackets.saturating_sub(1),
                    b'>' if brackets == 0 => {
                        end = Some(open + k + 1);
                        break;
                    }
                    _ => {}
                }
            }
            end
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            skip_past(b">")
        } else {
            elements += 1;
            if elements > MAX_XML_ELEMENTS {
                return Err(too_many_elements(&format!(
                    "the description has more than {MAX_XML_ELEMENTS} elements"
                )));
            }
            start_tag(text, open, &mut found)?.map(|(end, self_closing)| {
                if !self_closing {
                    depth += 1;
                }
                end
            })
        };
        if depth > MAX_XML_DEPTH {
            return Err(too_deep(text, open));
        }
        match next {
            Some(next) => i = next,
            None => break,
        }
    }
    Ok(Scanned {
        paths: found,
        elements,
    })
}

/// The start tag at `open` (`<name attr="v" ...>` or `.../>`): where it ends and whether it
/// closes itself; its path attributes go to `found`. `Ok(None)` if it does not end; an error
/// for a text attribute longer than [`MAX_XML_TEXT_ATTRIBUTE_BYTES`].
fn start_tag(
    text: &str,
    open: usize,
    found: &mut Vec<PathAttribute>,
) -> Result<Option<(usize, bool)>> {
    let bytes = text.as_bytes();
    let is_name_end = |b: u8| b.is_ascii_whitespace() || b == b'/' || b == b'>';
    let mut k = open + 1;
    while k < bytes.len() && !is_name_end(bytes[k]) {
        k += 1;
    }
    let element = &text[open + 1..k];
    if element.len() > MAX_XML_TEXT_ATTRIBUTE_BYTES {
        return Err(too_long("element name", element.len(), element));
    }
    loop {
        while k < bytes.len() && bytes[k].is_ascii_whitespace() {
            k += 1;
        }
        match bytes.get(k) {
            None => return Ok(None),
            Some(b'>') => return Ok(Some((k + 1, false))),
            Some(b'/') => {
                return Ok((bytes.get(k + 1) == Some(&b'>')).then_some((k + 2, true)));
            }
            Some(_) => {}
        }
        let name_start = k;
        while k < bytes.len() && bytes[k] != b'=' && !is_name_end(bytes[k]) {
            k += 1;
        }
        let attribute = &text[name_start..k];
        if attribute.len() > MAX_XML_TEXT_ATTRIBUTE_BYTES {
            return Err(too_long("attribute name", attribute.len(), attribute));
        }
        while k < bytes.len() && bytes[k].is_ascii_whitespace() {
            k += 1;
        }
        if bytes.get(k) != Some(&b'=') {
            // Not well-formed; the parser will say so.
            return Ok(None);
        }
        k += 1;
        while k < bytes.len() && bytes[k].is_ascii_whitespace() {
            k += 1;
        }
        let quote = match bytes.get(k) {
            Some(&q) if q == b'"' || q == b'\'' => q,
            _ => return Ok(None),
        };
        let value_start = k + 1;
        let Some(length) = bytes[value_start..].iter().position(|&b| b == quote) else {
            return Ok(None);
        };
        let value_end = value_start + length;
        let value = &bytes[value_start..value_end];
        if value.len() > MAX_XML_TEXT_ATTRIBUTE_BYTES && !is_numeric_list(value) {
            return Err(too_long(
                &format!("attribute '{attribute}' of <{element}>"),
                value.len(),
                &text[value_start..value_end],
            ));
        }
        if matches!(attribute, "file" | "meshdir" | "assetdir" | "texturedir") {
            found.push(PathAttribute {
                element: element.to_string(),
                attribute: attribute.to_string(),
                value: decode_entities(&text[value_start..value_end]),
            });
        }
        k = value_end + 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_bounded_without_recursion() {
        let nested = |n: usize| format!("<a>{}{}</a>", "<b>".repeat(n), "</b>".repeat(n));
        assert!(scan(&nested(MAX_XML_DEPTH - 1)).is_ok());
        let error = scan(&nested(MAX_XML_DEPTH)).unwrap_err();
        assert!(
            error.message.contains("deeper than 256"),
            "{}",
            error.message
        );
        // A million levels: no stack involved.
        assert!(scan(&nested(1_000_000)).is_err());
        // Self-closing elements, comments, declarations and CDATA do not nest.
        let flat = format!(
            "<?xml version=\"1.0\"?><!DOCTYPE m [<!ENTITY e \"x\">]><m>{}<!-- <b><b> -->\
             <![CDATA[<b><b>]]></m>",
            "<g/>".repeat(10_000)
        );
        assert!(scan(&flat).is_ok());
    }

    #[test]
    fn elements_and_text_attributes_are_bounded() {
        let flat = |n: usize| format!("<a>{}</a>", "<g/>".repeat(n));
        assert_eq!(
            scan_counting(&flat(MAX_XML_ELEMENTS - 1)).unwrap().elements,
            MAX_XML_ELEMENTS
        );
        let error = scan(&flat(MAX_XML_ELEMENTS)).unwrap_err();
        assert!(
            error.message.contains("more than 100000 elements"),
            "{}",
            error.message
        );
        // Comments and declarations are not elements.
        assert!(
            scan(&format!(
                "<a>{}</a>",
                "<!-- <g/> -->".repeat(MAX_XML_ELEMENTS)
            ))
            .is_ok()
        );
        let named = |n: usize| format!("<robot><link name=\"{}\"/></robot>", "x".repeat(n));
        assert!(scan(&named(MAX_XML_TEXT_ATTRIBUTE_BYTES)).is_ok());
        let error = scan(&named(MAX_XML_TEXT_ATTRIBUTE_BYTES + 1)).unwrap_err();
        assert!(
            error
                .message
                .contains("attribute 'name' of <link> has 4097 bytes"),
            "{}",
            error.message
        );
        // The message shows the start of the value, not all of it.
        assert!(error.message.len() < 300, "{}", error.message);
        let tag = format!("<{}/>", "t".repeat(MAX_XML_TEXT_ATTRIBUTE_BYTES + 1));
        assert!(scan(&tag).unwrap_err().message.contains("element name"));
        // Lists of numbers (inline mesh vertices) may be longer.
        let vertices = "0.5 -1e-3 +2 ".repeat(10_000);
        assert!(scan(&format!("<mesh vertex='{vertices}'/>")).is_ok());
    }

    #[test]
    fn path_attributes_are_found_with_their_elements() {
        let text = "<mujoco><compiler meshdir='assets' angle=\"radian\"/>\
                    <include file=\"/dev/zero\"/><asset><mesh name=\"m\" file=\"a&amp;b.stl\"/>\
                    </asset></mujoco>";
        let found = scan(text).unwrap();
        let seen: Vec<(&str, &str, &str)> = found
            .iter()
            .map(|p| (p.element.as_str(), p.attribute.as_str(), p.value.as_str()))
            .collect();
        assert_eq!(
            seen,
            [
                ("compiler", "meshdir", "assets"),
                ("include", "file", "/dev/zero"),
                ("mesh", "file", "a&b.stl"),
            ]
        );
    }

    #[test]
    fn confinement_refuses_escapes_without_looking() {
        let dir = std::env::temp_dir().join(format!("holdfast-confine-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("assets")).unwrap();
        std::fs::write(dir.join("assets/a.stl"), b"solid a\nendsolid a\n").unwrap();
        let confinement = FileConfinement::new(&dir);
        let access = FileAccess::new(Some(&confinement));
        for named in [
            "/etc/passwd",
            "../x.stl",
            "assets/../../x.stl",
            "file:///etc/passwd",
        ] {
            let error = access.check_named(named, &dir).unwrap_err();
            assert!(
                error.message.contains("outside its upload"),
                "{named}: {}",
                error.message
            );
            // The message is the same whether the target exists.
            assert!(!error.message.contains("exist") && !error.message.contains("found"));
        }
        access.check_named("assets/../assets/a.stl", &dir).unwrap();
        let inside = access
            .admit("assets/a.stl", &dir.join("assets/a.stl"))
            .unwrap();
        assert_eq!(inside, dir.join("assets/a.stl"));
        // A directory, a missing file and a symlink are not files of the upload.
        assert!(access.admit("assets", &dir.join("assets")).is_err());
        assert!(access.admit("nope.stl", &dir.join("nope.stl")).is_err());
        #[cfg(unix)]
        {
            let link = dir.join("assets/link.stl");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink("/etc/hostname", &link).unwrap();
            assert!(access.admit("assets/link.stl", &link).is_err());
        }
        // The byte caps.
        let small = FileConfinement {
            max_file_bytes: 4,
            ..FileConfinement::new(&dir)
        };
        let error = FileAccess::new(Some(&small))
            .admit("assets/a.stl", &dir.join("assets/a.stl"))
            .unwrap_err();
        assert!(error.message.contains("bytes"), "{}", error.message);
        let total = FileConfinement {
            max_total_bytes: 30,
            ..FileConfinement::new(&dir)
        };
        let access = FileAccess::new(Some(&total));
        access
            .admit("assets/a.stl", &dir.join("assets/a.stl"))
            .unwrap();
        assert!(
            access
                .admit("assets/a.stl", &dir.join("assets/a.stl"))
                .is_err()
        );
        // Unconfined, anything goes (the command line).
        let free = FileAccess::new(None);
        free.check_named("/etc/passwd", &dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
