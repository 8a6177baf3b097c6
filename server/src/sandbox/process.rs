//! Runs in child processes: a module's run, batch or online, in a `mapbench
//! sandbox-process` child, whose engine compiles without epoch interruption.
//!
//! Why: the epoch check that Cranelift puts at every loop header and function
//! entry is what lets a thread stop a module at its time limit, and it costs
//! the reference solver about 1.45x (BENCHMARKS section 9). A process can be
//! stopped from outside instead. The child runs the module on a thread of its
//! own and waits for it with the time limit; at the limit it sends what the
//! module had written (its log) and exits, which ends the module's thread.
//! An online run is driven by the child as the worker would drive it in its
//! own process (`Sandbox::run_online`), and when it stops short with the
//! module still running (a step over its limit) the child exits after its
//! reply too. The parent kills a child that has not answered a little after
//! the limit, so a run ends whatever the child does. So no module runs in
//! the worker's process, which holds the database.
//!
//! A child serves one run after another (its compiled modules kept by id), and
//! the parent keeps a few idle children for the next runs: a module is
//! compiled once per child, not once per run. A child whose run ended at a
//! limit, or that broke the protocol, is not used again.
//!
//! The protocol, on the child's stdin and stdout (lengths and numbers as
//! little-endian u64, `bytes` a length and then the bytes):
//! - request: its kind (`B` batch, `O` online), module id, memory limit,
//!   stdout limit, stderr limit, time limit in nanoseconds, the module as
//!   `bytes`; then for `B` the run's stdin as `bytes`; for `O` the per-step
//!   limit in nanoseconds, whether messages may quote the module (0 or 1),
//!   the stream and the checkpoints as JSON `bytes`;
//! - reply: `C` once the module is compiled (the run starts), or `I` and a
//!   message as `bytes` when it does not compile; after `C`, for `B`: `R`, the
//!   run's seconds (an f64's bits), its outcome as JSON `bytes`, its stdout and
//!   its stderr as `bytes`; for `O`: `O`, the seconds, whether the child
//!   stopped the run with the module still running (0 or 1: it exits after
//!   the reply), the outcome as JSON `bytes`, the number of steps timed and
//!   each one's seconds, the number of estimates and each one's step and
//!   `bytes`, the stderr as `bytes`.
//!
//! The parent trusts no length the child sends: the run's stdout and stderr
//! may be at most the run's limits, a message at most [`MESSAGE_LIMIT`], so a
//! child that broke out of its module cannot make the worker allocate more.
//! A child that ends during a run without its reply did not end by the
//! module (whose every failure the child reports): that is the host's error,
//! and the job is tried again.

use std::collections::VecDeque;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wasmtime::Module;
use wasmtime_wasi::p2::pipe::MemoryOutputPipe;

use mapbench_evaluator::online::Stream;

use super::{Failure, Limits, OnlineFailure, OnlineLimits, OnlineRun, Program, Run, Sandbox};

/// Idle children kept for later runs.
const IDLE: usize = 4;

/// Compiled modules a child keeps (the reference and a few submissions).
const MODULES: usize = 4;

/// How long a child may take to compile a module before it counts as stuck.
pub const COMPILE_LIMIT: Duration = Duration::from_secs(120);

/// How long after the time limit the parent waits for the child's own answer.
const GRACE: Duration = Duration::from_secs(2);

/// The protocol's version, given to the child on its command line: a binary
/// replaced under a running worker speaks its own, and refuses another.
pub const PROTOCOL: u32 = 2;

/// The longest outcome or compile message a child may send.
const MESSAGE_LIMIT: usize = 1 << 20;

/// How long the parent waits for a child that ended its replies to exit, to
/// say how it ended.
const EXIT_WAIT: Duration = Duration::from_secs(1);

/// How often a child looks whether its parent is still there (a child
/// whose worker died stops its run instead of loading the machine).
const PARENT_CHECK: Duration = Duration::from_millis(100);

/// The children of one sandbox: how to start one, and the idle ones.
pub(super) struct Children {
    exe: PathBuf,
    idle: Mutex<Vec<Proc>>,
    /// How long a child may take to read a run, and then again to compile its module.
    compile_limit: Duration,
}

/// One child, with a thread that reads its replies.
struct Proc {
    child: Child,
    stdin: BufWriter<ChildStdin>,
    replies: Receiver<Reply>,
    /// The current run's limits on its reply, read by the reply thread.
    caps: Arc<Caps>,
}

