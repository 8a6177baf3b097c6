//! Runs a submitted solver: a WASI command module (wasm32-wasip1) that reads
//! a problem on stdin and writes its posterior on stdout, under wasmtime, with
//! nothing of the host in reach. The module gets no preopened directory (so no
//! file at all), no environment variable, no argument, no socket; its stdin is
//! the problem's bytes, its stdout and stderr go to bounded buffers. Its
//! linear memory is capped, and its run is stopped at a wall-clock limit
//! (epoch interruption: compiled code checks an epoch counter that a ticker
//! thread advances, and a callback on each tick compares the clock with the
//! deadline). The one WASI call that could block the host thread, and so
//! outlast the deadline, is `poll_oneoff` (sleeping, waiting on clocks): it
//! is replaced by one that answers ENOSYS. The server measures the run's wall
//! time itself.
//!
//! Online runs (ONLINE.md, [`Sandbox::run_online`]): the same module and
//! bounds, but stdin and stdout are in-memory pipes that the server drives a
//! step at a time from its own thread while the module runs on another; each
//! step is timed from before its first line is written to its `DONE` read, a step over
//! its limit or a broken reply stops the module (a flag its next epoch check
//! reads, and the pipes closed under it; in a child process, the child's exit).
//!
//! Runs may go to child processes instead ([`Sandbox::with_children`],
//! [`process`]), as the worker's do: there the engine has no epoch checks
//! (they cost the solver about 1.45x), the time limit is enforced by the
//! child's own clock and, failing that, by the parent killing it, and an
//! online run stopped short with its module still running ends with the
//! child's process.
//!
//! Self-contained on purpose (it depends on nothing else of the crate): the
//! worker runs code submissions and the server's own reference module with
//! it, and the benchmark times it beside the native solver.

pub mod process;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::time::{Duration, Instant};

use wasmtime::{Config, Engine, Linker, Module, ResourceLimiter, Store, UpdateDeadline};
use wasmtime_wasi::WasiCtxBuilder;
use wasmtime_wasi::p1::WasiP1Ctx;
use wasmtime_wasi::p2::pipe::{MemoryInputPipe, MemoryOutputPipe};

/// How this build's sandbox times a run, stored with every time it measured
/// (`evaluations.sandbox_version`): times of two versions are not comparable,
/// so /admin flags a suite holding times of another. Bump it with any change
/// to how modules are compiled or run (the engine's settings, wasmtime, where
/// runs happen).
/// - "1" (stored as NULL before it was kept): every run in the worker's
///   process, compiled with epoch checks; still what a sandbox without
///   children is ([`IN_PROCESS_VERSION`]: a host whose binary cannot find its
///   own path, which says so in its log);
/// - "2": every run, batch and online, in a child process compiled without them.
pub const VERSION: &str = "2";

/// The version of a sandbox that runs modules in its own process.
pub const IN_PROCESS_VERSION: &str = "1";

/// How often the ticker advances the engine's epoch: the resolution of the time limit.
const TICK: Duration = Duration::from_millis(10);

/// The bounds of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// The most linear memory the module may have, in bytes.
    pub memory_bytes: usize,
    /// The run is stopped after this much wall time.
    pub time: Duration,
    /// The most the module may write on stdout (its posterior).
    pub stdout_bytes: usize,
    /// The most it may write on stderr (its log).
    pub stderr_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { memory_bytes: 2 << 30, time: Duration::from_secs(600), stdout_bytes: 256 << 20, stderr_bytes: 1 << 20 }
    }
}

/// Why a run did not produce a posterior.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum Failure {
    #[error("stopped at the time limit of {} s", .0.as_secs_f64())]
    TimeLimit(Duration),
    #[error("stopped: it asked for more than the memory limit of {} MiB", .0 >> 20)]
    MemoryLimit(usize),
    #[error("stopped: it wrote more than the output limit ({} MiB on stdout, {} KiB on stderr)", .stdout >> 20, .stderr >> 10)]
    OutputLimit { stdout: usize, stderr: usize },
    #[error("exited with status {0}")]
    Exit(i32),
    #[error("trapped: {0}")]
    Trap(String),
    /// A module that passed the check but that the engine could not compile
    /// (an implementation limit, say), found where the run was to start.
    #[error("was refused by the sandbox: {0}")]
    Compile(String),
}

