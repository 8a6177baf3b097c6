//! The OpenAPI document at /api/v1/openapi.json, against a real server: it is
//! a valid OpenAPI document (checked by openapi-spec-validator where Python has
//! it), it documents every route of the API, and real answers of every kind
//! match the schemas it gives for them, with no key it does not declare.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::process::Command;

use common::{TestServer, post_submission, wait_scored, zip_of};
use reqwest::StatusCode;
use serde_json::{Value, json};

async fn document(c: &reqwest::Client, s: &TestServer) -> Value {
    let r = c.get(s.url("/api/v1/openapi.json")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    r.json().await.unwrap()
}

/// Every object schema that lists its properties gets `additionalProperties:
/// false` (unless it says otherwise or merges others with allOf), so that an
/// answer with an undeclared key fails.
fn closed(schema: &mut Value) {
    match schema {
        Value::Object(m) => {
            if m.contains_key("properties") && !m.contains_key("additionalProperties") && !m.contains_key("allOf") {
                m.insert("additionalProperties".into(), Value::Bool(false));
            }
            m.values_mut().for_each(closed);
        }
        Value::Array(a) => a.iter_mut().for_each(closed),
        _ => {}
    }
}

/// Checks `answer` against the document's schema `name`.
fn check(doc: &Value, name: &str, answer: &Value) {
    let mut components = doc["components"].clone();
    closed(&mut components);
    let schema = json!({ "$ref": format!("#/components/schemas/{name}"), "components": components });
    let validator = jsonschema::validator_for(&schema).unwrap_or_else(|e| panic!("schema {name}: {e}"));
    let errors: Vec<String> =
        validator.iter_errors(answer).map(|e| format!("{} at {}", e, e.instance_path())).collect();
    assert!(errors.is_empty(), "the answer does not match {name}:\n{}\n{answer:#}", errors.join("\n"));
}

/// The plain `.route("...")` registrations in the API's files, read from
/// their source: every other route is registered with utoipa-axum's
/// `routes!`, which documents it.
fn undocumented_routes() -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/http/api");
    let mut routes = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let source = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        routes.extend(source.split(".route(\"").skip(1).filter_map(|rest| rest.split('"').next()).map(str::to_owned));
    }
    routes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_document_is_valid_and_covers_every_route() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let doc = document(&c, &s).await;
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{}", doc["openapi"]);
    // The one route the document leaves out: /healthz, /api/v1/healthz's alias.
    assert_eq!(undocumented_routes(), ["/healthz"], "a route of src/http/api/ is not registered with routes!");
    // Each documented operation is routed: no answer is the router's own
    // 404 (no route) or 405 (no such method on the route).
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 20, "{:?}", paths.keys().collect::<Vec<_>>());
    for (path, item) in paths {
        let url = path.replace("{slug}", "no-such-suite").replace("{id}", "999999");
        for method in item.as_object().unwrap().keys() {
            let method = reqwest::Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            let r = c.request(method.clone(), s.url(&url)).send().await.unwrap();
            let status = r.status();
            let body = r.text().await.unwrap();
            assert_ne!(status, StatusCode::METHOD_NOT_ALLOWED, "{method} {path} is documented, not routed");
            assert!(
                !body.contains("there is no API route") && !body.contains("there is no such page"),
                "{method} {path} is documented, not routed: {status} {body}"
            );
        }
    }
    assert!(doc["components"]["securitySchemes"]["token"]["scheme"] == "bearer");

    // The document itself, checked by an OpenAPI validator.
    let file = s.dir.path().join("openapi.json");
    std::fs::write(&file, serde_json::to_vec(&doc).unwrap()).unwrap();
    let check =
        "import json, sys\nfrom openapi_spec_validator import validate\nvalidate(json.load(open(sys.argv[1])))\n";
    match Command::new("python3").args(["-c", check]).arg(&file).output() {
        Ok(out) if out.status.success() => {}
        Ok(out) if String::from_utf8_lossy(&out.stderr).contains("No module named 'openapi_spec_validator'") => {
            eprintln!("skipping the validator: pip install openapi-spec-validator (.ci/run does)");
        }
        Ok(out) => panic!("openapi-spec-validator refuses the document:\n{}", String::from_utf8_lossy(&out.stderr)),
        Err(e) => eprintln!("skipping the validator: no python3 ({e})"),
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_answers_match_their_schemas() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let doc = document(&c, &s).await;
    let get = |path: &str, token: Option<&str>| {
        let mut r = c.get(s.url(path));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        async move {
            let r = r.send().await.unwrap();
            (r.status(), r.json::<Value>().await.unwrap())
        }
    };

    // A scored submission with a convergence trace and per-step timings.
    let mut files: Vec<(String, Vec<u8>)> = Vec::new();
    for d in ["tiny-a", "tiny-b"] {
        let solved = s.file(d).solved();
        files.push((format!("{d}.g2o"), solved.clone().into_bytes()));
        files.push((format!("{d}.steps.csv"), b"step,seconds\n1,0.001\n2,0.003\n".to_vec()));
        files.push((format!("{d}.trace.csv"), b"seconds,file\n0.5,final.g2o\n".to_vec()));
        files.push((format!("{d}.trace/final.g2o"), solved.into_bytes()));
    }
    let meta =
        json!({"suite": "tiny-2d", "method": "Schema GN", "hardware": {"cpu": "test"}, "parameters": "defaults"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let accepted: Value = r.json().await.unwrap();
    check(&doc, "Accepted", &accepted);
    let id = accepted["id"].as_i64().unwrap();
    let scored = wait_scored(&c, &s, id).await;
    assert_eq!(scored["status"], "done", "{scored}");
    assert!(scored["results"][0]["steps"].is_object() && !scored["results"][0]["trace"].as_array().unwrap().is_empty());
    check(&doc, "SubmissionView", &scored);

    for (path, token, schema) in [
        ("/api/v1/healthz", None, "Health"),
        ("/api/v1/suites", None, "Suites"),
        ("/api/v1/suites/tiny-2d", None, "SuiteView"),
        ("/api/v1/suites/tiny-2d/leaderboard", None, "LeaderboardView"),
        ("/api/v1/suites/tiny-2d/leaderboard?metric=seconds", Some(s.token.as_str()), "LeaderboardView"),
        ("/api/v1/datasets/tiny-a", None, "DatasetView"),
        ("/api/v1/datasets/tiny-b", None, "DatasetView"),
        ("/api/v1/tokens", Some(s.token.as_str()), "Tokens"),
        ("/api/v1/submissions?mine=true", Some(s.token.as_str()), "OwnSubmissions"),
        ("/readyz", None, "Ready"),
    ] {
        let (status, answer) = get(path, token).await;
        assert_eq!(status, StatusCode::OK, "{path}: {answer}");
        check(&doc, schema, &answer);
    }
    let (_, board) = get("/api/v1/suites/tiny-2d/leaderboard", None).await;
    let method_id = board["rows"].as_array().unwrap().iter().find_map(|r| r["method_id"].as_i64()).unwrap();
    let (status, method) = get(&format!("/api/v1/methods/{method_id}"), None).await;
    assert_eq!(status, StatusCode::OK);
    check(&doc, "MethodView", &method);

    // The robustness suite's board has its curves.
    let (status, suites) = get("/api/v1/suites", None).await;
    assert_eq!(status, StatusCode::OK);
    for suite in suites["suites"].as_array().unwrap() {
        let slug = suite["slug"].as_str().unwrap();
        let (_, board) = get(&format!("/api/v1/suites/{slug}/leaderboard"), None).await;
        check(&doc, "LeaderboardView", &board);
    }

    // Writes and their answers.
    let r =
        c.post(s.url("/api/v1/tokens")).bearer_auth(&s.token).json(&json!({"label": "schema"})).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    check(&doc, "NewTokenView", &r.json().await.unwrap());
    let r = c.post(s.url(&format!("/api/v1/submissions/{id}/withdraw"))).bearer_auth(&s.token).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    check(&doc, "Publication", &r.json().await.unwrap());

    // Errors.
    for (path, status) in [
        ("/api/v1/submissions/999", StatusCode::NOT_FOUND),
        ("/api/v1/suites/none", StatusCode::NOT_FOUND),
        ("/api/v1/suites/tiny-2d/leaderboard?metric=nope", StatusCode::BAD_REQUEST),
        ("/api/v1/tokens", StatusCode::UNAUTHORIZED),
    ] {
        let (got, answer) = get(path, None).await;
        assert_eq!(got, status, "{path}");
        check(&doc, "ErrorBody", &answer);
    }
    s.stop().await;
}