/// What a reply may hold: stdout (or each estimate) and stderr bytes, steps
/// timed, estimates.
#[derive(Default)]
struct Caps(Mutex<[usize; 4]>);

impl Caps {
    fn set(&self, caps: [usize; 4]) {
        *self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = caps;
    }

    fn get(&self) -> [usize; 4] {
        *self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// A run's request, as the child reads it.
enum Request<'a> {
    Batch { stdin: &'a [u8] },
    Online { stream: &'a Stream, checkpoints: &'a [usize], step: Duration, quote: bool },
}

enum Reply {
    Compiled,
    Invalid(String),
    Done(Run),
    /// An online run's result, and whether the child stopped it with the
    /// module still running (the child has exited then).
    Online(OnlineRun, bool),
    /// The child's stdout ended or broke the protocol (why).
    Ended(String),
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Killed even when idle: a child holds nothing that outlives it.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Children {
    pub(super) fn new(exe: PathBuf, compile_limit: Duration) -> Children {
        Children { exe, idle: Mutex::new(Vec::new()), compile_limit }
    }

    fn spawn(&self) -> Result<Proc, String> {
        let mut child = Command::new(&self.exe)
            .args(["sandbox-process", "--protocol", &PROTOCOL.to_string()])
            .env_clear()
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("starting the sandbox process {}: {e}", self.exe.display()))?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill().and_then(|()| child.wait());
            return Err("the sandbox process has no pipes".into());
        };
        let (send, replies) = std::sync::mpsc::channel();
        let caps = Arc::new(Caps::default());
        let caps_ = caps.clone();
        std::thread::Builder::new()
            .name("sandbox-replies".into())
            .spawn(move || {
                let mut from = BufReader::new(stdout);
                loop {
                    let reply = read_reply(&mut from, &caps_).unwrap_or_else(Reply::Ended);
                    let ended = matches!(reply, Reply::Ended(_));
                    if send.send(reply).is_err() || ended {
                        break;
                    }
                }
            })
            .map_err(|e| {
                let _ = child.kill().and_then(|()| child.wait());
                format!("starting the sandbox's reader: {e}")
            })?;
        Ok(Proc { child, stdin: BufWriter::new(stdin), replies, caps })
    }

    /// Runs `program` in a child. `Err`: the host could not run it (no child,
    /// a child that failed before the run began or ended during it without its
    /// reply), not the module's failure.
    pub(super) fn run(&self, program: &Program, stdin: &[u8], limits: &Limits) -> Result<Run, String> {
        let proc = match self.start(program, limits, &Request::Batch { stdin })? {
            Ok(proc) => proc,
            Err(why) => return Ok(Run::refused(why)),
        };
        let started = Instant::now();
        let run = match proc.replies.recv_timeout(limits.time + GRACE) {
            Ok(Reply::Done(run)) => run,
            Ok(Reply::Ended(why)) => return Err(proc.ended(&why)),
            Ok(_) => return Err(proc.ended("it answered out of turn")),
            Err(RecvTimeoutError::Timeout) => Run {
                stdout: Vec::new(),
                stderr: Vec::new(),
                seconds: started.elapsed().as_secs_f64(),
                outcome: Err(Failure::TimeLimit(limits.time)),
            },
            Err(RecvTimeoutError::Disconnected) => return Err(proc.ended("its replies stopped")),
        };
        // A child that stopped a run at its time limit has exited: it is not
        // kept (dropping one kills and reaps it).
        if !matches!(run.outcome, Err(Failure::TimeLimit(_))) {
            self.keep(proc);
        }
        Ok(run)
    }

    /// Runs `program` online in a child (`Sandbox::run_online`). `Err` as for [`Children::run`].
    pub(super) fn run_online(
        &self,
        program: &Program,
        stream: &Stream,
        checkpoints: &[usize],
        limits: &OnlineLimits,
        quote: bool,
    ) -> Result<OnlineRun, String> {
        let request = Request::Online { stream, checkpoints, step: limits.step, quote };
        let proc = match self.start(program, &limits.run, &request)? {
            Ok(proc) => proc,
            Err(why) => return Ok(OnlineRun::failed(OnlineFailure::Run(Failure::Compile(why)))),
        };
        let started = Instant::now();
        let (run, stopped) = match proc.replies.recv_timeout(limits.run.time + GRACE) {
            Ok(Reply::Online(run, stopped)) => (run, stopped),
            Ok(Reply::Ended(why)) => return Err(proc.ended(&why)),
            Ok(_) => return Err(proc.ended("it answered out of turn")),
            Err(RecvTimeoutError::Timeout) => {
                let mut run = OnlineRun::failed(OnlineFailure::Run(Failure::TimeLimit(limits.run.time)));
                run.seconds = started.elapsed().as_secs_f64();
                (run, true)
            }
            Err(RecvTimeoutError::Disconnected) => return Err(proc.ended("its replies stopped")),
        };
        // A child that stopped its run with the module still running has exited.
        if !stopped {
            self.keep(proc);
        }
        Ok(run)
    }

    /// A child that has compiled `program` and started the run, or (inside)
    /// the child's reason why it could not compile it: the module's failure,
    /// and the first place it shows, since the worker does not compile
    /// modules. An idle child that has gone since (killed from outside, say) is
    /// replaced once by a fresh one.
    fn start(&self, program: &Program, limits: &Limits, request: &Request) -> Result<Result<Proc, String>, String> {
        let idle = self.idle.lock().map_err(|_| "the sandbox's pool is poisoned".to_owned())?.pop();
        let started = match idle.map(|p| start_run(p, program, limits, request, self.compile_limit)) {
            Some(Ok(started)) => started,
            Some(Err(_)) | None => start_run(self.spawn()?, program, limits, request, self.compile_limit)?,
        };
        Ok(match started {
            Started::Running(proc) => Ok(proc),
            Started::Refused(proc, why) => {
                // A child that answered is fine, and serves the next run.
                if let Some(proc) = proc {
                    self.keep(proc);
                }
                Err(why)
            }
        })
    }

    /// Keeps a child for later runs, if fewer than [`IDLE`] are idle.
    fn keep(&self, proc: Proc) {
        if let Ok(mut idle) = self.idle.lock()
            && idle.len() < IDLE
        {
            idle.push(proc);
        }
    }
}

impl Proc {
    /// The host's error for a child that ended during a run without its
    /// reply (`why`: what the reply thread saw), with how the process ended:
    /// a signal the parent did not send is the host's (its out-of-memory
    /// killer, an operator), never the module's, whose failures the child reports.
    fn ended(mut self, why: &str) -> String {
        let waited = Instant::now();
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(status)) => break Some(status),
                Ok(None) if waited.elapsed() < EXIT_WAIT => std::thread::sleep(Duration::from_millis(10)),
                Ok(None) | Err(_) => break None,
            }
        };
        let how = match status.map(|s| (s.code(), std::os::unix::process::ExitStatusExt::signal(&s))) {
            Some((_, Some(signal))) => format!("it was killed by signal {signal}"),
            Some((Some(code), _)) => format!("it exited with status {code}"),
            _ => "it did not exit, and was killed".to_owned(),
        };
        format!("the sandbox process ended during the run without its result ({why}; {how})")
    }
}

