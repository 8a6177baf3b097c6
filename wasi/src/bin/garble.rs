//! Misbehaves for the sandbox's tests: prints its input back with a vertex
//! tag before every line, which is no posterior (the server says at which
//! line, and on a suite whose problems are hidden, without quoting it).

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    for line in std::io::stdin().lock().lines() {
        writeln!(out, "VERTEX_SE2 {}", line?)?;
    }
    out.flush()
}
