//! Breaks the online protocol (ONLINE.md) for the server's tests: it answers
//! every step rightly, and every `ESTIMATE` after the first step with the
//! vertices so far but the newest: an estimate that is no posterior.

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    let mut vertices: Vec<String> = Vec::new();
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut fields = line.split_ascii_whitespace();
        match fields.next() {
            Some(tag) if tag.starts_with("VERTEX") => vertices.push(line.clone()),
            Some("STEP") => writeln!(out, "DONE {}", fields.next().unwrap_or_default())?,
            Some("ESTIMATE") => {
                let kept = if vertices.len() > 1 { vertices.len() - 1 } else { vertices.len() };
                for v in &vertices[..kept] {
                    writeln!(out, "{v}")?;
                }
                writeln!(out, "END")?;
            }
            _ => continue,
        }
        out.flush()?;
    }
    Ok(())
}