/// A child that has the run.
enum Started {
    /// It compiled the module and runs it.
    Running(Proc),
    /// It could not compile the module (why), and is kept if it answered
    /// (`None`: it was still compiling at the limit, and is killed).
    Refused(Option<Proc>, String),
}

/// Sends the run to `proc` and waits until it has compiled the module, at
/// most `compile_limit` for each.
fn start_run(
    mut proc: Proc,
    program: &Program,
    limits: &Limits,
    request: &Request,
    compile_limit: Duration,
) -> Result<Started, String> {
    // Before the request: the reply thread reads the run's reply with them.
    let (steps, estimates) = match request {
        Request::Batch { .. } => (0, 0),
        Request::Online { stream, checkpoints, .. } => (stream.steps.len(), checkpoints.len()),
    };
    proc.caps.set([limits.stdout_bytes, limits.stderr_bytes, steps, estimates]);
    // Written from a thread of its own, so that a child that stops reading
    // cannot hold this one: at the limit the child is killed, which ends the write.
    let written = std::thread::scope(|s| {
        let (done, wrote) = std::sync::mpsc::channel();
        let to = &mut proc.stdin;
        s.spawn(move || {
            let _ = done.send(write_request(to, program, limits, request));
        });
        match wrote.recv_timeout(compile_limit) {
            Ok(result) => result.map_err(|e| format!("sending the run to the sandbox process: {e}")),
            Err(_) => {
                let _ = proc.child.kill();
                Err("the sandbox process did not read the run in time".to_owned())
            }
        }
    });
    written?;
    match proc.replies.recv_timeout(compile_limit) {
        Ok(Reply::Compiled) => Ok(Started::Running(proc)),
        Ok(Reply::Invalid(e)) => Ok(Started::Refused(Some(proc), e)),
        Ok(Reply::Ended(why)) => Err(format!("the sandbox process ended before the run: {why}")),
        Ok(Reply::Done(_) | Reply::Online(..)) => Err("the sandbox process answered out of turn".into()),
        // The module's: compiling a module of the upload's size takes seconds.
        Err(RecvTimeoutError::Timeout) => {
            Ok(Started::Refused(None, format!("it did not compile within {} s", compile_limit.as_secs_f64())))
        }
        Err(RecvTimeoutError::Disconnected) => Err("the sandbox process's replies stopped before the run".into()),
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

fn write_request(to: &mut impl Write, program: &Program, limits: &Limits, request: &Request) -> std::io::Result<()> {
    to.write_all(match request {
        Request::Batch { .. } => b"B",
        Request::Online { .. } => b"O",
    })?;
    let (memory, stdout, stderr) = (limits.memory_bytes as u64, limits.stdout_bytes as u64, limits.stderr_bytes as u64);
    for n in [program.id, memory, stdout, stderr, nanos(limits.time)] {
        to.write_all(&n.to_le_bytes())?;
    }
    write_bytes(to, &program.bytes)?;
    match request {
        Request::Batch { stdin } => write_bytes(to, stdin)?,
        Request::Online { stream, checkpoints, step, quote } => {
            to.write_all(&nanos(*step).to_le_bytes())?;
            to.write_all(&u64::from(*quote).to_le_bytes())?;
            write_bytes(to, &serde_json::to_vec(stream)?)?;
            write_bytes(to, &serde_json::to_vec(checkpoints)?)?;
        }
    }
    to.flush()
}

fn write_bytes(to: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
    to.write_all(&(bytes.len() as u64).to_le_bytes())?;
    to.write_all(bytes)
}

fn read_u64(from: &mut impl Read) -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    from.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}

/// A length of at most `limit`, then as many bytes (read as they come, so a
/// wrong length ends at the end of the stream rather than in one huge allocation).
fn read_bytes(from: &mut impl Read, limit: usize) -> std::io::Result<Vec<u8>> {
    let n = read_count(from, limit)?;
    let mut bytes = Vec::new();
    let read = from.take(n as u64).read_to_end(&mut bytes)?;
    if read != n {
        return Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "the stream ended inside a message"));
    }
    Ok(bytes)
}

