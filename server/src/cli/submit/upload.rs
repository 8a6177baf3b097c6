//! The client's side of the API: requests, their errors, the upload, and the wait for the scores.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::cli::Failure;
use crate::http::views::{Accepted, DatasetResult};
use crate::model::Status;

/// An error and its causes, on one line.
pub(super) fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut source = e.source();
    while let Some(cause) = source {
        let text = cause.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        source = cause.source();
    }
    out
}

/// Turns a non-2xx answer into a failure with the server's own message: a 4xx
/// is the submitter's to fix (exit 2), anything else the server's (exit 1).
pub(super) async fn check(r: reqwest::Response, what: &str) -> Result<reqwest::Response, Failure> {
    let status = r.status();
    if status.is_success() {
        return Ok(r);
    }
    let body = r.text().await.unwrap_or_default();
    let message = serde_json::from_str::<Value>(&body)
        .ok()
        .and_then(|v| v["error"].as_str().map(str::to_owned))
        .unwrap_or_else(|| body.trim().chars().take(500).collect());
    let text = format!("{what}: the server answered {status}: {message}");
    if status.is_client_error() { Err(Failure::Input(text)) } else { Err(Failure::Internal(text)) }
}

pub(super) fn network(what: &str, e: &reqwest::Error) -> Failure {
    Failure::Internal(format!("{what}: {}", chain(e)))
}

/// GETs JSON; with a token, as its account (which sees its private submissions).
pub(super) async fn get_json(
    client: &reqwest::Client,
    url: &str,
    token: Option<&str>,
    what: &str,
) -> Result<Value, Failure> {
    let mut request = client.get(url).timeout(Duration::from_secs(60));
    if let Some(t) = token {
        request = request.bearer_auth(t.trim());
    }
    let r = request.send().await.map_err(|e| network(what, &e))?;
    check(r, what).await?.json().await.map_err(|e| network(what, &e))
}

/// Checks the token with a submission that has no parts, which the server
/// refuses without storing anything: 401 for a bad token, 400 otherwise. A
/// server refuses a bad token before it reads the body, so the real upload
/// would otherwise end in a broken pipe instead of the server's message (and
/// after the reference run).
pub(super) async fn probe_token(client: &reqwest::Client, base: &str, token: &str) -> Result<(), Failure> {
    let what = "checking the token";
    let r = client
        .post(format!("{base}/api/v1/submissions"))
        .bearer_auth(token.trim())
        .multipart(reqwest::multipart::Form::new())
        .timeout(Duration::from_secs(60))
        .send()
        .await
        .map_err(|e| network(what, &e))?;
    match r.status().as_u16() {
        401 | 403 => check(r, what).await.map(drop),
        _ => Ok(()),
    }
}

/// Posts the submission; returns its id and absolute status URL.
pub(super) async fn upload(
    client: &reqwest::Client,
    base: &str,
    token: &str,
    meta: Value,
    archive: Vec<u8>,
    file_name: &str,
) -> Result<(i64, String), Failure> {
    let what = "uploading the submission";
    let bar = spinner(format!("uploading {} KiB ...", archive.len().div_ceil(1024)));
    let part = |e: reqwest::Error| Failure::Internal(format!("{what}: {}", chain(&e)));
    let form = reqwest::multipart::Form::new()
        .part("meta", reqwest::multipart::Part::text(meta.to_string()).mime_str("application/json").map_err(part)?)
        .part(
            "archive",
            reqwest::multipart::Part::bytes(archive)
                .file_name(file_name.to_owned())
                .mime_str(if file_name.ends_with(".wasm") { "application/wasm" } else { "application/zip" })
                .map_err(part)?,
        );
    let sent = client
        .post(format!("{base}/api/v1/submissions"))
        .bearer_auth(token.trim())
        .multipart(form)
        .timeout(Duration::from_secs(3600))
        .send()
        .await;
    bar.finish_and_clear();
    let sent = sent.map_err(|e| {
        Failure::Internal(format!(
            "{what}: {} (a server may close the connection before reading an archive over its upload limit)",
            chain(&e)
        ))
    })?;
    let r = check(sent, what).await?;
    let v: Value = r.json().await.map_err(|e| network(what, &e))?;
    let accepted: Accepted = typed(v, what)?;
    for notice in &accepted.notices {
        eprintln!("note: {notice}");
    }
    let status_url = match accepted.status_url {
        u if u.starts_with("http://") || u.starts_with("https://") => u,
        u => format!("{base}{u}"),
    };
    Ok((accepted.id, status_url))
}