/// What one run produced.
#[derive(Debug, Clone)]
pub struct Run {
    pub stdout: Vec<u8>,
    pub stderr: Vec<u8>,
    /// Wall seconds from instantiation to the module's exit, measured here.
    pub seconds: f64,
    pub outcome: Result<(), Failure>,
}

impl Run {
    /// A run that never started: the engine could not compile the module.
    fn refused(why: String) -> Run {
        Run { stdout: Vec::new(), stderr: Vec::new(), seconds: 0.0, outcome: Err(Failure::Compile(why)) }
    }
}

/// A module that cannot be run at all.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Invalid(pub String);

/// A checked module, with its bytes (what a child process compiles).
#[derive(Clone)]
pub struct Program {
    /// Compiled in this process on its first run here (a sandbox without
    /// children): runs in children never need it.
    module: Arc<std::sync::OnceLock<Module>>,
    bytes: Arc<[u8]>,
    /// Unique in this process: a child keeps its compiled modules by it.
    id: u64,
}

impl std::fmt::Debug for Program {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Program").field("id", &self.id).field("bytes", &self.bytes.len()).finish_non_exhaustive()
    }
}

/// The engine and the WASI imports, shared by every run; compiled modules
/// belong to it.
#[derive(Clone)]
pub struct Sandbox {
    engine: Engine,
    linker: Arc<Linker<State>>,
    /// Whether compiled code checks the epoch (the time limit within this process).
    epochs: bool,
    /// Where runs go, when not in this process.
    children: Option<Arc<process::Children>>,
}

impl std::fmt::Debug for Sandbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sandbox").finish_non_exhaustive()
    }
}

/// One run's state: its WASI context and its memory cap.
struct State {
    wasi: WasiP1Ctx,
    cap: MemoryCap,
}

/// Refuses growth beyond the limit, and remembers that it did (so a trap
/// that follows, such as Rust's abort on a failed allocation, is reported as
/// the memory limit).
struct MemoryCap {
    memory_bytes: usize,
    hit: bool,
}

/// Tables hold function references; a million is far beyond any solver's.
const MAX_TABLE_ELEMENTS: usize = 1 << 20;

impl ResourceLimiter for MemoryCap {
    fn memory_growing(&mut self, _current: usize, desired: usize, _maximum: Option<usize>) -> wasmtime::Result<bool> {
        let fits = desired <= self.memory_bytes;
        self.hit |= !fits;
        Ok(fits)
    }

    fn table_growing(&mut self, _current: usize, desired: usize, _maximum: Option<usize>) -> wasmtime::Result<bool> {
        Ok(desired <= MAX_TABLE_ELEMENTS)
    }

    fn instances(&self) -> usize {
        1
    }

    fn memories(&self) -> usize {
        1
    }

    fn tables(&self) -> usize {
        4
    }
}

/// WASI preview 1's errno for "function not supported".
const ENOSYS: i32 = 52;

/// The engine's settings: one definition, for the runs and for the upload's
/// check; `epochs` only in the process that must stop a module by itself.
fn config(epochs: bool) -> Config {
    let mut config = Config::new();
    config.epoch_interruption(epochs);
    config
}

/// The next [`Program::id`].
static PROGRAMS: AtomicU64 = AtomicU64::new(1);

impl Sandbox {
    /// An engine with epoch interruption (and a thread that ticks it while
    /// the engine lives), and the WASI preview 1 imports. Every run is in this process.
    pub fn new() -> Result<Sandbox, String> {
        let sandbox = Sandbox::build(true)?;
        let weak = sandbox.engine.weak();
        std::thread::Builder::new()
            .name("sandbox-epoch".into())
            .spawn(move || {
                while let Some(engine) = weak.upgrade() {
                    engine.increment_epoch();
                    drop(engine);
                    std::thread::sleep(TICK);
                }
            })
            .map_err(|e| format!("starting the sandbox's ticker: {e}"))?;
        Ok(sandbox)
    }

    /// The same, but every run ([`Self::run`], [`Self::run_online`]) goes to
    /// child processes of `exe` (the `mapbench` binary, whose
    /// `sandbox-process` command serves them), compiled without epoch checks.
    pub fn with_children(exe: PathBuf) -> Result<Sandbox, String> {
        Sandbox::with_children_and_compile_limit(exe, process::COMPILE_LIMIT)
    }

