//! The contract of a code submission (README, "Code submissions"): a WASI
//! command module reads one problem, in g2o, on stdin and writes its
//! posterior, as g2o vertex lines, on stdout; stderr is kept as its log; the
//! exit code is 0 on success. This crate's binaries, built for
//! `wasm32-wasip1`, are modules of that kind: `gauss-newton` is the server's
//! reference solver (its WASI baseline row), `identity` the README's minimal
//! example, and `spin`, `hog`, `peek`, `garble`, `nap`, `collapse` and `quit` (and `out-of-order`, online) misbehave on
//! purpose for the sandbox's tests. `dead-reckoning`, `incremental-batch` and
//! `incremental-naive` answer the online protocol instead (ONLINE.md): a
//! problem fed a vertex at a time, each step answered; the two references
//! share the protocol's loop, [`online`].

use std::io::{Read, Write};

pub mod online;

/// Reads all of stdin.
pub fn read_stdin() -> std::io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    std::io::stdin().lock().read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Writes `text` to stdout and flushes it.
pub fn write_stdout(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}
