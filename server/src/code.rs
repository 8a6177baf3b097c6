//! Code submissions: what the worker does with a module. It checks the
//! module once, runs it on each dataset's problem in the sandbox
//! (`sandbox/`), and reads what it printed as the posterior. The server's
//! own reference solver, compiled to WASI and embedded in the binary, runs
//! the same way as the `gn-wasi` baseline, so that the times of both are
//! measured alike. CPU work only: the worker calls it off the async runtime.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

use crate::sandbox::{self, Limits, Program, Sandbox};
use mapbench_evaluator::formats::write_estimate;
use mapbench_evaluator::{Estimate, Named, PoseGraph, check_estimate, read_estimate};

/// The module's path among a code submission's files.
pub const MODULE_FILE: &str = "solver.wasm";

/// The stored key and the shown name of the reference solver's WASI row.
pub const WASI_BASELINE_KEY: &str = "gn-wasi";
pub const WASI_BASELINE_NAME: &str = "Gauss-Newton, sparse Cholesky (WASI module, timed in the sandbox)";

/// Whether the baseline of `key` is a module the server runs in its sandbox
/// (the WASI reference solver, the online references).
pub fn runs_in_sandbox(key: &str) -> bool {
    key == WASI_BASELINE_KEY || OnlineReference::ALL.iter().any(|r| r.key() == key)
}

/// How much of a run's stderr is kept as its log.
pub const LOG_BYTES: usize = 64 << 10;

/// The sandbox of a worker process, its limits, and the reference module,
/// compiled on first use.
#[derive(Debug)]
pub struct CodeRunner {
    /// Started on first use: a worker that never runs a module starts no engine.
    sandbox: OnceLock<Result<Sandbox, String>>,
    /// The `mapbench` binary whose child processes run the modules (`None`:
    /// they run in the worker's own threads, with epoch checks).
    children: Option<PathBuf>,
    pub limits: Limits,
    reference: OnceLock<Result<Program, String>>,
    pub online: OnlineSettings,
    /// The online references' modules, by [`OnlineReference::ALL`]'s order.
    online_references: [OnceLock<Result<Program, String>>; 3],
}

/// The host's bounds of online runs (ONLINE.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnlineSettings {
    /// The longest one step may take, from before its first line is sent to its `DONE` read.
    pub step_limit: Duration,
    /// `incremental-naive` (a solve from scratch at every step) runs only on
    /// problems of at most this many vertices.
    pub naive_max_vertices: usize,
}

impl Default for OnlineSettings {
    fn default() -> Self {
        OnlineSettings { step_limit: Duration::from_secs(60), naive_max_vertices: 1000 }
    }
}

/// The server's reference online solvers (ONLINE.md), WASI modules embedded
/// in the binary and run on every online dataset beside the submissions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnlineReference {
    /// Batch Gauss-Newton every 100 steps and at the end: what the others' times divide by.
    Batch,
    /// Gauss-Newton from the initial estimate at every step (small problems only).
    Naive,
    /// Incremental smoothing: the factorisation updated where new edges touch it.
    Smoothing,
}

impl OnlineReference {
    pub const ALL: [OnlineReference; 3] = [OnlineReference::Batch, OnlineReference::Naive, OnlineReference::Smoothing];

    /// The baseline key (and the module's name in ../wasi).
    pub fn key(self) -> &'static str {
        match self {
            OnlineReference::Batch => "incremental-batch",
            OnlineReference::Naive => "incremental-naive",
            OnlineReference::Smoothing => "incremental-smoothing",
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OnlineReference::Batch => "Incremental batch: Gauss-Newton every 100 steps (WASI module, online)",
            OnlineReference::Naive => "Incremental naive: Gauss-Newton from scratch every step (WASI module, online)",
            OnlineReference::Smoothing => "Incremental smoothing and mapping (WASI module, online)",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// An estimate asked for after step `step`, and the problem it is a posterior
/// of: the vertices sent so far and the edges they complete.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub step: usize,
    pub problem: PoseGraph,
    pub estimate: Estimate,
}

/// One module's online run on one dataset, read (ONLINE.md).
#[derive(Debug, Clone)]
pub struct OnlineOutcome {
    /// Wall seconds of the whole run.
    pub seconds: f64,
    /// Each step's seconds, as the server measured them (as many as it answered).
    pub step_seconds: Vec<f64>,
    /// The estimates asked for at the checkpoints, each a posterior of what had been sent.
    pub checkpoints: Vec<Checkpoint>,
    pub log: String,
    /// The estimate after the last step (as the server writes it), or why there is none.
    pub posterior: Result<(Estimate, Vec<u8>), String>,
    /// The version of the sandbox that timed it (`Sandbox::version`).
    pub sandbox: &'static str,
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
    /// The version of the sandbox that timed it (`Sandbox::version`).
    pub sandbox: &'static str,
}

impl CodeRunner {
    pub fn new(limits: Limits, online: OnlineSettings) -> CodeRunner {
        CodeRunner {
            sandbox: OnceLock::new(),
            children: None,
            limits,
            reference: OnceLock::new(),
            online,
            online_references: Default::default(),
        }
    }

    /// The same, its runs (batch and online) in child processes of `exe` (the `mapbench`
    /// binary): no epoch checks in the module's code (see `sandbox::process`).
    pub fn with_children(self, exe: PathBuf) -> CodeRunner {
        CodeRunner { children: Some(exe), ..self }
    }

