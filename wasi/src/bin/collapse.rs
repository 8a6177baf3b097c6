//! Misbehaves for the sandbox's tests: prints every vertex of its input at
//! the origin. The posterior fits the problem but cannot be aligned to a
//! reference (all of its points coincide): the run fails, as the module's
//! fault.

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        let mut fields = line.split_whitespace();
        match (fields.next(), fields.next()) {
            (Some("VERTEX_SE2"), Some(id)) => writeln!(out, "VERTEX_SE2 {id} 0 0 0")?,
            (Some("VERTEX_SE3:QUAT"), Some(id)) => writeln!(out, "VERTEX_SE3:QUAT {id} 0 0 0 0 0 0 1")?,
            (Some("VERTEX_XY"), Some(id)) => writeln!(out, "VERTEX_XY {id} 0 0")?,
            _ => {}
        }
    }
    out.flush()
}
