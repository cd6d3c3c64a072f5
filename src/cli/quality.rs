//! `quality` and `contact-points`.

use std::path::Path;

use serde_json::Value;

use crate::error::Result;
use crate::jobs::quality_document;
use crate::mesh::{MeshScale, ObjectModel};
use crate::quality::{ContactPointsParams, ContactsInput, force_closure_contact_points};

/// Metrics of the contact set in `contacts_file`. L comes from the file, else the object's
/// characteristic length, else 1 m; torques are about the object's centre of mass, else the origin.
pub fn quality(
    contacts_file: &Path,
    object: Option<&Path>,
    scale: MeshScale,
    mu: f64,
    edges: usize,
) -> Result<Value> {
    let input: ContactsInput = super::read_json(contacts_file, "contacts file")?;
    let object = object
        .map(|path| ObjectModel::load_scaled(path, scale))
        .transpose()?;
    quality_document(&input, object.as_ref(), mu, edges).map_err(|e| e.in_file(contacts_file))
}

/// `count` force-closure contact points on the object in `object_file` (read at `scale`).
pub fn contact_points(
    object_file: &Path,
    scale: MeshScale,
    count: usize,
    seed: u64,
    mu: f64,
) -> Result<Value> {
    let object = ObjectModel::load_scaled(object_file, scale)?;
    let params = ContactPointsParams {
        mu,
        ..ContactPointsParams::default()
    };
    let result = force_closure_contact_points(&object, count, seed, &params)?;
    Ok(serde_json::to_value(result).expect("results serialise"))
}