/// A count or a length of at most `limit`.
fn read_count(from: &mut impl Read, limit: usize) -> std::io::Result<usize> {
    let n = read_u64(from)?;
    match usize::try_from(n) {
        Ok(n) if n <= limit => Ok(n),
        _ => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("a message of {n} bytes or items, over its limit of {limit}"),
        )),
    }
}

/// One reply; `caps`: the current run's limits on it, read once the reply has
/// begun (the parent sets them before it sends the request the reply answers).
fn read_reply(from: &mut impl Read, caps: &Caps) -> Result<Reply, String> {
    let mut tag = [0u8; 1];
    from.read_exact(&mut tag).map_err(|e| format!("reading its reply: {e}"))?;
    let [stdout_cap, stderr_cap, steps_cap, estimates_cap] = caps.get();
    let io = |e: std::io::Error| format!("reading its reply: {e}");
    let float = |from: &mut _| read_u64(from).map(f64::from_bits).map_err(io);
    match tag[0] {
        b'C' => Ok(Reply::Compiled),
        b'I' => Ok(Reply::Invalid(String::from_utf8_lossy(&read_bytes(from, MESSAGE_LIMIT).map_err(io)?).into_owned())),
        b'R' => {
            let seconds = float(from)?;
            let outcome: Result<(), Failure> = serde_json::from_slice(&read_bytes(from, MESSAGE_LIMIT).map_err(io)?)
                .map_err(|e| format!("its outcome: {e}"))?;
            let stdout = read_bytes(from, stdout_cap).map_err(io)?;
            let stderr = read_bytes(from, stderr_cap).map_err(io)?;
            Ok(Reply::Done(Run { stdout, stderr, seconds, outcome }))
        }
        b'O' => {
            let seconds = float(from)?;
            let stopped = read_u64(from).map_err(io)? != 0;
            let outcome: Result<(), OnlineFailure> =
                serde_json::from_slice(&read_bytes(from, MESSAGE_LIMIT).map_err(io)?)
                    .map_err(|e| format!("its outcome: {e}"))?;
            let steps = read_count(from, steps_cap).map_err(io)?;
            let step_seconds = (0..steps).map(|_| float(from)).collect::<Result<Vec<_>, _>>()?;
            let estimates = (0..read_count(from, estimates_cap).map_err(io)?)
                .map(|_| Ok((read_count(from, usize::MAX).map_err(io)?, read_bytes(from, stdout_cap).map_err(io)?)))
                .collect::<Result<Vec<_>, String>>()?;
            let stderr = read_bytes(from, stderr_cap).map_err(io)?;
            Ok(Reply::Online(OnlineRun { step_seconds, estimates, stderr, seconds, outcome }, stopped))
        }
        other => Err(format!("an unknown reply {other:#04x}")),
    }
}

