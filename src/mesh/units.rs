//! The length unit of a mesh file: holdfast works in metres, files come in millimetres,
//! centimetres or arbitrary units. A scale (metres per file unit) is applied to the vertices as
//! they are read, before any check, so every report and every later stage is in metres.

use serde::{Deserialize, Serialize};

use crate::error::{ErrorKind, HoldfastError, Result};

/// A named length unit of mesh coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshUnits {
    /// Metres (the default).
    M,
    /// Centimetres.
    Cm,
    /// Millimetres.
    Mm,
}

impl MeshUnits {
    /// Metres per unit.
    pub fn metres(self) -> f64 {
        match self {
            MeshUnits::M => 1.0,
            MeshUnits::Cm => 0.01,
            MeshUnits::Mm => 0.001,
        }
    }

    /// The unit's symbol: `m`, `cm` or `mm`.
    pub fn name(self) -> &'static str {
        match self {
            MeshUnits::M => "m",
            MeshUnits::Cm => "cm",
            MeshUnits::Mm => "mm",
        }
    }

    /// Parses `m`, `cm` or `mm`, naming the known units otherwise.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "m" => Ok(MeshUnits::M),
            "cm" => Ok(MeshUnits::Cm),
            "mm" => Ok(MeshUnits::Mm),
            other => Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!("unknown units '{other}' (known: m, cm, mm)"),
            )),
        }
    }
}

/// Smallest and largest scale accepted (metres per file unit): from micrometres to kilometres
/// per unit, so a hostile scale cannot push coordinates to overflow.
pub const SCALE_RANGE: [f64; 2] = [1e-6, 1e3];

/// Objects whose largest bounding-box side (m) is outside [`OBJECT_SIZE_RANGE_M`] get a
/// warning that names the units and scale options: a household object read in the wrong
/// unit lands outside (a 16 cm duck in mm reads as 160 m, in cm as 1.6 m).
pub const OBJECT_SIZE_RANGE_M: [f64; 2] = [0.005, 1.0];

/// Metres per file unit of a mesh (1 for files in metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeshScale(f64);

impl Default for MeshScale {
    fn default() -> Self {
        MeshScale(1.0)
    }
}

impl MeshScale {
    /// The scale from a number (`scale`, metres per file unit) or a unit (`units`); neither
    /// gives 1. Refuses both at once (unless they agree), a non-finite scale or one outside
    /// [`SCALE_RANGE`].
    pub fn new(scale: Option<f64>, units: Option<MeshUnits>) -> Result<Self> {
        let invalid = |m: String| Err(HoldfastError::new(ErrorKind::InvalidArgument, m));
        let value = match (scale, units) {
            (Some(s), Some(u)) if s != u.metres() => {
                return invalid(format!(
                    "scale {s:?} and units '{}' disagree ({} m per unit): give one of them",
                    u.name(),
                    u.metres()
                ));
            }
            (Some(s), _) => s,
            (None, Some(u)) => u.metres(),
            (None, None) => 1.0,
        };
        let [lo, hi] = SCALE_RANGE;
        if !(value.is_finite() && (lo..=hi).contains(&value)) {
            return invalid(format!(
                "scale {value:?} (metres per file unit) must be within {lo:?} and {hi:?}"
            ));
        }
        Ok(MeshScale(value))
    }

    /// Metres per file unit.
    pub fn metres_per_unit(self) -> f64 {
        self.0
    }
}

/// The warning for an object `size_m` across (largest bounding-box side, m), if it is outside
/// [`OBJECT_SIZE_RANGE_M`].
pub(crate) fn size_warning(size_m: f64) -> Option<String> {
    let [lo, hi] = OBJECT_SIZE_RANGE_M;
    if (lo..=hi).contains(&size_m) {
        return None;
    }
    let hint = if size_m > hi {
        "if the file is in millimetres or centimetres, give --units mm or --units cm (uploads: \
         ?units=), or a --scale in metres per file unit (?scale=)"
    } else {
        "if the file is not in metres, give a --scale in metres per file unit (uploads: ?scale=)"
    };
    Some(format!(
        "implausible size: the object is {size_m:.4} m across (largest bounding-box side), \
         outside [{lo}, {hi}] m; {hint}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_and_scales_agree_or_are_refused() {
        assert_eq!(MeshScale::new(None, None).unwrap().metres_per_unit(), 1.0);
        assert_eq!(
            MeshScale::new(None, Some(MeshUnits::Mm))
                .unwrap()
                .metres_per_unit(),
            0.001
        );
        assert_eq!(
            MeshScale::new(Some(0.01), Some(MeshUnits::Cm))
                .unwrap()
                .metres_per_unit(),
            0.01
        );
        let both = MeshScale::new(Some(0.5), Some(MeshUnits::Mm)).unwrap_err();
        assert!(both.message.contains("disagree"), "{}", both.message);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-7, 2e3] {
            let e = MeshScale::new(Some(bad), None).unwrap_err();
            assert!(e.message.contains("must be within"), "{bad}: {}", e.message);
        }
        assert!(
            MeshUnits::parse("in")
                .unwrap_err()
                .message
                .contains("m, cm, mm")
        );
    }

    #[test]
    fn sizes_outside_the_range_warn_and_name_the_options() {
        assert!(size_warning(0.16).is_none());
        let large = size_warning(1.6).unwrap();
        assert!(
            large.contains("1.6000 m across") && large.contains("--units mm"),
            "{large}"
        );
        let small = size_warning(0.001).unwrap();
        assert!(small.contains("--scale"), "{small}");
    }
}
