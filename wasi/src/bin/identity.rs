//! The smallest code submission (the README's example): its posterior is the
//! problem's initial estimate, the vertex lines it was given. A real solver
//! reads the edges too and moves the vertices.

use std::io::{BufRead, Write};

fn main() -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    for line in std::io::stdin().lock().lines() {
        let line = line?;
        if line.starts_with("VERTEX") {
            writeln!(out, "{line}")?;
        }
    }
    eprintln!("identity: the initial estimate, unchanged");
    out.flush()
}
