//! The smallest online method (ONLINE.md): dead reckoning. It keeps each
//! vertex where the problem's initial guess puts it (the odometry chained),
//! ignores the edges, answers every `STEP k` with `DONE k` and every
//! `ESTIMATE` with the vertices so far. Its step times are the protocol's own
//! cost: what any online method pays before it does any work.

use std::io::{BufRead, Write};
use std::process::ExitCode;

fn main() -> ExitCode {
    let run = || -> std::io::Result<()> {
        let stdin = std::io::stdin();
        let mut out = std::io::stdout().lock();
        let mut vertices: Vec<String> = Vec::new();
        for line in stdin.lock().lines() {
            let line = line?;
            let mut fields = line.split_ascii_whitespace();
            match fields.next() {
                Some(tag) if tag.starts_with("VERTEX") => vertices.push(line.clone()),
                Some("STEP") => {
                    writeln!(out, "DONE {}", fields.next().unwrap_or_default())?;
                    out.flush()?;
                }
                Some("ESTIMATE") => {
                    for v in &vertices {
                        writeln!(out, "{v}")?;
                    }
                    writeln!(out, "END")?;
                    out.flush()?;
                }
                // The header, FIX, PARAMS and the edges: nothing to do.
                _ => {}
            }
        }
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dead-reckoning: {e}");
            ExitCode::FAILURE
        }
    }
}
