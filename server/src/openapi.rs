//! The OpenAPI 3 document: the root here, every operation from its handler's `#[utoipa::path]`.
//!
//! `server/openapi.json` in the repository is this document, pretty-printed; a test fails when
//! the two drift (`MPG_BLESS=1 cargo test -p mpg-server --test openapi` rewrites the file).

use std::sync::OnceLock;

use axum::http::header;
use axum::response::IntoResponse;
use utoipa::openapi::path::ParameterIn;
use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa::openapi::{RefOr, Response, ResponseBuilder, SecurityRequirement};
use utoipa::{Modify, OpenApi};

use crate::error::{ErrorBody, OipErrorBody};

/// Routes anyone may call, token or not (probes, scrapers, and this document).
pub(crate) const PUBLIC: [&str; 4] = [
    "/v2/health/live",
    "/v2/health/ready",
    "/metrics",
    "/openapi.json",
];

/// What `valid_name` accepts, as a JSON Schema pattern.
pub(crate) const NAME_PATTERN: &str = "^[A-Za-z0-9_-]{1,64}$";

#[derive(OpenApi)]
#[openapi(
    info(
        title = "MPG HTTP API",
        description = "Reward scoring through the Open Inference Protocol (KServe v2), reward \
model lifecycle, uploaded demonstration datasets and environment sessions. Every error is \
JSON, `{\"error\": {\"code\", \"message\"}}` on /v1 and the protocol's \
`{\"error\": \"<message>\"}` on /v2: 4xx for anything the client sent wrong, 5xx only for a \
fault of the server. See docs/HTTP.md.",
        license(name = "MIT OR Apache-2.0", identifier = "MIT OR Apache-2.0"),
    ),
    tags(
        (name = "health", description = "Liveness and readiness probes"),
        (name = "inference", description = "Open Inference Protocol (KServe v2) scoring"),
        (name = "models", description = "Reward models: create, pretrain, observe, update, checkpoint"),
        (name = "datasets", description = "Uploaded demonstration datasets"),
        (name = "envs", description = "Environment sessions"),
        (name = "operations", description = "Metrics and this document"),
    ),
    components(schemas(ErrorBody, OipErrorBody)),
)]
pub(crate) struct ApiDoc;

/// Adds what every operation shares (applied to the whole document once the routes are in), so no handler can forget it: the bearer requirement
/// (with its 401) off the public routes, 400/413 where a body is read, and 408/500 everywhere.
pub(crate) struct CommonResponses;

fn error_response(description: &str) -> RefOr<Response> {
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/json",
                utoipa::openapi::ContentBuilder::new()
                    .schema(Some(utoipa::openapi::Ref::from_schema_name("ErrorBody")))
                    .build(),
            )
            .build(),
    )
}

impl Modify for CommonResponses {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        api.components
            .get_or_insert_with(Default::default)
            .add_security_scheme(
                "bearer",
                SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)),
            );
        for (path, item) in api.paths.paths.iter_mut() {
            let public = PUBLIC.contains(&path.as_str());
            let ops = [
                &mut item.get,
                &mut item.post,
                &mut item.put,
                &mut item.delete,
                &mut item.patch,
            ];
            for op in ops.into_iter().flatten() {
                // Model and dataset names double as directory names (`valid_name`).
                for p in op.parameters.iter_mut().flatten() {
                    if let RefOr::T(p) = p
                        && p.name == "name"
                        && p.parameter_in == ParameterIn::Path
                    {
                        p.schema = Some(RefOr::T(Schema::Object(
                            ObjectBuilder::new()
                                .schema_type(Type::String)
                                .min_length(Some(1))
                                .max_length(Some(64))
                                .pattern(Some(NAME_PATTERN))
                                .build(),
                        )));
                    }
                }
                let r = &mut op.responses.responses;
                let mut add = |code: &str, what: &str| {
                    r.entry(code.to_string())
                        .or_insert_with(|| error_response(what));
                };
                if op.request_body.is_some() {
                    add(
                        "400",
                        "Malformed JSON, an unknown field, a bad value or shape",
                    );
                    add("413", "The body is larger than the limit");
                }
                if !public {
                    add(
                        "401",
                        "Missing or wrong bearer token (when the server has one)",
                    );
                    op.security = Some(vec![SecurityRequirement::new(
                        "bearer",
                        Vec::<String>::new(),
                    )]);
                }
                if path.contains('{') {
                    add(
                        "400",
                        "A path parameter that does not decode or is not valid",
                    );
                }
                if !matches!(path.as_str(), "/v2/health/live" | "/v2/health/ready") {
                    add(
                        "503",
                        "Every in-flight slot stayed taken past the wait allowed; retry",
                    );
                }
                add("408", "The request took longer than the limit");
                add("414", "The URI is longer than the limit (8 KiB)");
                add("431", "The headers are larger than the limit (32 KiB)");
                add("500", "A fault of the server (the body names no file)");
                if path.starts_with("/v2") {
                    // The protocol's error body: a string.
                    for resp in r.values_mut() {
                        if let RefOr::T(resp) = resp {
                            for c in resp.content.values_mut() {
                                if let RefOr::T(c) = c
                                    && matches!(&c.schema, Some(RefOr::Ref(x)) if x.ref_location.ends_with("/ErrorBody"))
                                {
                                    c.schema = Some(RefOr::Ref(
                                        utoipa::openapi::Ref::from_schema_name("OipErrorBody"),
                                    ));
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The document as served and committed: pretty JSON with a final newline.
pub fn openapi_json() -> &'static str {
    static DOC: OnceLock<String> = OnceLock::new();
    DOC.get_or_init(|| {
        // Serialising a tree of plain structs and maps cannot fail.
        let mut s = crate::openapi()
            .to_pretty_json()
            .unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"));
        s.push('\n');
        s
    })
}

/// This OpenAPI 3 document.
#[utoipa::path(get, path = "/openapi.json", tag = "operations",
    responses((status = 200, description = "The OpenAPI document of this server", content_type = "application/json")))]
pub(crate) async fn serve_doc() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "application/json")], openapi_json())
}
