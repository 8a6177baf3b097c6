//! Code submissions: what the worker does with a module. It compiles the
//! module once, runs it on each dataset's problem in the sandbox
//! (`sandbox.rs`), and reads what it printed as the posterior. The server's
//! own reference solver, compiled to WASI and embedded in the binary, runs
//! the same way as the `gn-wasi` baseline, so that the times of both are
//! measured alike. CPU work only: the worker calls it off the async runtime.

use std::sync::OnceLock;

use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::{Estimate, Named, PoseGraph, check_estimate, read_estimate};
use wasmtime::Module;

use crate::sandbox::{self, Limits, Sandbox};

/// The module's path among a code submission's files.
pub const MODULE_FILE: &str = "solver.wasm";

/// The stored key and the shown name of the reference solver's WASI row.
pub const WASI_BASELINE_KEY: &str = "gn-wasi";
pub const WASI_BASELINE_NAME: &str = "Gauss-Newton, sparse Cholesky (WASI module, timed in the sandbox)";

/// How much of a run's stderr is kept as its log.
pub const LOG_BYTES: usize = 64 << 10;

/// The sandbox of a worker process, its limits, and the reference module,
/// compiled on first use.
#[derive(Debug)]
pub struct CodeRunner {
    /// Started on first use: a worker that never runs a module starts no engine.
    sandbox: OnceLock<Result<Sandbox, String>>,
    pub limits: Limits,
    reference: OnceLock<Result<Module, String>>,
}

/// One module's run on one dataset, read.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Wall seconds of the run, measured by the server.
    pub seconds: f64,
    /// The start of its stderr (lossy UTF-8).
    pub log: String,
    /// Its posterior (and the posterior as the server writes it), or why there is none.
    pub posterior: Result<(Estimate, Vec<u8>), String>,
}

impl CodeRunner {
    pub fn new(limits: Limits) -> CodeRunner {
        CodeRunner { sandbox: OnceLock::new(), limits, reference: OnceLock::new() }
    }

    fn sandbox(&self) -> Result<&Sandbox, String> {
        self.sandbox.get_or_init(Sandbox::new).as_ref().map_err(Clone::clone)
    }

    /// Compiles a submitted module.
    pub fn compile(&self, bytes: &[u8]) -> Result<Result<Module, sandbox::Invalid>, String> {
        Ok(self.sandbox()?.compile(bytes))
    }

    /// The reference solver's module, compiled once per process; an error
    /// when this binary was built without it.
    pub fn reference(&self) -> Result<&Module, String> {
        let compiled = self.reference.get_or_init(|| {
            let bytes = sandbox::reference_module().ok_or_else(|| {
                "this binary was built without the WASI reference solver (rustup target add wasm32-wasip1, then \
                 build again)"
                    .to_owned()
            })?;
            self.sandbox()?.compile(bytes).map_err(|e| format!("the reference module: {e}"))
        });
        compiled.as_ref().map_err(Clone::clone)
    }

    /// Runs `module` on a problem (`problem_bytes` as served, `problem` as
    /// parsed) and reads its posterior, which is kept as the server writes
    /// it (not as printed: what a module pads it with is not stored). Its
    /// stdout may be at most twice the problem's size and a MiB.
    ///
    /// `hidden`: the problem is not public, so the messages say neither what
    /// the module printed (which could quote the problem) nor anything it
    /// chose, such as its exit status or the line of a bad posterior (which
    /// could encode the problem, a few bits per run).
    pub fn run(
        &self,
        module: &Module,
        problem: &PoseGraph,
        problem_bytes: Vec<u8>,
        slug: &str,
        hidden: bool,
    ) -> Result<Outcome, String> {
        let limits =
            Limits { stdout_bytes: self.limits.stdout_bytes.min(2 * problem_bytes.len() + (1 << 20)), ..self.limits };
        let run = self.sandbox()?.run(module, problem_bytes, &limits);
        let mut log = text(&run.stderr[..run.stderr.len().min(LOG_BYTES)]);
        if run.stderr.len() > LOG_BYTES {
            log.push_str(&format!("\n[... {} more bytes of stderr not kept]", run.stderr.len() - LOG_BYTES));
        }
        let posterior = match run.outcome {
            Err(sandbox::Failure::Exit(_)) if hidden => Err("the module exited with a non-zero status".to_owned()),
            Err(failure) => Err(format!("the module {failure}")),
            Ok(()) => read_posterior(problem, slug, &run.stdout, hidden).map(|e| {
                let written = write_estimate(&e).into_bytes();
                (e, written)
            }),
        };
        Ok(Outcome { seconds: run.seconds, log, posterior: posterior.map_err(|e| text(e.as_bytes())) })
    }
}

/// A module's bytes as stored text: lossy UTF-8 without NUL (which
/// PostgreSQL's text cannot hold: a module printing one must not make its
/// run impossible to store).
fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).replace('\0', "\u{FFFD}")
}

/// What a module printed, as a posterior of `problem`.
fn read_posterior(problem: &PoseGraph, slug: &str, stdout: &[u8], hidden: bool) -> Result<Estimate, String> {
    let name = format!("{slug}.g2o (the module's stdout)");
    if stdout.is_empty() {
        return Err("the module printed nothing on stdout (it should print the posterior, g2o vertex lines)".into());
    }
    let estimate = read_estimate(&name, stdout, None).map_err(|e| match hidden {
        false => e.to_string(),
        true => format!("{name}: not a posterior (the problem is hidden, so neither where nor why is shown)"),
    })?;
    check_estimate(problem, Named { name: &name, estimate: &estimate }).map_err(|e| match hidden {
        true => format!("{name}: does not fit the problem (its vertices, their ids or their kinds differ)"),
        false => e.to_string(),
    })?;
    Ok(estimate)
}
