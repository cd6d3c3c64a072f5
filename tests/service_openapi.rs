//! The checked-in `api/openapi.json` is the document the code generates, and one that client
//! generators and `openapi-spec-validator` accept.

#[test]
fn checked_in_openapi_document_matches_the_code() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("api/openapi.json");
    let generated = holdfast::service::openapi_json();
    if std::env::var_os("HOLDFAST_WRITE_OPENAPI").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        checked_in == generated,
        "api/openapi.json differs from the code's OpenAPI document; regenerate it with \
         `cargo run -- openapi --out api/openapi.json` (or HOLDFAST_WRITE_OPENAPI=1 cargo test --test service_openapi)"
    );
    let doc: serde_json::Value = serde_json::from_str(&generated).unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    for path in [
        "/v1/objects",
        "/v1/hands",
        "/v1/jobs",
        "/v1/jobs/{id}/events",
        "/v1/quality",
        "/healthz",
        "/metrics",
    ] {
        assert!(doc["paths"].get(path).is_some(), "{path} missing");
    }
    assert!(doc["components"]["schemas"]["ProblemDocument"].is_object());
}

/// What client generators need: one operationId per operation, unique across the document,
/// in snake case; a schema for every request body's media type (without one a generator
/// skips the route: `openapi-python-client` dropped both uploads); multipart parts named.
#[test]
fn every_operation_has_a_unique_id_and_every_body_a_schema() {
    let doc: serde_json::Value = serde_json::from_str(&holdfast::service::openapi_json()).unwrap();
    let mut seen = std::collections::BTreeMap::new();
    for (path, operations) in doc["paths"].as_object().unwrap() {
        for (method, operation) in operations.as_object().unwrap() {
            let id = operation["operationId"]
                .as_str()
                .unwrap_or_else(|| panic!("{method} {path} has no operationId"));
            assert!(
                id.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
                "{method} {path}: operationId {id} is not snake case"
            );
            if let Some(other) = seen.insert(id.to_string(), format!("{method} {path}")) {
                panic!("operationId {id} names both {other} and {method} {path}");
            }
            let Some(content) = operation["requestBody"]["content"].as_object() else {
                continue;
            };
            for (media, body) in content {
                let schema = &body["schema"];
                assert!(
                    schema.is_object(),
                    "{method} {path}: the {media} body has no schema"
                );
                if media == "multipart/form-data" {
                    let name = schema["$ref"].as_str().unwrap().rsplit('/').next().unwrap();
                    let parts = &doc["components"]["schemas"][name]["properties"];
                    assert!(
                        parts.as_object().is_some_and(|p| !p.is_empty()),
                        "{method} {path}: multipart parts are not named"
                    );
                }
            }
        }
    }
    assert_eq!(seen["create_object"], "post /v1/objects");
    assert_eq!(seen["create_hand"], "post /v1/hands");
    assert_eq!(
        seen["get_job_grasp_picture"],
        "get /v1/jobs/{id}/grasps/{file}"
    );
    assert_eq!(seen["get_job_report"], "get /v1/jobs/{id}/report");
    assert_eq!(seen.len(), 22);
    let parts = &doc["components"]["schemas"]["HandUploadForm"];
    assert_eq!(parts["required"], serde_json::json!(["description"]));
    assert_eq!(doc["components"]["schemas"]["FileBody"]["format"], "binary");
}

/// The document passes `openapi-spec-validator` (PyPI) when it is installed; CI sets
/// `HOLDFAST_REQUIRE_OPENAPI_VALIDATOR=1` and installs it, so there a missing validator fails.
#[test]
fn the_document_passes_openapi_spec_validator() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("api/openapi.json");
    let required = std::env::var_os("HOLDFAST_REQUIRE_OPENAPI_VALIDATOR").is_some();
    let probe = std::process::Command::new("python3")
        .args(["-c", "import openapi_spec_validator"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            !required,
            "openapi-spec-validator is not installed (pip install openapi-spec-validator)"
        );
        eprintln!("note: openapi-spec-validator not installed; the document was not validated");
        return;
    }
    let out = std::process::Command::new("python3")
        .args(["-m", "openapi_spec_validator"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "openapi-spec-validator rejects api/openapi.json:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The request examples the document shows are requests the server takes: they read as its
/// own request types (unknown fields are refused there, so a stale example fails here).
#[test]
fn request_examples_are_valid_requests() {
    let doc: serde_json::Value = serde_json::from_str(&holdfast::service::openapi_json()).unwrap();
    let example = |schema: &str| doc["components"]["schemas"][schema]["example"].clone();
    let job: holdfast::jobs::request::JobRequest =
        serde_json::from_value(example("JobRequest")).expect("the JobRequest example reads");
    assert_eq!(job.hand, "three_finger");
    let quality: holdfast::service::routes::quality::QualityRequest =
        serde_json::from_value(example("QualityRequest"))
            .expect("the QualityRequest example reads");
    assert_eq!(quality.contacts.len(), 3);
}
