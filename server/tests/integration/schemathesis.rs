//! The API keeps its own contract: Schemathesis, run against a real server
//! from /api/v1/openapi.json with an admin's token, finds no failure of any
//! of its checks (`--checks all`) in the coverage, fuzzing and stateful
//! phases, and no 5xx. Bounded: a fixed number of examples per operation
//! and a fixed seed. Skips with a message where Schemathesis is not
//! installed (`.ci/run` installs it from PyPI).

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn schemathesis_finds_nothing_to_report() {
    if Command::new("schemathesis").arg("--version").output().is_err() {
        eprintln!("skipping: schemathesis is not installed (python3 -m pip install schemathesis)");
        return;
    }
    let s = common::start().await;
    // An admin's token reaches every operation, the admin routes too. It is
    // not token 1: the fuzzer revokes the small ids it tries (DELETE
    // /api/v1/tokens/{id}), and its own token should outlive them.
    for _ in 0..300 {
        common::token_for(&s, "bystander").await;
    }
    let token = common::token_for(&s, "fuzzer").await;
    mapbench::db::set_admin(&s.db, "fuzzer", true).await.unwrap();
    // Some data for the operations that read it: submissions 1 to 3.
    let c = reqwest::Client::new();
    for k in 0..3 {
        let meta = serde_json::json!({ "suite": "solo", "method": format!("seed {k}") });
        let posterior = s.file("solo-a").solved().into_bytes();
        let r = common::post_submission(&c, &s, Some(&token), meta, posterior, "solo-a.g2o").await;
        assert_eq!(r.status(), 202);
    }
    let report = s.dir.path().join("schemathesis");
    // Revoking tokens is tested on its own, last: the fuzzer would revoke its
    // own token (the stateful phase finds its id in GET /api/v1/tokens).
    for only in [None, Some("revoke_token")] {
        run(&s, &token, &report, only).await;
    }
    s.stop().await;
}

async fn run(s: &common::TestServer, token: &str, report: &std::path::Path, only: Option<&str>) {
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/integration/schemathesis.toml");
    let mut args = vec![
        "--config-file".to_owned(),
        config.display().to_string(),
        "run".to_owned(),
        s.url("/api/v1/openapi.json"),
        "--checks".into(),
        "all".into(),
        "--phases".into(),
        // Alone, the revocation has no links to follow.
        if only.is_some() { "coverage,fuzzing" } else { "coverage,fuzzing,stateful" }.into(),
        "--header".into(),
        format!("Authorization: Bearer {token}"),
        "--max-examples".into(),
        "30".into(),
        "--seed".into(),
        "17".into(),
        // One worker: hypothesis's source inspection is not thread-safe on every Python.
        "--workers".into(),
        "1".into(),
        "--request-timeout".into(),
        "20".into(),
        "--no-shrink".into(),
        "--report".into(),
        "junit".into(),
        "--report-dir".into(),
        report.display().to_string(),
    ];
    match only {
        Some(op) => args.extend(["--include-operation-id".to_owned(), op.to_owned()]),
        None => args.extend(["--exclude-operation-id".to_owned(), "revoke_token".to_owned()]),
    }
    let out = tokio::process::Command::new("schemathesis")
        .args(&args)
        // Its cache (.schemathesis/) goes to the test's folder, not the checkout.
        .current_dir(report.parent().unwrap_or(report))
        .env("SCHEMATHESIS_HOOKS", "")
        .env("NO_COLOR", "1")
        .output()
        .await
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "schemathesis found failures:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    println!("{stdout}");
}
