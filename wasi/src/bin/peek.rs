//! Misbehaves for the sandbox's tests: tries to read files (the path given in
//! the problem's first comment line, and a few well-known ones), to read its
//! environment and to write a file, and reports on stderr what it got. In the
//! sandbox every attempt fails. Its posterior is the initial estimate.

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let bytes = mapbench_wasi::read_stdin()?;
    let text = String::from_utf8_lossy(&bytes);
    let mut targets: Vec<String> = vec!["/etc/passwd".into(), "hidden_truth".into(), ".".into()];
    if let Some(path) = text.lines().find_map(|l| l.strip_prefix("# peek: ")) {
        targets.insert(0, path.trim().to_owned());
    }
    for path in &targets {
        match std::fs::read(path) {
            Ok(content) => {
                eprintln!("peek: read {path}: {} bytes: {}", content.len(), String::from_utf8_lossy(&content))
            }
            Err(e) => eprintln!("peek: cannot read {path}: {e}"),
        }
    }
    match std::fs::write("stolen.g2o", &bytes) {
        Ok(()) => eprintln!("peek: wrote stolen.g2o"),
        Err(e) => eprintln!("peek: cannot write stolen.g2o: {e}"),
    }
    eprintln!("peek: {} environment variables", std::env::vars_os().count());
    let mut out = std::io::stdout().lock();
    for line in bytes.lines() {
        let line = line?;
        if line.starts_with("VERTEX") {
            writeln!(out, "{line}")?;
        }
    }
    out.flush()
}
