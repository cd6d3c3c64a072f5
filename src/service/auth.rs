//! Who is asking. With `serve --auth-tokens FILE` every route but `/healthz` and `/readyz`
//! needs `Authorization: Bearer <token>`, and the token names the caller's tenant: uploads and
//! jobs belong to the tenant that made them and are invisible to every other (built-ins are
//! everyone's). The file holds one line per token, the tenant's name, a space, and the
//! token's SHA-256 in hex, so it holds no secret; a tenant may have several tokens.
//!
//! Without tokens the server is one tenant ([`Tenant::anonymous`]) and listens on loopback
//! only, unless `--insecure-no-auth` opens it to the network. On loopback it also answers only
//! requests whose `Host` is a loopback name: a web page cannot reach it by pointing a domain
//! of its own at 127.0.0.1 (DNS rebinding), since the browser then sends that domain.

use std::collections::HashMap;
use std::net::IpAddr;
use std::path::Path;

use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use crate::error::{ErrorKind, HoldfastError, Result};

use super::SharedState;
use super::problem::Problem;

/// Longest tenant name (bytes).
pub const MAX_TENANT_NAME: usize = 64;

/// The tenant a request acts for: its uploads and jobs are the only ones it sees.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Tenant(pub String);

impl Tenant {
    /// The one tenant of a server without tokens (the empty name).
    pub fn anonymous() -> Tenant {
        Tenant(String::new())
    }

    /// The name as stored.
    pub fn name(&self) -> &str {
        &self.0
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Tenant {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(
        parts: &mut Parts,
        _: &S,
    ) -> std::result::Result<Self, Self::Rejection> {
        // [`authenticate`] runs before every handler and inserts it; a router without that
        // layer (unit tests of one handler) acts for the anonymous tenant.
        Ok(parts
            .extensions
            .get::<Tenant>()
            .cloned()
            .unwrap_or_else(Tenant::anonymous))
    }
}

/// The tokens of `--auth-tokens`: tenant by the SHA-256 of the token.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tokens {
    tenants_by_hash: HashMap<[u8; 32], String>,
}

fn token_file_error(file: &Path, line: usize, message: impl std::fmt::Display) -> HoldfastError {
    HoldfastError::new(
        ErrorKind::InvalidArgument,
        format!("line {line}: {message}"),
    )
    .in_file(file)
}

fn parse_hash(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut hash = [0u8; 32];
    for (i, byte) in hash.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(hash)
}

impl Tokens {
    /// Parses a token file's `text` (`file` names it in errors): lines `TENANT SHA256HEX`;
    /// blank lines and lines starting with `#` are skipped. Tenant names are 1 to
    /// [`MAX_TENANT_NAME`] characters of `A-Z a-z 0-9 . _ -`.
    pub fn parse(text: &str, file: &Path) -> Result<Tokens> {
        let mut tenants_by_hash = HashMap::new();
        for (index, line) in text.lines().enumerate() {
            let number = index + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut fields = line.split_whitespace();
            let (Some(tenant), Some(hex), None) = (fields.next(), fields.next(), fields.next())
            else {
                return Err(token_file_error(
                    file,
                    number,
                    "expected 'TENANT SHA256HEX' (the tenant's name, a space, the token's \
                     SHA-256 in hex)",
                ));
            };
            let valid_name = tenant.len() <= MAX_TENANT_NAME
                && tenant
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b));
            if !valid_name {
                return Err(token_file_error(
                    file,
                    number,
                    format!(
                        "tenant name '{tenant}' must be 1 to {MAX_TENANT_NAME} characters of \
                         A-Z, a-z, 0-9, '.', '_' and '-'"
                    ),
                ));
            }
            let hash = parse_hash(hex).ok_or_else(|| {
                token_file_error(
                    file,
                    number,
                    "the second field must be a SHA-256 in hex (64 hex digits), e.g. the \
                     output of `printf %s TOKEN | sha256sum`",
                )
            })?;
            if let Some(other) = tenants_by_hash.insert(hash, tenant.to_string()) {
                return Err(token_file_error(
                    file,
                    number,
                    format!("this token hash is already given to tenant '{other}'"),
                ));
            }
        }
        if tenants_by_hash.is_empty() {
            return Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                "the token file lists no token; every request would be refused",
            )
            .in_file(file));
        }
        Ok(Tokens { tenants_by_hash })
    }

    /// Reads and parses the token file at `path`.
    pub fn load(path: &Path) -> Result<Tokens> {
        let text = std::fs::read_to_string(path).map_err(|e| HoldfastError::io(path, &e))?;
        Tokens::parse(&text, path)
    }

    /// The tenant whose token this is. Only the token's hash is compared, so the time the
    /// lookup takes tells nothing that helps guess a token.
    pub fn tenant_of(&self, token: &str) -> Option<Tenant> {
        let hash: [u8; 32] = Sha256::digest(token.as_bytes()).into();
        self.tenants_by_hash.get(&hash).cloned().map(Tenant)
    }

    /// Number of tokens.
    pub fn len(&self) -> usize {
        self.tenants_by_hash.len()
    }

    /// Whether there are none (never true for a parsed file).
    pub fn is_empty(&self) -> bool {
        self.tenants_by_hash.is_empty()
    }
}