    /// [`Sandbox::with_children`], with a child given `compile_limit` (120 s
    /// there) to read a run and compile its module: a module still compiling
    /// then fails its run, and the child is killed.
    pub fn with_children_and_compile_limit(exe: PathBuf, compile_limit: Duration) -> Result<Sandbox, String> {
        // No ticker: no module runs in this process.
        Ok(Sandbox { children: Some(Arc::new(process::Children::new(exe, compile_limit))), ..Sandbox::build(true)? })
    }

    /// How this sandbox times runs ([`VERSION`] with children, else
    /// [`IN_PROCESS_VERSION`]): what its times are stored with.
    pub fn version(&self) -> &'static str {
        match self.children {
            Some(_) => VERSION,
            None => IN_PROCESS_VERSION,
        }
    }

    /// A child process's sandbox: no epoch checks, so nothing in this
    /// process can stop a module (the child's clock and the parent do).
    fn for_child() -> Result<Sandbox, String> {
        Sandbox::build(false)
    }

    fn build(epochs: bool) -> Result<Sandbox, String> {
        let engine = Engine::new(&config(epochs)).map_err(|e| format!("starting the WebAssembly engine: {e}"))?;
        let mut linker = Linker::new(&engine);
        wasmtime_wasi::p1::add_to_linker_sync(&mut linker, |s: &mut State| &mut s.wasi)
            .map_err(|e| format!("linking WASI: {e}"))?;
        // poll_oneoff blocks the thread in the host (a sleep of any length),
        // where the epoch cannot stop it: a solver has no need of it.
        linker.allow_shadowing(true);
        linker
            .func_wrap("wasi_snapshot_preview1", "poll_oneoff", |_: i32, _: i32, _: i32, _: i32| -> i32 { ENOSYS })
            .map_err(|e| format!("linking WASI: {e}"))?;
        Ok(Sandbox { engine, linker: Arc::new(linker), epochs, children: None })
    }

    /// Checks a module without compiling it: a command (it exports `_start`
    /// and a memory) that imports nothing but WASI preview 1, and valid for
    /// this engine (every function body, with the engine's features).
    /// Cheap enough for the upload's check.
    pub fn check(bytes: &[u8]) -> Result<(), Invalid> {
        let mut exports_start = false;
        let mut exports_memory = false;
        for payload in wasmparser::Parser::new(0).parse_all(bytes) {
            let payload = payload.map_err(|e| Invalid(format!("not a WebAssembly module: {e}")))?;
            if let wasmparser::Payload::Version { encoding: wasmparser::Encoding::Component, .. } = payload {
                return Err(Invalid(
                    "a WebAssembly component, not a core module: build for wasm32-wasip1 (WASI preview 1)".into(),
                ));
            }
            match &payload {
                wasmparser::Payload::ImportSection(imports) => {
                    for import in imports.clone().into_imports() {
                        let import = import.map_err(|e| Invalid(format!("reading its imports: {e}")))?;
                        if import.module != "wasi_snapshot_preview1" {
                            return Err(Invalid(format!(
                                "it imports {}::{}: a module may import WASI preview 1 (wasi_snapshot_preview1) only",
                                clip(import.module),
                                clip(import.name)
                            )));
                        }
                    }
                }
                wasmparser::Payload::ExportSection(exports) => {
                    for export in exports.clone() {
                        let export = export.map_err(|e| Invalid(format!("reading its exports: {e}")))?;
                        match (export.name, export.kind) {
                            ("_start", wasmparser::ExternalKind::Func) => exports_start = true,
                            ("memory", wasmparser::ExternalKind::Memory) => exports_memory = true,
                            _ => {}
                        }
                    }
                }
                _ => {}
            }
        }
        if !exports_start || !exports_memory {
            return Err(Invalid(
                "not a WASI command: it must export _start and memory (build a binary, not a library, for \
                 wasm32-wasip1)"
                    .into(),
            ));
        }
        static VALIDATOR: std::sync::OnceLock<Result<Engine, String>> = std::sync::OnceLock::new();
        let engine = VALIDATOR.get_or_init(|| Engine::new(&config(true)).map_err(|e| e.to_string()));
        let engine = engine.as_ref().map_err(|e| Invalid(format!("the server cannot check modules: {e}")))?;
        Module::validate(engine, bytes).map_err(|e| Invalid(format!("not a valid WebAssembly module: {e:#}")))
    }

    /// Checks a module and makes it a [`Program`]. Without children it is
    /// compiled here and now (CPU work: seconds for a large one), so that a
    /// module the engine cannot compile is refused here; with children it is
    /// compiled by each child that runs it and never here (once per child,
    /// not once more in the worker).
    pub fn compile(&self, bytes: &[u8]) -> Result<Program, Invalid> {
        Self::check(bytes)?;
        let program =
            Program { module: Arc::default(), bytes: bytes.into(), id: PROGRAMS.fetch_add(1, Ordering::Relaxed) };
        if self.children.is_none() {
            self.module_of(&program)?;
        }
        Ok(program)
    }

    /// `program` compiled in this process (the first time, by this call).
    fn module_of(&self, program: &Program) -> Result<Module, Invalid> {
        if let Some(module) = program.module.get() {
            return Ok(module.clone());
        }
        let module = self.compile_checked(&program.bytes)?;
        Ok(program.module.get_or_init(|| module).clone())
    }

    /// Checks and compiles a module (a child's compile of what it is sent).
    fn compile_here(&self, bytes: &[u8]) -> Result<Module, Invalid> {
        Self::check(bytes)?;
        self.compile_checked(bytes)
    }

    /// Compiles a module that passed [`Sandbox::check`].
    fn compile_checked(&self, bytes: &[u8]) -> Result<Module, Invalid> {
        Module::new(&self.engine, bytes).map_err(|e| Invalid(format!("it does not compile: {e}")))
    }

    /// Runs `program` once with `stdin` as its input, within `limits`: in a
    /// child process when the sandbox has them, else in this thread. `Err`:
    /// the host could not run it (no child process), not the module's failure.
    pub fn run(&self, program: &Program, stdin: Vec<u8>, limits: &Limits) -> Result<Run, String> {
        match &self.children {
            Some(children) => children.run(program, &stdin, limits),
            None => {
                let module = match self.module_of(program) {
                    Ok(m) => m,
                    Err(e) => return Ok(Run::refused(e.0)),
                };
                let stdout = MemoryOutputPipe::new(limits.stdout_bytes);
                let stderr = MemoryOutputPipe::new(limits.stderr_bytes);
                Ok(self.run_with(&module, stdin, limits, stdout, stderr))
            }
        }
    }

    /// Runs `module` in this thread, its output into the pipes given; stopped
    /// at the time limit only where the engine checks the epoch.
    fn run_with(
        &self,
        module: &Module,
        stdin: Vec<u8>,
        limits: &Limits,
        stdout: MemoryOutputPipe,
        stderr: MemoryOutputPipe,
    ) -> Run {
        // No preopens, no env, no args, no network: the builder grants none of
        // them unless asked, and sockets are refused explicitly besides.
        let wasi = WasiCtxBuilder::new()
            .stdin(MemoryInputPipe::new(stdin))
            .stdout(stdout.clone())
            .stderr(stderr.clone())
            .allow_tcp(false)
            .allow_udp(false)
            .allow_ip_name_lookup(false)
            .build_p1();
        let mut store =
            Store::new(&self.engine, State { wasi, cap: MemoryCap { memory_bytes: limits.memory_bytes, hit: false } });
        store.limiter(|s| &mut s.cap);
        let start = Instant::now();
        let deadline = start + limits.time;
        if self.epochs {
            store.set_epoch_deadline(1);
            store.epoch_deadline_callback(move |_| match Instant::now() >= deadline {
                true => Err(wasmtime::Error::new(TimedOut)),
                false => Ok(UpdateDeadline::Continue(1)),
            });
        }
        let result = self
            .linker
            .instantiate(&mut store, module)
            .and_then(|instance| instance.get_typed_func::<(), ()>(&mut store, "_start"))
            .and_then(|start| start.call(&mut store, ()));
        let seconds = start.elapsed().as_secs_f64();
        let memory_hit = store.data().cap.hit;
        drop(store);
        let outcome = match result {
            Ok(()) => Ok(()),
            // proc_exit(0) ends a run as well as returning from _start does.
            Err(e) if e.downcast_ref::<wasmtime_wasi::I32Exit>().is_some_and(|x| x.0 == 0) => Ok(()),
            Err(e) => Err(failure(e, memory_hit, limits, Some(&stdout), &stderr)),
        };
        Run { stdout: stdout.contents().to_vec(), stderr: stderr.contents().to_vec(), seconds, outcome }
    }
}

