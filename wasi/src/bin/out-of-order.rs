//! Breaks the online protocol (ONLINE.md) for the sandbox's tests: it
//! answers step 0 rightly and every later step k with `DONE k+1`, and every
//! `ESTIMATE` with a line that is no vertex.

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut fields = line.split_ascii_whitespace();
        match fields.next() {
            Some("STEP") => {
                let k: usize = fields.next().and_then(|f| f.parse().ok()).unwrap_or_default();
                writeln!(out, "DONE {}", if k == 0 { 0 } else { k + 1 })?;
            }
            Some("ESTIMATE") => writeln!(out, "VERTEX_SE2 zero\nEND")?,
            _ => continue,
        }
        out.flush()?;
    }
    Ok(())
}
