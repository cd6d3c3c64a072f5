//! The checked-in `api/openapi.json` is the document the code generates.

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