/// The bounds of an online run (ONLINE.md): the run's, and each step's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnlineLimits {
    pub run: Limits,
    /// The longest a step may take, from before its first line is sent to its `DONE` read
    /// (also the longest an estimate may take to arrive).
    pub step: Duration,
}

/// Why an online run stopped short.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum OnlineFailure {
    /// The module's own failure: a trap, an exit status, a limit of the run.
    #[error("{0}")]
    Run(Failure),
    #[error("step {step}: no 'DONE {step}' within the per-step limit of {} s", .limit.as_secs_f64())]
    StepLimit { step: usize, limit: Duration },
    /// A reply that breaks the protocol (already worded, quoting the module
    /// only where that was allowed).
    #[error("{0}")]
    Protocol(String),
}

/// What an online run produced: each step's time as the server measured it,
/// the estimates asked for at the checkpoints (by step), the log.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineRun {
    pub step_seconds: Vec<f64>,
    pub estimates: Vec<(usize, Vec<u8>)>,
    pub stderr: Vec<u8>,
    /// Wall seconds of the whole run.
    pub seconds: f64,
    pub outcome: Result<(), OnlineFailure>,
}

/// The longest line the server reads from an online module (a vertex line is
/// at most a few hundred bytes).
const MAX_LINE: u64 = 64 << 10;