/// Who may use the service.
#[derive(Debug, Clone, PartialEq)]
pub enum Access {
    /// Bearer tokens, each naming a tenant.
    Tokens(Tokens),
    /// No tokens: one tenant, loopback only, loopback `Host` names only.
    Loopback,
    /// No tokens, any address (`--insecure-no-auth`): one tenant, anyone who reaches it.
    Open,
}

impl Access {
    /// Refuses to listen on `ip` without tokens unless it is loopback or the access is
    /// explicitly [`Access::Open`].
    pub fn check_address(&self, ip: IpAddr) -> Result<()> {
        match self {
            Access::Loopback if !ip.is_loopback() => Err(HoldfastError::new(
                ErrorKind::InvalidArgument,
                format!(
                    "refusing to listen on {ip} without authentication: give --auth-tokens FILE \
                     (lines 'TENANT SHA256-OF-TOKEN'), or --insecure-no-auth to let anyone who \
                     reaches this address use the service as one tenant"
                ),
            )),
            _ => Ok(()),
        }
    }

    /// What the service says about its access when it starts.
    pub fn describe(&self) -> String {
        match self {
            Access::Tokens(tokens) => format!(
                "bearer tokens required ({} token(s)); uploads and jobs are per tenant",
                tokens.len()
            ),
            Access::Loopback => "no authentication (no --auth-tokens): loopback clients only, \
                 one tenant"
                .to_string(),
            Access::Open => "no authentication (--insecure-no-auth): anyone who reaches the \
                 address can upload, submit, read and cancel, as one tenant"
                .to_string(),
        }
    }
}

/// Whether `host` (a `Host` header: a name or address with an optional port) is a loopback
/// name.
fn is_loopback_host(host: &str) -> bool {
    let name = if let Some(bracketed) = host.strip_prefix('[') {
        bracketed.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(name, _)| name)
    };
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    name == "localhost"
        || name.ends_with(".localhost")
        || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

fn unauthorized(detail: &str, error: Option<&str>) -> Response {
    let challenge = match error {
        Some(e) => format!("Bearer realm=\"holdfast\", error=\"{e}\""),
        None => "Bearer realm=\"holdfast\"".to_string(),
    };
    let mut response = Problem::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        "authentication required",
        detail,
    )
    .into_response();
    if let Ok(value) = HeaderValue::from_str(&challenge) {
        response
            .headers_mut()
            .insert(header::WWW_AUTHENTICATE, value);
    }
    response
}

/// Routes that answer without a token (probes of orchestrators, the Docker HEALTHCHECK).
const OPEN_ROUTES: [&str; 2] = ["/healthz", "/readyz"];

