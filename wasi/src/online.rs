//! The online protocol's loop (ONLINE.md) for the reference methods: lines
//! in, replies out, the method deciding what a step and an estimate are.

use std::io::{BufRead, Write};

/// An online method: it takes the problem's lines as they come.
pub trait OnlineMethod {
    /// The header's vertex count: how many steps will come.
    fn begin(&mut self, steps: usize);
    /// A vertex, FIX, edge or PARAMS line of the current step.
    fn line(&mut self, line: &str);
    /// The end of step `k` (0-based): process it before its DONE is sent.
    fn step(&mut self, k: usize) -> Result<(), String>;
    /// The current estimate of every vertex so far, as g2o vertex lines.
    fn estimate(&mut self) -> Result<String, String>;
}

/// Answers the protocol on stdin and stdout until the input ends.
pub fn serve(method: &mut impl OnlineMethod) -> Result<(), String> {
    let mut out = std::io::stdout().lock();
    for line in std::io::stdin().lock().lines() {
        let line = line.map_err(|e| format!("reading stdin: {e}"))?;
        let mut fields = line.split_ascii_whitespace();
        let reply = match fields.next() {
            Some("MAPBENCH-ONLINE") => {
                let steps = fields.nth(2).and_then(|v| v.parse().ok()).ok_or("a header without its vertex count")?;
                method.begin(steps);
                continue;
            }
            Some("STEP") => {
                let k: usize = fields.next().and_then(|v| v.parse().ok()).ok_or("a STEP line without its number")?;
                method.step(k)?;
                format!("DONE {k}\n")
            }
            Some("ESTIMATE") => format!("{}END\n", method.estimate()?),
            _ => {
                method.line(&line);
                continue;
            }
        };
        out.write_all(reply.as_bytes()).and_then(|()| out.flush()).map_err(|e| format!("writing stdout: {e}"))?;
    }
    Ok(())
}

/// Runs `method` as a module's `main` does: its error on stderr, named by `name`.
pub fn main(name: &str, method: &mut impl OnlineMethod) -> std::process::ExitCode {
    match serve(method) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