/// The in-memory pipes' buffers between the server and an online module.
const PIPE_BYTES: usize = 256 << 10;

impl OnlineRun {
    /// A run that never got as far as its first step.
    fn failed(failure: OnlineFailure) -> OnlineRun {
        OnlineRun {
            step_seconds: Vec::new(),
            estimates: Vec::new(),
            stderr: Vec::new(),
            seconds: 0.0,
            outcome: Err(failure),
        }
    }
}

impl Sandbox {
    /// Runs `module` online (ONLINE.md): feeds it `stream` a step at a time,
    /// times each step from before its first line is written to its `DONE` read, asks
    /// for an estimate after each step of `checkpoints`, and stops at the
    /// first failure. In a child process when the sandbox has them (the
    /// child drives the module, as this thread does otherwise). `quote`:
    /// whether messages may quote the module's output. `Err`: the host could
    /// not run it, not the module's failure.
    pub fn run_online(
        &self,
        program: &Program,
        stream: &mapbench_evaluator::online::Stream,
        checkpoints: &[usize],
        limits: &OnlineLimits,
        quote: bool,
    ) -> Result<OnlineRun, String> {
        if let Some(children) = &self.children {
            return children.run_online(program, stream, checkpoints, limits, quote);
        }
        Ok(match self.module_of(program) {
            Ok(module) => self.run_online_with(module, stream, checkpoints, limits, quote).0,
            Err(e) => OnlineRun::failed(OnlineFailure::Run(Failure::Compile(e.0))),
        })
    }