pub(super) fn spinner(message: String) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(message);
    bar.enable_steady_tick(Duration::from_millis(120));
    bar
}

/// Polls the status URL until the submission is done or failed.
pub(super) async fn wait(
    client: &reqwest::Client,
    url: &str,
    token: &str,
    id: i64,
    datasets: usize,
    timeout: Duration,
) -> Result<Value, Failure> {
    let bar = indicatif::ProgressBar::new(datasets as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:20}] {pos}/{len} datasets scored, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.enable_steady_tick(Duration::from_millis(120));
    let what = format!("polling submission {id}");
    let start = Instant::now();
    let mut errors = 0;
    let mut pause = Duration::from_millis(200);
    let result = loop {
        match get_json(client, url, Some(token), &what).await {
            Ok(v) => {
                errors = 0;
                bar.set_message(format!("submission {id}: {}", v["status"].as_str().unwrap_or("?")));
                bar.set_position(v["results"].as_array().map_or(0, Vec::len) as u64);
                if serde_json::from_value::<Status>(v["status"].clone()).is_ok_and(Status::finished) {
                    break Ok(v);
                }
            }
            Err(e @ Failure::Input(_)) => break Err(e),
            // A server restarting or a network hiccup: try again a few times.
            Err(e) => {
                errors += 1;
                if errors >= 5 {
                    break Err(e);
                }
            }
        }
        if start.elapsed() >= timeout {
            break Err(Failure::Internal(format!(
                "submission {id} was not scored within {} s; it stays queued on the server: see {url}",
                timeout.as_secs_f64()
            )));
        }
        tokio::time::sleep(pause.min(timeout.saturating_sub(start.elapsed()))).await;
        pause = (pause * 3 / 2).min(Duration::from_secs(2));
    };
    bar.finish_and_clear();
    result
}

/// An answer of the API as the type the server answers with: a field
/// renamed or missing is an error that says so, not a blank.
pub(super) fn typed<T: serde::de::DeserializeOwned>(v: Value, what: &str) -> Result<T, Failure> {
    serde_json::from_value(v).map_err(|e| Failure::Internal(format!("{what}: the server's answer does not read: {e}")))
}

pub(super) fn number(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::Bool(b) => if *b { "yes" } else { "no" }.into(),
        Value::Number(n) => match n.as_f64() {
            Some(x) if x == 0.0 || (1e-3..1e7).contains(&x.abs()) => format!("{x:.6}"),
            Some(x) => format!("{x:.4e}"),
            None => n.to_string(),
        },
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The per-dataset scores, one row per dataset.
pub(super) fn scores_table(results: &[DatasetResult]) -> String {
    const COLUMNS: [&str; 9] =
        ["dataset", "chi2", "chi2_truth", "chi2_ratio", "chi2_optimum", "mse_xy", "mse_theta", "solved", "seconds"];
    let cell = |r: &DatasetResult, c: &str| match c {
        "dataset" => r.dataset.clone(),
        "solved" => number(&json!(r.solved)),
        "seconds" => number(&json!(r.seconds)),
        score => number(r.scores.get(score).unwrap_or(&Value::Null)),
    };
    let rows: Vec<Vec<String>> = results.iter().map(|r| COLUMNS.iter().map(|c| cell(r, c)).collect()).collect();
    let widths: Vec<usize> = COLUMNS
        .iter()
        .enumerate()
        .map(|(i, c)| rows.iter().map(|r| r[i].len()).chain([c.len()]).max().unwrap_or(0))
        .collect();
    let line = |cells: Vec<&str>| -> String {
        let mut out = String::new();
        for (i, (cell, w)) in cells.iter().zip(&widths).enumerate() {
            if i == 0 {
                out.push_str(&format!("{cell:<w$}"));
            } else {
                out.push_str(&format!("  {cell:>w$}"));
            }
        }
        out.trim_end().to_owned() + "\n"
    };
    let mut out = line(COLUMNS.to_vec());
    for r in &rows {
        out.push_str(&line(r.iter().map(String::as_str).collect()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_a_row_per_dataset() {
        let row = json!({"dataset": "a", "chi2": 12.5, "chi2_truth": 13.0, "chi2_ratio": 0.96, "chi2_optimum": 12.5,
             "mse_xy": 1.5e-5, "mse_theta": 0.0, "solved": true, "seconds": null, "trace": [], "steps": null});
        let t = scores_table(&[serde_json::from_value(row).unwrap()]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with("dataset"));
        assert!(lines[1].starts_with("a ") && lines[1].contains("1.5000e-5") && lines[1].contains("yes"), "{t}");
        assert!(lines[1].ends_with('-'));
    }
}