/// The child's side (`mapbench sandbox-process`): serves runs read from stdin
/// until it ends, each reply on stdout. Returns at the end of its input; a
/// run stopped with its module still running ends the process (see the module's comment).
pub fn serve(protocol: u32) -> Result<(), String> {
    if protocol != PROTOCOL {
        return Err(format!("the sandbox process speaks protocol {PROTOCOL}, not {protocol}: another build"));
    }
    let sandbox = Sandbox::for_child()?;
    // A child whose worker died stops whatever it runs (nobody will read the
    // result) instead of loading the machine until the run's limit.
    let parent = std::os::unix::process::parent_id();
    std::thread::Builder::new()
        .name("sandbox-parent".into())
        .spawn(move || {
            loop {
                std::thread::sleep(PARENT_CHECK);
                if std::os::unix::process::parent_id() != parent {
                    std::process::exit(1);
                }
            }
        })
        .map_err(|e| format!("the sandbox process: starting its watch of the parent: {e}"))?;
    let mut modules: VecDeque<(u64, Module)> = VecDeque::new();
    // And the modules it could not compile, with why: not tried again on the next dataset.
    let mut refused: VecDeque<(u64, String)> = VecDeque::new();
    let mut from = BufReader::new(std::io::stdin().lock());
    let mut to = BufWriter::new(std::io::stdout().lock());
    let io = |e: std::io::Error| format!("the sandbox process: {e}");
    loop {
        let mut kind = [0u8; 1];
        match from.read_exact(&mut kind) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(io(e)),
        }
        let mut n = [0u64; 5];
        for x in &mut n {
            *x = read_u64(&mut from).map_err(io)?;
        }
        let size = |x: u64| usize::try_from(x).unwrap_or(usize::MAX);
        let [id, memory, stdout, stderr, time] = n;
        let limits = Limits {
            memory_bytes: size(memory),
            stdout_bytes: size(stdout),
            stderr_bytes: size(stderr),
            time: Duration::from_nanos(time),
        };
        // The parent is trusted: its lengths are what it sends.
        let bytes = read_bytes(&mut from, usize::MAX).map_err(io)?;
        let run = match &kind {
            b"B" => Requested::Batch(read_bytes(&mut from, usize::MAX).map_err(io)?),
            b"O" => {
                let step = Duration::from_nanos(read_u64(&mut from).map_err(io)?);
                let quote = read_u64(&mut from).map_err(io)? != 0;
                let json = |e: serde_json::Error| format!("the sandbox process: the request: {e}");
                let stream = serde_json::from_slice(&read_bytes(&mut from, usize::MAX).map_err(io)?).map_err(json)?;
                let checkpoints =
                    serde_json::from_slice(&read_bytes(&mut from, usize::MAX).map_err(io)?).map_err(json)?;
                Requested::Online { stream, checkpoints, limits: OnlineLimits { run: limits, step }, quote }
            }
            other => return Err(format!("the sandbox process: an unknown request {:#04x}", other[0])),
        };
        let compiled = match (modules.iter().find(|(k, _)| *k == id), refused.iter().find(|(k, _)| *k == id)) {
            (Some((_, m)), _) => Ok(m.clone()),
            (None, Some((_, why))) => Err(why.clone()),
            (None, None) => {
                let compiled = sandbox.compile_here(&bytes).map_err(|e| e.0);
                match &compiled {
                    Ok(m) => remember(&mut modules, id, m.clone()),
                    Err(why) => remember(&mut refused, id, why.clone()),
                }
                compiled
            }
        };
        let module = match compiled {
            Ok(m) => m,
            Err(why) => {
                to.write_all(b"I").map_err(io)?;
                write_bytes(&mut to, why.as_bytes()).map_err(io)?;
                to.flush().map_err(io)?;
                continue;
            }
        };
        to.write_all(b"C").and_then(|()| to.flush()).map_err(io)?;
        let stopped = match run {
            Requested::Batch(stdin) => {
                let (run, stopped) = run_bounded(&sandbox, module, stdin, limits)?;
                write_batch(&mut to, &run).map_err(io)?;
                stopped
            }
            Requested::Online { stream, checkpoints, limits, quote } => {
                let (run, stopped) = sandbox.run_online_with(module, &stream, &checkpoints, &limits, quote);
                write_online(&mut to, &run, stopped).map_err(io)?;
                stopped
            }
        };
        to.flush().map_err(io)?;
        if stopped {
            // The module's thread is still running: only the end of the process stops it.
            std::process::exit(0);
        }
    }
}