    /// [`Sandbox::run_online`] in this process. The module runs on a thread of
    /// its own, driven from this one. True beside the run: the module's
    /// thread was still running at the end (an engine without epoch checks
    /// cannot stop it: only the end of the process does).
    fn run_online_with(
        &self,
        module: Module,
        stream: &mapbench_evaluator::online::Stream,
        checkpoints: &[usize],
        limits: &OnlineLimits,
        quote: bool,
    ) -> (OnlineRun, bool) {
        use std::sync::atomic::AtomicBool;
        let (host_in, guest_in) = tokio::io::duplex(PIPE_BYTES);
        let (guest_out, host_out) = tokio::io::duplex(PIPE_BYTES);
        let stderr = MemoryOutputPipe::new(limits.run.stderr_bytes);
        let wasi = WasiCtxBuilder::new()
            .stdin(wasmtime_wasi::cli::AsyncStdinStream::new(guest_in))
            .stdout(wasmtime_wasi::cli::AsyncStdoutStream::new(PIPE_BYTES, guest_out))
            .stderr(stderr.clone())
            .allow_tcp(false)
            .allow_udp(false)
            .allow_ip_name_lookup(false)
            .build_p1();
        let start = Instant::now();
        let deadline = start + limits.run.time;
        // Set when the server gives up on the module (a step over its limit, a
        // broken reply): its next epoch check traps.
        let abort = Arc::new(AtomicBool::new(false));
        let (finished, guest) = std::sync::mpsc::channel();
        let started = {
            let (engine, linker, run, epochs) = (self.engine.clone(), self.linker.clone(), limits.run, self.epochs);
            let (abort, stopped, log) = (abort.clone(), abort.clone(), stderr.clone());
            std::thread::Builder::new().name("sandbox-online".into()).spawn(move || {
                let mut store =
                    Store::new(&engine, State { wasi, cap: MemoryCap { memory_bytes: run.memory_bytes, hit: false } });
                store.limiter(|s| &mut s.cap);
                if epochs {
                    store.set_epoch_deadline(1);
                    store.epoch_deadline_callback(move |_| {
                        match abort.load(Ordering::Relaxed) || Instant::now() >= deadline {
                            true => Err(wasmtime::Error::new(TimedOut)),
                            false => Ok(UpdateDeadline::Continue(1)),
                        }
                    });
                }
                let result = linker
                    .instantiate(&mut store, &module)
                    .and_then(|instance| instance.get_typed_func::<(), ()>(&mut store, "_start"))
                    .and_then(|start| start.call(&mut store, ()));
                let memory_hit = store.data().cap.hit;
                let own = match result {
                    Ok(()) => None,
                    // proc_exit(0) ends a run as well as returning from _start does.
                    Err(e) if e.downcast_ref::<wasmtime_wasi::I32Exit>().is_some_and(|x| x.0 == 0) => None,
                    // Stopped by the server: the reason is the server's.
                    Err(e) if e.downcast_ref::<TimedOut>().is_some() && stopped.load(Ordering::Relaxed) => None,
                    Err(e) => Some(failure(e, memory_hit, &run, None, &log)),
                };
                let _ = finished.send(own);
            })
        };
        if started.is_err() {
            let failure = OnlineFailure::Run(Failure::Trap("the server could not start the module's thread".into()));
            return (OnlineRun::failed(failure), false);
        }
        let mut recorded =
            Recorded { step_seconds: Vec::with_capacity(stream.steps.len()), estimates: Vec::new(), gone: false };
        let driven = drive((host_in, host_out), stream, checkpoints, limits, deadline, quote, &mut recorded);
        let Recorded { step_seconds, estimates, gone } = recorded;
        if driven.is_err() {
            abort.store(true, Ordering::Relaxed);
        }
        // With epoch checks the module's thread ends by itself (at the abort
        // or the run's deadline). Without, it is given until the deadline once
        // the input is over (the module exits then), a moment when its side of
        // the pipes closed (it is exiting), and no time after another failure;
        // still running then, it is stopped with the process.
        let wait = match (self.epochs, &driven) {
            (true, _) => None,
            (false, Ok(())) => Some(deadline.saturating_duration_since(Instant::now())),
            (false, Err(_)) if gone => Some(Duration::from_millis(100)),
            (false, Err(_)) => Some(Duration::ZERO),
        };
        let received = match wait {
            None => guest.recv().map_err(|_| RecvTimeoutError::Disconnected),
            Some(w) => guest.recv_timeout(w),
        };
        let (own, running) = match received {
            Ok(own) => (own, false),
            // Still running after its input ended: the run's time limit. After
            // a failure of the driver's, that failure is the run's.
            Err(RecvTimeoutError::Timeout) => (driven.is_ok().then_some(Failure::TimeLimit(limits.run.time)), true),
            Err(RecvTimeoutError::Disconnected) => (Some(Failure::Trap("the module's thread panicked".into())), false),
        };
        let seconds = start.elapsed().as_secs_f64();
        // The module's own failure explains the run's end where its side of
        // the pipes closed (it exited or trapped), and where the driver had
        // nothing to say; a step over its limit or a broken reply is the
        // run's failure whatever the module did after it (both engines alike).
        let outcome = match (own, driven) {
            (Some(f), Ok(())) => Err(OnlineFailure::Run(f)),
            (Some(f), Err(_)) if gone => Err(OnlineFailure::Run(f)),
            (_, r) => r,
        };
        (OnlineRun { step_seconds, estimates, stderr: stderr.contents().to_vec(), seconds, outcome }, running)
    }
}