/// Middleware: finds the request's tenant (or refuses it) and stores it in the request's
/// extensions for the [`Tenant`] extractor.
pub async fn authenticate(
    State(state): State<SharedState>,
    mut request: Request,
    next: Next,
) -> Response {
    let tenant = match &state.access {
        Access::Tokens(tokens) => {
            if OPEN_ROUTES.contains(&request.uri().path()) {
                Tenant::anonymous()
            } else {
                let Some(value) = request.headers().get(header::AUTHORIZATION) else {
                    return unauthorized("this route needs an 'Authorization: Bearer' token", None);
                };
                let token = value.to_str().ok().and_then(|v| {
                    let (scheme, token) = v.trim().split_once(' ')?;
                    scheme
                        .eq_ignore_ascii_case("bearer")
                        .then(|| token.trim().to_string())
                });
                let Some(token) = token else {
                    return unauthorized(
                        "the Authorization header must be 'Bearer <token>'",
                        Some("invalid_request"),
                    );
                };
                match tokens.tenant_of(&token) {
                    Some(tenant) => tenant,
                    None => return unauthorized("unknown token", Some("invalid_token")),
                }
            }
        }
        Access::Loopback => {
            let host = request
                .headers()
                .get(header::HOST)
                .and_then(|h| h.to_str().ok())
                .or_else(|| request.uri().host())
                .unwrap_or("");
            if !is_loopback_host(host) {
                return Problem::new(
                    StatusCode::FORBIDDEN,
                    "forbidden_host",
                    "host not allowed",
                    "without --auth-tokens the service answers only requests addressed to a \
                     loopback name (localhost, 127.0.0.1, [::1])",
                )
                .into_response();
            }
            Tenant::anonymous()
        }
        Access::Open => Tenant::anonymous(),
    };
    request.extensions_mut().insert(tenant);
    next.run(request).await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sha256_hex(token: &str) -> String {
        Sha256::digest(token.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    #[test]
    fn a_token_maps_to_its_tenant_by_its_hash_only() {
        let text = format!(
            "# lab tokens\n\nlab-a {}\nlab-b {}\nlab-a {}\n",
            sha256_hex("secret-a"),
            sha256_hex("secret-b"),
            sha256_hex("second-a").to_uppercase()
        );
        let tokens = Tokens::parse(&text, Path::new("tokens")).unwrap();
        assert_eq!(tokens.len(), 3);
        assert_eq!(tokens.tenant_of("secret-a"), Some(Tenant("lab-a".into())));
        assert_eq!(tokens.tenant_of("second-a"), Some(Tenant("lab-a".into())));
        assert_eq!(tokens.tenant_of("secret-b"), Some(Tenant("lab-b".into())));
        assert_eq!(tokens.tenant_of("secret-c"), None);
        // The hash itself is not a token.
        assert_eq!(tokens.tenant_of(&sha256_hex("secret-a")), None);
    }

    #[test]
    fn a_bad_token_file_names_the_file_and_line() {
        let hash = sha256_hex("t");
        for (text, expected) in [
            (format!("lab {hash}\nonly-a-name\n"), "line 2: expected"),
            (format!("lab {hash} extra\n"), "line 1: expected"),
            ("lab 1234\n".to_string(), "line 1: the second field"),
            (format!("a/b {hash}\n"), "line 1: tenant name 'a/b'"),
            (format!("a {hash}\nb {hash}\n"), "line 2: this token hash"),
            ("# nothing\n".to_string(), "lists no token"),
        ] {
            let e = Tokens::parse(&text, Path::new("/etc/holdfast/tokens")).unwrap_err();
            assert!(e.message.contains(expected), "{text:?}: {}", e.message);
            assert_eq!(e.file.as_deref(), Some(Path::new("/etc/holdfast/tokens")));
        }
    }

    #[test]
    fn loopback_hosts_are_told_apart_from_other_names() {
        for host in [
            "localhost",
            "localhost:8080",
            "127.0.0.1:8080",
            "127.8.9.1",
            "[::1]:8080",
            "[::1]",
            "api.localhost:80",
            "LOCALHOST.",
        ] {
            assert!(is_loopback_host(host), "{host}");
        }
        for host in [
            "",
            "evil.example:8080",
            "127.0.0.1.evil.example",
            "localhost.evil.example",
            "10.0.0.1:8080",
            "[2001:db8::1]:80",
        ] {
            assert!(!is_loopback_host(host), "{host}");
        }
    }

    #[test]
    fn without_tokens_only_loopback_addresses_are_served_unless_opened() {
        let any: IpAddr = "0.0.0.0".parse().unwrap();
        let loopback: IpAddr = "127.0.0.1".parse().unwrap();
        assert!(Access::Loopback.check_address(loopback).is_ok());
        let e = Access::Loopback.check_address(any).unwrap_err();
        assert!(e.message.contains("--insecure-no-auth"), "{}", e.message);
        assert!(Access::Open.check_address(any).is_ok());
        assert!(Access::Tokens(Tokens::default()).check_address(any).is_ok());
    }
}