/// Keeps `value` by `id`, forgetting the oldest past [`MODULES`].
fn remember<T>(kept: &mut VecDeque<(u64, T)>, id: u64, value: T) {
    if kept.len() == MODULES {
        kept.pop_front();
    }
    kept.push_back((id, value));
}

/// A request's run, as the child read it.
enum Requested {
    Batch(Vec<u8>),
    Online { stream: Stream, checkpoints: Vec<usize>, limits: OnlineLimits, quote: bool },
}

fn write_batch(to: &mut impl Write, run: &Run) -> std::io::Result<()> {
    to.write_all(b"R")?;
    to.write_all(&run.seconds.to_bits().to_le_bytes())?;
    write_bytes(to, &serde_json::to_vec(&run.outcome)?)?;
    write_bytes(to, &run.stdout)?;
    write_bytes(to, &run.stderr)
}

fn write_online(to: &mut impl Write, run: &OnlineRun, stopped: bool) -> std::io::Result<()> {
    to.write_all(b"O")?;
    to.write_all(&run.seconds.to_bits().to_le_bytes())?;
    to.write_all(&u64::from(stopped).to_le_bytes())?;
    write_bytes(to, &serde_json::to_vec(&run.outcome)?)?;
    to.write_all(&(run.step_seconds.len() as u64).to_le_bytes())?;
    for s in &run.step_seconds {
        to.write_all(&s.to_bits().to_le_bytes())?;
    }
    to.write_all(&(run.estimates.len() as u64).to_le_bytes())?;
    for (step, estimate) in &run.estimates {
        to.write_all(&(*step as u64).to_le_bytes())?;
        write_bytes(to, estimate)?;
    }
    write_bytes(to, &run.stderr)
}

/// Runs the module on a thread of its own and waits for it up to the time
/// limit; true when it was still running then (its output so far is the run's).
fn run_bounded(sandbox: &Sandbox, module: Module, stdin: Vec<u8>, limits: Limits) -> Result<(Run, bool), String> {
    let stderr = MemoryOutputPipe::new(limits.stderr_bytes);
    let (send, done) = std::sync::mpsc::channel();
    let (sandbox_, out, err) = (sandbox.clone(), MemoryOutputPipe::new(limits.stdout_bytes), stderr.clone());
    let started = Instant::now();
    std::thread::Builder::new()
        .name("sandbox-run".into())
        .spawn(move || {
            let _ = send.send(sandbox_.run_with(&module, stdin, &limits, out, err));
        })
        .map_err(|e| format!("the sandbox process: starting the run: {e}"))?;
    let waited = done.recv_timeout(limits.time);
    // Its log only: a failed run's stdout is not read, and at the limit the
    // log must reach the parent before the parent's own limit.
    let failed = |failure| Run {
        stdout: Vec::new(),
        stderr: stderr.contents().to_vec(),
        seconds: started.elapsed().as_secs_f64(),
        outcome: Err(failure),
    };
    Ok(match waited {
        Ok(run) => (run, false),
        // The run's thread ended without a result: it panicked (and is gone).
        Err(RecvTimeoutError::Disconnected) => (failed(Failure::Trap("the module's thread panicked".into())), false),
        Err(RecvTimeoutError::Timeout) => (failed(Failure::TimeLimit(limits.time)), true),
    })
}