/// What the server's side records of a run as it goes.
struct Recorded {
    step_seconds: Vec<f64>,
    estimates: Vec<(usize, Vec<u8>)>,
    /// The module's side of the pipes closed (its output ended, or its input).
    gone: bool,
}

/// The server's side of an online run: writes the steps into the module's
/// stdin, reads the replies from its stdout (`pipes`: the server's ends).
fn drive(
    (host_in, host_out): (tokio::io::DuplexStream, tokio::io::DuplexStream),
    stream: &mapbench_evaluator::online::Stream,
    checkpoints: &[usize],
    limits: &OnlineLimits,
    deadline: Instant,
    quote: bool,
    recorded: &mut Recorded,
) -> Result<(), OnlineFailure> {
    let Recorded { step_seconds, estimates, gone } = recorded;
    use mapbench_evaluator::online::{END, ESTIMATE, check_done};
    use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .map_err(|e| OnlineFailure::Protocol(format!("the server could not drive the module: {e}")))?;
    runtime.block_on(async move {
        let mut to = host_in;
        let mut from = BufReader::new(host_out);
        let mut line = String::new();
        // The step's limit, or what is left of the run's.
        let within = |started: Instant| (started + limits.step).min(deadline);
        async fn read_line(
            from: &mut BufReader<tokio::io::DuplexStream>,
            line: &mut String,
            until: Instant,
        ) -> Option<usize> {
            line.clear();
            let mut limited = (&mut *from).take(MAX_LINE);
            tokio::time::timeout_at(until.into(), limited.read_line(line)).await.ok()?.ok()
        }
        /// Writes and flushes `bytes` before `until`. `Err(true)`: the
        /// module's input is closed (it is gone); `Err(false)`: it did not read them in time.
        async fn send(to: &mut tokio::io::DuplexStream, bytes: &[u8], until: Instant) -> Result<(), bool> {
            let written = async {
                to.write_all(bytes).await?;
                to.flush().await
            };
            match tokio::time::timeout_at(until.into(), written).await {
                Ok(Ok(())) => Ok(()),
                Ok(Err(_)) => Err(true),
                Err(_) => Err(false),
            }
        }
        let ended = |what: String| OnlineFailure::Protocol(format!("the module's output ended where {what} was due"));
        let now = Instant::now();
        if let Err(closed) = send(&mut to, stream.header.as_bytes(), within(now)).await {
            *gone |= closed;
            return Err(OnlineFailure::Protocol("the module did not read the header".into()));
        }
        for (k, step) in stream.steps.iter().enumerate() {
            // The step's clock starts before its first byte is written, not
            // after the write returns: were this thread descheduled between
            // the two, a module could do the step's work unseen.
            let started = Instant::now();
            match send(&mut to, step.as_bytes(), within(started)).await {
                Ok(()) => {}
                Err(false) => return Err(OnlineFailure::StepLimit { step: k, limit: limits.step }),
                Err(true) => {
                    *gone = true;
                    return Err(OnlineFailure::Protocol(format!("the module stopped reading before step {k}")));
                }
            }
            match read_line(&mut from, &mut line, within(started)).await {
                None => return Err(OnlineFailure::StepLimit { step: k, limit: limits.step }),
                Some(0) => {
                    *gone = true;
                    return Err(ended(format!("'DONE {k}'")));
                }
                Some(_) => step_seconds.push(started.elapsed().as_secs_f64()),
            }
            check_done(line.trim_end(), k, quote).map_err(|e| OnlineFailure::Protocol(e.to_string()))?;
            if checkpoints.contains(&k) {
                let asked = Instant::now();
                if let Err(closed) = send(&mut to, format!("{ESTIMATE}\n").as_bytes(), within(asked)).await {
                    *gone |= closed;
                    return Err(OnlineFailure::Protocol(format!("the module did not read ESTIMATE after step {k}")));
                }
                let mut estimate = Vec::new();
                loop {
                    match read_line(&mut from, &mut line, within(asked)).await {
                        None => {
                            return Err(OnlineFailure::Protocol(format!(
                                "after step {k}: no estimate ended by END within {} s",
                                limits.step.as_secs_f64()
                            )));
                        }
                        Some(0) => {
                            *gone = true;
                            return Err(ended(format!("the estimate after step {k}")));
                        }
                        Some(_) if line.trim_end() == END => break,
                        Some(_) => estimate.extend_from_slice(line.as_bytes()),
                    }
                    if estimate.len() > limits.run.stdout_bytes {
                        return Err(OnlineFailure::Run(Failure::OutputLimit {
                            stdout: limits.run.stdout_bytes,
                            stderr: limits.run.stderr_bytes,
                        }));
                    }
                }
                estimates.push((k, estimate));
            }
        }
        // The end of the input: the module exits.
        drop(to);
        Ok(())
    })
}

