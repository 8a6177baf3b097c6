//! `mapbench fetch`: every problem of a suite into a folder, from the
//! server's one zip (`GET /api/v1/suites/{slug}/problems`), each checked
//! against the manifest's SHA-256 before it is written.

use std::path::PathBuf;
use std::time::Duration;

use sha2::{Digest, Sha256};

use super::upload::{check, network};
use crate::cli::Failure;

#[derive(Debug, clap::Args)]
pub struct FetchArgs {
    /// The suite whose problems to fetch.
    suite: String,
    /// The folder to write `<dataset>.g2o` and `manifest.json` into (made when missing).
    dir: PathBuf,
    /// The server's base URL, e.g. http://127.0.0.1:8080.
    #[arg(long, env = "MAPBENCH_SERVER")]
    server: String,
    /// An API token: a challenge participant's instances are theirs only.
    #[arg(long, env = "MAPBENCH_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Overwrite files that are already in the folder.
    #[arg(long)]
    force: bool,
    /// The library whose residuals the information matrices are for: g2o
    /// (what is scored) or gtsam (for GTSAM's readG2o; /docs/metrics says why).
    #[arg(long, default_value = "g2o", value_parser = ["g2o", "gtsam"])]
    convention: String,
}

pub fn fetch(a: FetchArgs) -> Result<(), Failure> {
    let base = super::http_base(&a.server)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Internal(format!("starting the client: {e}")))?;
    let what = format!("fetching the problems of suite '{}'", a.suite);
    let bytes = rt.block_on(async {
        let client = reqwest::Client::new();
        let mut request = client
            .get(format!("{base}/api/v1/suites/{}/problems?convention={}", a.suite, a.convention))
            .timeout(Duration::from_secs(600));
        if let Some(t) = a.token.as_deref().filter(|t| !t.trim().is_empty()) {
            request = request.bearer_auth(t.trim());
        }
        let r = request.send().await.map_err(|e| network(&what, &e))?;
        check(r, &what).await?.bytes().await.map_err(|e| network(&what, &e))
    })?;
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| Failure::Internal(format!("{what}: the answer is not a zip: {e}")))?;
    let manifest: serde_json::Value = {
        let file = zip
            .by_name("manifest.json")
            .map_err(|e| Failure::Internal(format!("{what}: the zip has no manifest.json: {e}")))?;
        serde_json::from_reader(file).map_err(|e| Failure::Internal(format!("{what}: manifest.json: {e}")))?
    };
    let datasets = manifest["datasets"].as_array().cloned().unwrap_or_default();
    std::fs::create_dir_all(&a.dir).map_err(|e| Failure::Input(format!("{}: {e}", a.dir.display())))?;
    let mut written = Vec::new();
    for d in &datasets {
        let (Some(name), Some(sha256)) = (d["problem"].as_str(), d["sha256"].as_str()) else {
            return Err(Failure::Internal(format!("{what}: a manifest entry without a problem or a sha256: {d}")));
        };
        // The manifest's names are the server's datasets' slugs: a plain file name, nothing else.
        if name.contains(['/', '\\']) || name.starts_with('.') {
            return Err(Failure::Internal(format!("{what}: the manifest names '{name}', not a plain file name")));
        }
        let mut content = Vec::new();
        let mut file =
            zip.by_name(name).map_err(|e| Failure::Internal(format!("{what}: the zip has no {name}: {e}")))?;
        std::io::Read::read_to_end(&mut file, &mut content)
            .map_err(|e| Failure::Internal(format!("{what}: reading {name}: {e}")))?;
        if hex::encode(Sha256::digest(&content)) != sha256 {
            return Err(Failure::Internal(format!("{what}: {name} does not match its SHA-256 in the manifest")));
        }
        let path = a.dir.join(name);
        if path.exists() && !a.force {
            return Err(Failure::Input(format!("{}: already there (--force overwrites)", path.display())));
        }
        std::fs::write(&path, &content).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
        written.push(format!("{name} ({} bytes)", content.len()));
    }
    let manifest_path = a.dir.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).unwrap_or_default();
    std::fs::write(&manifest_path, text).map_err(|e| Failure::Input(format!("{}: {e}", manifest_path.display())))?;
    eprintln!(
        "fetched {} problem(s) of suite '{}' into {}: {}",
        written.len(),
        a.suite,
        a.dir.display(),
        written.join(", ")
    );
    eprintln!("write one <dataset>.g2o posterior for each (manifest.json names them), then: mapbench submit");
    Ok(())
}