    fn sandbox(&self) -> Result<&Sandbox, String> {
        let start = || match &self.children {
            Some(exe) => Sandbox::with_children(exe.clone()),
            None => Sandbox::new(),
        };
        self.sandbox.get_or_init(start).as_ref().map_err(Clone::clone)
    }

    /// Checks a submitted module, ready to run (compiled where it runs: in
    /// each child process, or here in a sandbox without them).
    pub fn compile(&self, bytes: &[u8]) -> Result<Result<Program, sandbox::Invalid>, String> {
        Ok(self.sandbox()?.compile(bytes))
    }

    /// The reference solver's module, checked once per process; an error
    /// when this binary was built without it.
    pub fn reference(&self) -> Result<&Program, String> {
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

    /// An online reference's module, checked once per process.
    pub fn online_reference(&self, which: OnlineReference) -> Result<&Program, String> {
        let compiled = self.online_references[which.index()].get_or_init(|| {
            let bytes = sandbox::online_reference_module(which.key()).ok_or_else(|| {
                format!("this binary was built without the {} module (rustup target add wasm32-wasip1)", which.key())
            })?;
            self.sandbox()?.compile(bytes).map_err(|e| format!("the {} module: {e}", which.key()))
        });
        compiled.as_ref().map_err(Clone::clone)
    }

    /// Runs `module` online on a problem (ONLINE.md): fed a step at a time,
    /// each step timed here, an estimate asked for at each checkpoint. Every
    /// estimate must be a posterior of the problem; the last one is the run's
    /// posterior. `hidden`: as for [`Self::run`], messages quote nothing of
    /// what the module wrote.
    pub fn run_online(
        &self,
        module: &Program,
        problem: &PoseGraph,
        slug: &str,
        hidden: bool,
    ) -> Result<OnlineOutcome, String> {
        let stream = mapbench_evaluator::online::stream(problem);
        let marks = mapbench_evaluator::online::checkpoints(stream.steps.len());
        let limits = sandbox::OnlineLimits { run: self.limits, step: self.online.step_limit };
        let run = self.sandbox()?.run_online(module, &stream, &marks, &limits, !hidden)?;
        let log = log_of(&run.stderr);
        let mut checkpoints = Vec::with_capacity(run.estimates.len());
        let mut posterior = match run.outcome {
            Err(sandbox::OnlineFailure::Run(sandbox::Failure::Exit(_))) if hidden => {
                Err("the module exited with a non-zero status".to_owned())
            }
            Err(failure) => Err(format!("the module {failure}")),
            Ok(()) => Ok(()),
        };
        for (k, bytes) in &run.estimates {
            let so_far = mapbench_evaluator::online::prefix(&stream, *k).map_err(|e| format!("the server: {e}"))?;
            let read = match bytes.is_empty() {
                true => Err("no vertex lines before END".to_owned()),
                false => read_estimate_of(&so_far, &format!("{slug}.g2o (its estimate after step {k})"), bytes, hidden),
            };
            match read {
                Ok(estimate) => checkpoints.push(Checkpoint { step: *k, problem: so_far, estimate }),
                Err(e) => {
                    // The first estimate that is no posterior fails the run (and the later ones are not read).
                    if posterior.is_ok() {
                        posterior = Err(format!("its estimate after step {k} is no posterior: {e}"));
                    }
                    break;
                }
            }
        }
        let last = stream.steps.len().checked_sub(1);
        let posterior = posterior.and_then(|()| match checkpoints.last() {
            Some(c) if Some(c.step) == last => Ok((c.estimate.clone(), write_estimate(&c.estimate).into_bytes())),
            _ => Err("the module gave no estimate after the last step".to_owned()),
        });
        Ok(OnlineOutcome {
            seconds: run.seconds,
            step_seconds: run.step_seconds,
            checkpoints,
            log,
            posterior: posterior.map_err(|e| text(e.as_bytes())),
            sandbox: self.sandbox()?.version(),
        })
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
        module: &Program,
        problem: &PoseGraph,
        problem_bytes: Vec<u8>,
        slug: &str,
        hidden: bool,
    ) -> Result<Outcome, String> {
        let limits =
            Limits { stdout_bytes: self.limits.stdout_bytes.min(2 * problem_bytes.len() + (1 << 20)), ..self.limits };
        let run = self.sandbox()?.run(module, problem_bytes, &limits)?;
        let log = log_of(&run.stderr);
        let posterior = match run.outcome {
            Err(sandbox::Failure::Exit(_)) if hidden => Err("the module exited with a non-zero status".to_owned()),
            Err(failure) => Err(format!("the module {failure}")),
            Ok(()) => read_posterior(problem, slug, &run.stdout, hidden).map(|e| {
                let written = write_estimate(&e).into_bytes();
                (e, written)
            }),
        };
        let sandbox = self.sandbox()?.version();
        Ok(Outcome { seconds: run.seconds, log, posterior: posterior.map_err(|e| text(e.as_bytes())), sandbox })
    }
}

/// The start of a run's stderr, as its stored log.
fn log_of(stderr: &[u8]) -> String {
    let mut log = text(&stderr[..stderr.len().min(LOG_BYTES)]);
    if stderr.len() > LOG_BYTES {
        log.push_str(&format!("\n[... {} more bytes of stderr not kept]", stderr.len() - LOG_BYTES));
    }
    log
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
    read_estimate_of(problem, &name, stdout, hidden)
}

/// What a module wrote (`name` says where), as an estimate of `problem`.
fn read_estimate_of(problem: &PoseGraph, name: &str, stdout: &[u8], hidden: bool) -> Result<Estimate, String> {
    let name = name.to_owned();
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