/// The epoch callback's trap: the time limit.
#[derive(Debug, thiserror::Error)]
#[error("time limit")]
struct TimedOut;

/// Why a run that ended in `e` failed. `stdout`: its buffer, where it has one
/// (an online run's stdout is a pipe the server reads as it goes).
fn failure(
    e: wasmtime::Error,
    memory_hit: bool,
    limits: &Limits,
    stdout: Option<&MemoryOutputPipe>,
    stderr: &MemoryOutputPipe,
) -> Failure {
    if e.downcast_ref::<TimedOut>().is_some() {
        return Failure::TimeLimit(limits.time);
    }
    // A limit the run reached explains an exit that followed it (a module
    // whose write failed at a full stdout exits with its own status).
    if memory_hit {
        return Failure::MemoryLimit(limits.memory_bytes);
    }
    let full = |pipe: &MemoryOutputPipe, cap: usize| pipe.contents().len() * 10 >= cap * 9;
    if format!("{e:#}").contains("beyond capacity")
        || stdout.is_some_and(|out| full(out, limits.stdout_bytes))
        || full(stderr, limits.stderr_bytes)
    {
        return Failure::OutputLimit { stdout: limits.stdout_bytes, stderr: limits.stderr_bytes };
    }
    if let Some(exit) = e.downcast_ref::<wasmtime_wasi::I32Exit>() {
        return Failure::Exit(exit.0);
    }
    let trap = match e.downcast_ref::<wasmtime::Trap>() {
        Some(t) => t.to_string(),
        None => format!("{e:#}"),
    };
    Failure::Trap(trap.lines().next().unwrap_or_default().to_owned())
}

/// A name from the module, shortened for a message.
fn clip(s: &str) -> String {
    let mut out: String = s.chars().filter(|c| !c.is_control()).take(80).collect();
    if s.chars().count() > 80 {
        out.push_str("...");
    }
    out
}

/// The server's reference solver as a WASI module: ../wasi's `gauss-newton`,
/// built by build.rs. `None` when the binary was built without the
/// wasm32-wasip1 target.
pub fn reference_module() -> Option<&'static [u8]> {
    #[cfg(mapbench_reference_wasm)]
    return Some(include_bytes!(concat!(env!("MAPBENCH_WASI_MODULES"), "/gauss-newton.wasm")));
    #[cfg(not(mapbench_reference_wasm))]
    return None;
}

/// An online reference solver's module (`code::OnlineReference::key`), built
/// by build.rs from ../wasi; `None` without the wasm32-wasip1 target.
pub fn online_reference_module(key: &str) -> Option<&'static [u8]> {
    #[cfg(mapbench_reference_wasm)]
    return match key {
        "incremental-batch" => Some(include_bytes!(concat!(env!("MAPBENCH_WASI_MODULES"), "/incremental-batch.wasm"))),
        "incremental-naive" => Some(include_bytes!(concat!(env!("MAPBENCH_WASI_MODULES"), "/incremental-naive.wasm"))),
        "incremental-smoothing" => {
            Some(include_bytes!(concat!(env!("MAPBENCH_WASI_MODULES"), "/incremental-smoothing.wasm")))
        }
        _ => None,
    };
    #[cfg(not(mapbench_reference_wasm))]
    return {
        let _ = key;
        None
    };
}
