//! Code submissions: the sandbox on its own (the reference module against
//! the native solver, and modules that loop, hog memory or reach for files),
//! then through a real server: the WASI baseline row, a code submission over
//! the API and the web form, per-dataset failures, refusals, and a suite
//! whose problems are hidden.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::time::{Duration, Instant};

use common::{TestServer, code_limits, post_submission, sandboxes, wait_scored, wasi_module};
use mapbench::model::Accepts;
use mapbench::sandbox::{Failure, Limits, Sandbox};
use mapbench_evaluator::formats::write_problem;
use mapbench_evaluator::solve::{reference_options, solve};
use mapbench_evaluator::{Format, Named, evaluate, read_estimate, read_problem};
use serde_json::{Value, json};

fn chi2(problem: &mapbench_evaluator::PoseGraph, posterior: &[u8]) -> f64 {
    let e = read_estimate("posterior", posterior, None).unwrap();
    evaluate(problem, Named { name: "posterior", estimate: &e }, None, None).unwrap().chi2.total
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs())
}

/// The embedded reference module reaches the native solver's chi2 on
/// generated problems (2D and 3D) and on the real datasets when present.
#[test]
fn the_reference_module_reaches_the_native_chi2() {
    let bytes = mapbench::sandbox::reference_module()
        .expect("built with the WASI reference solver (rustup target add wasm32-wasip1)");
    assert_eq!(bytes, wasi_module("gauss-newton").as_slice(), "the embedded module is the one build.rs built");
    let mut problems = Vec::new();
    let g = mapbench_evaluator::generate::manhattan(&mapbench_evaluator::generate::ManhattanConfig {
        poses: 300,
        seed: 7,
        ..Default::default()
    })
    .unwrap();
    problems.push(("manhattan-300".to_owned(), write_problem(&g.problem).into_bytes()));
    let s = mapbench_evaluator::generate::sphere(&mapbench_evaluator::generate::SphereConfig {
        poses: 200,
        seed: 8,
        ..Default::default()
    })
    .unwrap();
    problems.push(("sphere-200".to_owned(), write_problem(&s.problem).into_bytes()));
    match common::datasets_dir() {
        Some(dir) => {
            for name in ["2d/m3500_carlone.g2o", "3d/sphere2500.g2o"] {
                problems.push((name.to_owned(), std::fs::read(dir.join(name)).unwrap()));
            }
        }
        None => eprintln!("the_reference_module_reaches_the_native_chi2: no datasets dir, generated problems only"),
    }
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(bytes).unwrap();
        for (name, bytes) in &problems {
            let problem = read_problem(name, bytes, Some(Format::G2o)).unwrap();
            let native = solve(&problem, &reference_options());
            let run = sandbox.run(&module, bytes.clone(), &Limits::default()).unwrap();
            assert_eq!(run.outcome, Ok(()), "{name} {how}: {}", String::from_utf8_lossy(&run.stderr));
            let wasi = chi2(&problem, &run.stdout);
            let close = relative(wasi, native.report.chi2) < 1e-9;
            assert!(close, "{name} {how}: WASI chi2 {wasi}, native {}", native.report.chi2);
            assert!(native.report.chi2 < native.report.chi2_initial, "{name}: the solver moved nothing");
            let log = String::from_utf8_lossy(&run.stderr);
            assert!(log.contains("gauss-newton:") && log.contains("iterations"), "{name} {how}: {log}");
        }
    }
}

#[test]
fn a_module_that_loops_forever_is_stopped_at_its_time_limit() {
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(&wasi_module("spin")).unwrap();
        let limits = Limits { time: Duration::from_millis(700), ..code_limits() };
        let t = Instant::now();
        let run = sandbox.run(&module, Vec::new(), &limits).unwrap();
        assert_eq!(run.outcome, Err(Failure::TimeLimit(limits.time)), "{how}");
        // At the limit, not at the parent's backstop two seconds later (2.7 s):
        // the bound leaves a loaded machine 1.5 s of slack and stays clear of it.
        let stopped = run.seconds >= 0.7 && run.seconds < 2.2 && t.elapsed() < Duration::from_secs(10);
        assert!(stopped, "{how}: stopped after {} s ({:?} here)", run.seconds, t.elapsed());
        // What it wrote before the limit is kept, as its log.
        assert!(String::from_utf8_lossy(&run.stderr).contains("spin: looping forever"), "{how}");
        assert!(run.outcome.unwrap_err().to_string().contains("time limit of 0.7 s"), "{how}");
        // The sandbox runs the next module as if nothing happened (a child
        // stopped at the limit is gone, another one is started).
        let identity = sandbox.compile(&wasi_module("identity")).unwrap();
        let run = sandbox.run(&identity, b"VERTEX_SE2 0 1 2 0.5\n".to_vec(), &limits).unwrap();
        assert_eq!((run.outcome, run.stdout.as_slice()), (Ok(()), &b"VERTEX_SE2 0 1 2 0.5\n"[..]), "{how}");
    }
}

#[test]
fn a_module_that_writes_too_much_is_stopped_at_the_output_limit() {
    let vertices: String = (0..200).map(|k| format!("VERTEX_SE2 {k} 0 0 0\n")).collect();
    for (how, sandbox) in sandboxes() {
        let identity = sandbox.compile(&wasi_module("identity")).unwrap();
        let limits = Limits { stdout_bytes: 1 << 10, ..code_limits() };
        let run = sandbox.run(&identity, vertices.clone().into_bytes(), &limits).unwrap();
        assert_eq!(run.outcome, Err(Failure::OutputLimit { stdout: 1 << 10, stderr: limits.stderr_bytes }), "{how}");
        // Within the limit, the same module and sandbox run as usual.
        let few: String = vertices.lines().take(5).map(|l| format!("{l}\n")).collect();
        let run = sandbox.run(&identity, few.clone().into_bytes(), &limits).unwrap();
        assert_eq!((run.outcome, run.stdout.as_slice()), (Ok(()), few.as_bytes()), "{how}");
    }
}

/// Several threads share one sandbox's children, each run with its own
/// input and output; more programs than a child keeps compiled are compiled
/// again when they come back.
#[test]
fn runs_from_several_threads_share_the_children_and_their_compiled_modules() {
    let sandbox = Sandbox::with_children(env!("CARGO_BIN_EXE_mapbench").into()).unwrap();
    let (identity, garble) = (wasi_module("identity"), wasi_module("garble"));
    // Each compile is another program to a child (its own id), as two
    // submissions of one module are; two modules in turn, so that a child
    // that ran the wrong one would print the wrong lines.
    let programs: Vec<_> =
        (0..6).map(|k| (k % 2 == 1, sandbox.compile(if k % 2 == 0 { &identity } else { &garble }).unwrap())).collect();
    std::thread::scope(|s| {
        for t in 0..4 {
            let (sandbox, programs) = (&sandbox, &programs);
            s.spawn(move || {
                for (k, (garbles, program)) in programs.iter().chain(&programs[..2]).enumerate() {
                    let input = format!("VERTEX_SE2 {t} {k} 0 0\n");
                    let run = sandbox.run(program, input.clone().into_bytes(), &code_limits()).unwrap();
                    let expected = if *garbles { format!("VERTEX_SE2 {input}") } else { input };
                    assert_eq!((run.outcome, run.stdout), (Ok(()), expected.into_bytes()), "thread {t}, program {k}");
                }
            });
        }
    });
}

/// The parent's own limit: a child process that says it compiled the module
/// and then never answers is killed a little after the time limit, and one
/// that cannot be started is the host's error, not the module's failure.
#[test]
fn a_child_process_that_does_not_answer_is_killed_and_one_that_is_missing_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let mute = dir.path().join("mute");
    // Reads the request (so the parent's write ends), claims the compile, then sleeps.
    // (A background job's stdin is /dev/null unless given another descriptor.)
    std::fs::write(&mute, "#!/bin/sh\nexec 3<&0\n/bin/cat <&3 > /dev/null &\nprintf C\nexec /bin/sleep 60\n").unwrap();
    std::fs::set_permissions(&mute, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let sandbox = Sandbox::with_children(mute).unwrap();
    let module = sandbox.compile(&wasi_module("identity")).unwrap();
    let limits = Limits { time: Duration::from_millis(300), ..code_limits() };
    let t = Instant::now();
    let run = sandbox.run(&module, b"VERTEX_SE2 0 0 0 0\n".to_vec(), &limits).unwrap();
    assert_eq!(run.outcome, Err(Failure::TimeLimit(limits.time)));
    assert!(t.elapsed() < Duration::from_secs(10), "killed after {:?}", t.elapsed());
    assert!(run.stdout.is_empty() && run.stderr.is_empty());

    let missing = Sandbox::with_children(dir.path().join("no-such-binary")).unwrap();
    let module = missing.compile(&wasi_module("identity")).unwrap();
    let e = missing.run(&module, Vec::new(), &limits).unwrap_err();
    assert!(e.contains("starting the sandbox process") && e.contains("no-such-binary"), "{e}");
}

/// A fake sandbox process from a shell script: it reads the request, then
/// does `then`.
fn fake_child(dir: &std::path::Path, name: &str, then: &str) -> Sandbox {
    Sandbox::with_children(fake_child_script(dir, name, then)).unwrap()
}

fn fake_child_script(dir: &std::path::Path, name: &str, then: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, format!("#!/bin/sh\nexec 3<&0\n/bin/cat <&3 > /dev/null &\n{then}\n")).unwrap();
    std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    path
}

/// A child still compiling a module at the compile limit (120 s on a host)
/// fails that run, as the module's failure (a module of the upload's size
/// compiles in seconds), and is killed; the run does not wait longer.
#[test]
fn a_module_still_compiling_at_the_limit_fails_its_run_and_its_child_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let pid_file = dir.path().join("pid");
    let silent =
        fake_child_script(dir.path(), "silent", &format!("echo $$ > {}; exec /bin/sleep 60", pid_file.display()));
    let sandbox = Sandbox::with_children_and_compile_limit(silent, Duration::from_secs(1)).unwrap();
    let module = sandbox.compile(&wasi_module("identity")).unwrap();
    let t = Instant::now();
    let run = sandbox.run(&module, b"VERTEX_SE2 0 0 0 0\n".to_vec(), &code_limits()).unwrap();
    let took = t.elapsed();
    assert_eq!(run.outcome, Err(Failure::Compile("it did not compile within 1 s".into())));
    assert!(took >= Duration::from_secs(1) && took < Duration::from_secs(6), "answered after {took:?}");
    // (A child killed before its shell wrote the file has gone too.)
    if let Ok(pid) = std::fs::read_to_string(&pid_file).map(|p| p.trim().to_owned())
        && !pid.is_empty()
    {
        assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists(), "the child {pid} still runs");
    }
}

/// A child that dies during a run (the host's out-of-memory killer, an
/// operator's kill) is the host's error, so the job is tried again, not the
/// module's failure; and a child whose reply claims more output than the
/// run's limits is refused before the parent allocates it.
#[test]
fn a_child_process_killed_during_a_run_or_answering_too_much_is_the_hosts_error() {
    let dir = tempfile::tempdir().unwrap();
    let input = b"VERTEX_SE2 0 0 0 0\n".to_vec();

    let killed = fake_child(dir.path(), "killed", "printf C; kill -9 $$");
    let module = killed.compile(&wasi_module("identity")).unwrap();
    let e = killed.run(&module, input.clone(), &code_limits()).unwrap_err();
    assert!(e.contains("ended during the run") && e.contains("killed by signal 9"), "{e}");

    let exited = fake_child(dir.path(), "exited", "printf C; exit 3");
    let module = exited.compile(&wasi_module("identity")).unwrap();
    let e = exited.run(&module, input.clone(), &code_limits()).unwrap_err();
    assert!(e.contains("ended during the run") && e.contains("exited with status 3"), "{e}");

    // A reply: 'R', the seconds (0.0), the outcome `{"Ok":null}`, then a
    // stdout length of 2^62 bytes, which no limit allows.
    let reply =
        r#"printf C; printf 'R\0\0\0\0\0\0\0\0\013\0\0\0\0\0\0\0{"Ok":null}\0\0\0\0\0\0\0\100'; exec /bin/sleep 60"#;
    let boastful = fake_child(dir.path(), "boastful", reply);
    let module = boastful.compile(&wasi_module("identity")).unwrap();
    let t = Instant::now();
    let e = boastful.run(&module, input, &code_limits()).unwrap_err();
    assert!(e.contains("over its limit of") && e.contains(&code_limits().stdout_bytes.to_string()), "{e}");
    assert!(t.elapsed() < Duration::from_secs(10), "answered after {:?}", t.elapsed());
}

/// With children, the worker only checks a module, and each child compiles
/// it: a child that cannot (an engine's limit the check does not see) makes
/// that run the module's failure, with the child's reason, not the host's error.
#[test]
fn a_module_a_child_cannot_compile_is_the_modules_failure() {
    let dir = tempfile::tempdir().unwrap();
    let refusing =
        fake_child(dir.path(), "refusing", r"printf 'I\017\0\0\0\0\0\0\0too many locals'; exec /bin/sleep 60");
    let module = refusing.compile(&wasi_module("identity")).unwrap();
    let run = refusing.run(&module, b"VERTEX_SE2 0 0 0 0\n".to_vec(), &code_limits()).unwrap();
    assert_eq!(run.outcome, Err(Failure::Compile("too many locals".into())));
    assert_eq!(run.outcome.unwrap_err().to_string(), "was refused by the sandbox: too many locals");
}

#[test]
fn a_module_that_sleeps_is_refused_the_sleep_not_left_waiting_in_the_host() {
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(&wasi_module("nap")).unwrap();
        let t = Instant::now();
        let run = sandbox.run(&module, Vec::new(), &code_limits()).unwrap();
        assert!(t.elapsed() < Duration::from_secs(3), "{how}: the sleep held the run for {:?}", t.elapsed());
        let log = String::from_utf8_lossy(&run.stderr);
        assert!(matches!(run.outcome, Err(Failure::Trap(_))), "{how}: {:?}: {log}", run.outcome);
        assert!(log.contains("nap: sleeping") && !log.contains("nap: awake"), "{how}: {log}");
    }
}

#[test]
fn a_module_that_allocates_too_much_fails_cleanly_and_the_sandbox_goes_on() {
    for (how, sandbox) in sandboxes() {
        let hog = sandbox.compile(&wasi_module("hog")).unwrap();
        let limits = Limits { memory_bytes: 200 << 20, ..code_limits() };
        let run = sandbox.run(&hog, Vec::new(), &limits).unwrap();
        let log = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.outcome, Err(Failure::MemoryLimit(200 << 20)), "{how}: {log}");
        assert!(log.contains("hog: 128 MiB held") && !log.contains("hog: 256 MiB held"), "{how}: {log}");
        // The same sandbox runs the next module as if nothing happened.
        let identity = sandbox.compile(&wasi_module("identity")).unwrap();
        for _ in 0..2 {
            let run = sandbox.run(&identity, b"VERTEX_SE2 0 1 2 0.5\n".to_vec(), &limits).unwrap();
            assert_eq!(run.outcome, Ok(()), "{how}");
            assert_eq!(run.stdout, b"VERTEX_SE2 0 1 2 0.5\n", "{how}");
        }
    }
}

#[test]
fn a_module_that_opens_a_file_gets_an_error_not_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let secret = dir.path().join("truth.g2o");
    std::fs::write(&secret, "VERTEX_SE2 0 4.2 4.2 0.42 the-secret-truth\n").unwrap();
    let problem = format!("# peek: {}\nVERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n", secret.display());
    // The host has environment variables; the module sees none.
    assert!(std::env::vars_os().count() > 0);
    for (how, sandbox) in sandboxes() {
        let module = sandbox.compile(&wasi_module("peek")).unwrap();
        let run = sandbox.run(&module, problem.clone().into_bytes(), &code_limits()).unwrap();
        assert_eq!(run.outcome, Ok(()), "{how}");
        let log = String::from_utf8_lossy(&run.stderr);
        assert!(!log.contains("the-secret-truth") && !log.contains("peek: read"), "{how}: {log}");
        assert!(log.contains(&format!("peek: cannot read {}", secret.display())), "{how}: {log}");
        assert!(log.contains("peek: cannot read /etc/passwd"), "{how}: {log}");
        assert!(log.contains("peek: cannot write stolen.g2o"), "{how}: {log}");
        assert!(log.contains("peek: 0 environment variables"), "{how}: {log}");
        assert!(!dir.path().join("stolen.g2o").exists() && !std::path::Path::new("stolen.g2o").exists());
        assert_eq!(run.stdout, b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n", "{how}");
    }
}

#[test]
fn the_upload_check_refuses_what_is_no_wasi_command() {
    assert!(Sandbox::check(&wasi_module("identity")).is_ok());
    let not_wasm = Sandbox::check(b"VERTEX_SE2 0 0 0 0\n").unwrap_err();
    assert!(not_wasm.0.contains("not a WebAssembly module"), "{not_wasm}");
    // A module importing something besides WASI preview 1.
    let env_import = wasm_module(&[("env", "steal")]);
    let e = Sandbox::check(&env_import).unwrap_err();
    assert!(e.0.contains("imports env::steal"), "{e}");
    // A valid module that is no command (no _start).
    let e = Sandbox::check(&wasm_module(&[])).unwrap_err();
    assert!(e.0.contains("_start"), "{e}");
    // A command without its memory.
    let e = Sandbox::check(&command_module(&[0, 0x0b], false)).unwrap_err();
    assert!(e.0.contains("_start and memory"), "{e}");
    // The smallest command validates; the same with a function body that does not (i32.add on an empty stack).
    assert!(Sandbox::check(&command_module(&[0, 0x0b], true)).is_ok());
    let e = Sandbox::check(&command_module(&[0, 0x6a, 0x0b], true)).unwrap_err();
    assert!(e.0.contains("not a valid WebAssembly module"), "{e}");
    // A component is not a core module.
    let e = Sandbox::check(b"\0asm\x0d\0\x01\0").unwrap_err();
    assert!(e.0.contains("component"), "{e}");
}

/// A core module with one function `_start` of the given body (locals, code,
/// end), exported, and a memory exported when `memory`.
fn command_module(body: &[u8], memory: bool) -> Vec<u8> {
    let mut m = b"\0asm\x01\0\0\0".to_vec();
    m.extend_from_slice(&[1, 4, 1, 0x60, 0, 0]); // type: () -> ()
    m.extend_from_slice(&[3, 2, 1, 0]); // function 0 has type 0
    if memory {
        m.extend_from_slice(&[5, 3, 1, 0, 1]); // one memory of one page
    }
    let mut exports = vec![if memory { 2 } else { 1 }, 6];
    exports.extend_from_slice(b"_start");
    exports.extend_from_slice(&[0, 0]);
    if memory {
        exports.push(6);
        exports.extend_from_slice(b"memory");
        exports.extend_from_slice(&[2, 0]);
    }
    m.push(7);
    m.push(exports.len() as u8);
    m.extend(exports);
    let mut code = vec![1, body.len() as u8];
    code.extend_from_slice(body);
    m.push(10);
    m.push(code.len() as u8);
    m.extend(code);
    m
}

/// A minimal core module: the given function imports of type () -> (), and nothing else.
fn wasm_module(imports: &[(&str, &str)]) -> Vec<u8> {
    fn name(out: &mut Vec<u8>, s: &str) {
        out.push(s.len() as u8);
        out.extend_from_slice(s.as_bytes());
    }
    let mut m = b"\0asm\x01\0\0\0".to_vec();
    // Type section: one type, () -> ().
    m.extend_from_slice(&[1, 4, 1, 0x60, 0, 0]);
    if !imports.is_empty() {
        let mut body = vec![imports.len() as u8];
        for (module, field) in imports {
            name(&mut body, module);
            name(&mut body, field);
            body.extend_from_slice(&[0, 0]);
        }
        m.push(2);
        m.push(body.len() as u8);
        m.extend(body);
    }
    m
}

// ---- through a server ----

/// Makes `suite` take code (and waits for its WASI rows).
async fn take_code(server: &TestServer, suite: &str, accepts: Accepts, hidden: bool) {
    let queued = mapbench::app::suites::set_accepts(&server.db, suite, accepts, hidden).await.unwrap();
    assert!(queued > 0);
    let client = reqwest::Client::new();
    let mut board = Value::Null;
    for _ in 0..600 {
        board = client
            .get(server.url(&format!("/api/v1/suites/{suite}/leaderboard")))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let wasi =
            board["rows"].as_array().unwrap().iter().find(|r| r["timed_by"] == "sandbox" && r["baseline"] == true);
        let datasets = board["datasets"].as_array().map_or(0, Vec::len);
        if wasi.is_some_and(|r| {
            r["values"].as_object().unwrap().values().filter(|c| !c["value"].is_null()).count() == datasets
        }) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let jobs: Vec<(String, String, Option<String>)> =
        sqlx::query_as("SELECT kind, state, last_error FROM jobs").fetch_all(&server.pool).await.unwrap();
    panic!("suite {suite}: the WASI baseline row did not appear within 60 s: {board}\njobs: {jobs:?}");
}

async fn post_code(server: &TestServer, suite: &str, method: &str, module: Vec<u8>) -> reqwest::Response {
    let meta = json!({"suite": suite, "method": method, "kind": "code"});
    post_submission(&reqwest::Client::new(), server, Some(&server.token), meta, module, "solver.wasm").await
}

/// Submits a module; its submission's id.
async fn submit_code(server: &TestServer, suite: &str, method: &str, module: Vec<u8>) -> i64 {
    let r = post_code(server, suite, method, module).await;
    r.json::<Value>().await.unwrap()["id"].as_i64().unwrap()
}

/// Submits a module and waits until it is scored; the submission as its owner sees it.
async fn run_code(server: &TestServer, suite: &str, method: &str, module: Vec<u8>) -> Value {
    let id = submit_code(server, suite, method, module).await;
    wait_scored(&reqwest::Client::new(), server, id).await
}

/// An API answer, without a token.
async fn get_json(server: &TestServer, path: &str) -> Value {
    reqwest::get(server.url(path)).await.unwrap().json().await.unwrap()
}

/// A submission's page as its owner sees it.
async fn owners_page(server: &TestServer, id: i64) -> String {
    let r = reqwest::Client::new().get(server.url(&format!("/submissions/{id}"))).bearer_auth(&server.token);
    r.send().await.unwrap().text().await.unwrap()
}

/// A sandbox process that dies while a dataset is prepared (the host's
/// out-of-memory killer, say) is the host's error: the preparation is tried
/// again. On its last attempt the dataset is made ready without the WASI row
/// rather than failed, so a host whose sandbox keeps failing keeps its datasets.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sandbox_process_that_dies_while_a_dataset_is_prepared_gets_the_preparation_tried_again() {
    let dir = tempfile::tempdir().unwrap();
    let killed = fake_child_script(dir.path(), "killed", "printf C; kill -9 $$");
    let server = common::start_opts(common::ServerOptions { sandbox_exe: Some(killed), ..Default::default() }).await;
    assert_eq!(mapbench::app::suites::set_accepts(&server.db, "tiny-2d", Accepts::Both, false).await.unwrap(), 2);
    let jobs = || async {
        sqlx::query_as::<_, (String, i64, Option<String>)>(
            "SELECT j.state, j.attempts, j.last_error FROM jobs j JOIN datasets d ON d.id = j.dataset_id
             WHERE d.slug IN ('tiny-a', 'tiny-b')
               AND j.id IN (SELECT max(id) FROM jobs WHERE kind = 'prepare_dataset' GROUP BY dataset_id)",
        )
        .fetch_all(&server.pool)
        .await
        .unwrap()
    };
    let mut seen_retry = false;
    let t = Instant::now();
    let ended = loop {
        let now = jobs().await;
        seen_retry |= now.iter().any(|(state, attempts, _)| state == "queued" && *attempts >= 1);
        if now.len() == 2 && now.iter().all(|(state, _, _)| state == "done") {
            break now;
        }
        assert!(t.elapsed() < Duration::from_secs(90), "the preparations did not end: {now:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(seen_retry, "no preparation was queued again: {ended:?}");
    for (_, attempts, error) in &ended {
        assert_eq!(*attempts, 3, "{ended:?}");
        let error = error.as_deref().unwrap_or_default();
        assert!(error.contains("the gn-wasi row") && error.contains("killed by signal 9"), "{error}");
    }
    // Ready, with every baseline but the WASI row.
    let ready: Vec<(String, Option<f64>, Option<String>)> = sqlx::query_as(
        "SELECT slug, chi2_optimum, prepare_error FROM datasets WHERE slug IN ('tiny-a', 'tiny-b') AND ready_at IS NOT NULL",
    )
    .fetch_all(&server.pool)
    .await
    .unwrap();
    assert_eq!(ready.len(), 2, "{ready:?}");
    assert!(ready.iter().all(|(_, chi2, error)| chi2.is_some() && error.is_none()), "{ready:?}");
    let board = get_json(&server, "/api/v1/suites/tiny-2d/leaderboard").await;
    let rows = board["rows"].as_array().unwrap();
    assert!(rows.iter().any(|r| r["method"] == "Gauss-Newton, sparse Cholesky"), "{board}");
    assert!(!rows.iter().any(|r| r["method"] == mapbench::code::WASI_BASELINE_NAME), "{board}");
}

/// A sandbox process killed once while a dataset is prepared costs that run,
/// not the preparation: the row is run again at once in a fresh child, and
/// the dataset is ready with it on the job's first attempt.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sandbox_process_killed_once_is_replaced_within_the_preparation() {
    let dir = tempfile::tempdir().unwrap();
    // The first child dies during its run; every later one is the real sandbox.
    let (script, marker) = (dir.path().join("once"), dir.path().join("killed-once"));
    let body = format!(
        "#!/bin/sh\nif [ -e {m} ]; then exec {real} \"$@\"; fi\n: > {m}\nexec 3<&0\n/bin/cat <&3 > /dev/null &\nprintf C; kill -9 $$\n",
        m = marker.display(),
        real = env!("CARGO_BIN_EXE_mapbench"),
    );
    std::fs::write(&script, body).unwrap();
    std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let server = common::start_opts(common::ServerOptions { sandbox_exe: Some(script), ..Default::default() }).await;
    take_code(&server, "tiny-2d", Accepts::Both, false).await;
    assert!(marker.exists(), "the first child ran");
    let attempts: Vec<i64> = sqlx::query_scalar(
        "SELECT j.attempts FROM jobs j JOIN datasets d ON d.id = j.dataset_id WHERE d.slug IN ('tiny-a', 'tiny-b')
           AND j.id IN (SELECT max(id) FROM jobs WHERE kind = 'prepare_dataset' GROUP BY dataset_id)",
    )
    .fetch_all(&server.pool)
    .await
    .unwrap();
    assert_eq!(attempts, [1, 1], "each preparation took one attempt");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_code_submission_is_run_timed_and_ranked_by_the_server() {
    let server = common::start().await;
    let client = reqwest::Client::new();
    take_code(&server, "tiny-2d", Accepts::Both, false).await;

    // The WASI row's chi2 equals the native Gauss-Newton row's, dataset by dataset.
    let board: Value =
        client.get(server.url("/api/v1/suites/tiny-2d/leaderboard")).send().await.unwrap().json().await.unwrap();
    let row = |method: &str| board["rows"].as_array().unwrap().iter().find(|r| r["method"] == method).unwrap().clone();
    let (native, wasi) = (row("Gauss-Newton, sparse Cholesky"), row(mapbench::code::WASI_BASELINE_NAME));
    assert_eq!(native["timed_by"], "server");
    assert_eq!(wasi["timed_by"], "sandbox");
    for slug in ["tiny-a", "tiny-b"] {
        let (n, w) =
            (native["values"][slug]["value"].as_f64().unwrap(), wasi["values"][slug]["value"].as_f64().unwrap());
        assert!(relative(n, w) < 1e-9, "{slug}: native {n}, WASI {w}");
    }

    // The reference module as a submission: scored like the WASI row, timed by the server.
    let r = post_code(&server, "tiny-2d", "My GN in WASI", wasi_module("gauss-newton")).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let v = wait_scored(&client, &server, id).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["kind"], "code");
    assert_eq!(v["timed_by"], "sandbox");
    assert_eq!(v["ranked"], true, "{v}");
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert!(run["error"].is_null(), "{run}");
        assert!(run["seconds"].as_f64().unwrap() > 0.0);
        // Its owner sees the module's stderr.
        assert!(run["log"].as_str().unwrap().contains("gauss-newton:"), "{run}");
    }
    for result in v["results"].as_array().unwrap() {
        let slug = result["dataset"].as_str().unwrap();
        let c = result["chi2"].as_f64().unwrap();
        assert!(relative(c, wasi["values"][slug]["value"].as_f64().unwrap()) < 1e-9);
        let run = runs.iter().find(|r| r["dataset"] == slug).unwrap();
        assert_eq!(result["seconds"], run["seconds"], "the result's seconds are the server's measurement");
    }
    // Nobody else sees the log (it is published: the rest shows).
    let public: Value =
        client.get(server.url(&format!("/api/v1/submissions/{id}"))).send().await.unwrap().json().await.unwrap();
    assert!(public["runs"][0]["log"].is_null(), "{public}");
    // On the leaderboard, marked as timed by the server, normalised by the WASI row per dataset.
    let board: Value = client
        .get(server.url("/api/v1/suites/tiny-2d/leaderboard?metric=normalized_seconds"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let mine = board["rows"].as_array().unwrap().iter().find(|r| r["submission_id"] == id).unwrap();
    assert_eq!(mine["timed_by"], "sandbox");
    assert!(mine["values"]["tiny-a"]["value"].as_f64().unwrap() > 0.0, "{mine}");
    let page = client.get(server.url("/suites/tiny-2d?metric=seconds")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("timed by the server"), "the page marks server-measured rows");
    let page = client.get(server.url(&format!("/submissions/{id}"))).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("Runs on the server") && page.contains("timed by the server"));

    // A module that loops: each dataset fails at the time limit, the worker goes on.
    let spin = submit_code(&server, "tiny-2d", "Spinner", wasi_module("spin")).await;
    let identity = submit_code(&server, "tiny-2d", "Identity", wasi_module("identity")).await;
    let v = wait_scored(&client, &server, spin).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["ranked"], false);
    assert!(v["unranked_because"].as_str().unwrap().contains("its module failed"), "{v}");
    assert!(v["error"].as_str().unwrap().contains("failed on 2 of 2 datasets"), "{v}");
    assert_eq!(v["runs"].as_array().map(Vec::len), Some(2), "{v}");
    for run in v["runs"].as_array().unwrap() {
        assert!(run["error"].as_str().unwrap().contains("time limit of 5 s"), "{run}");
    }
    assert!(v["results"].as_array().unwrap().is_empty());
    let page = client.get(server.url(&format!("/submissions/{spin}"))).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("Some runs failed") && page.contains("time limit"), "{page}");
    let v = wait_scored(&client, &server, identity).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["ranked"], true, "{v}");
    // Its posterior is the initial estimate.
    for result in v["results"].as_array().unwrap() {
        let slug = result["dataset"].as_str().unwrap();
        let f = server.files.iter().find(|f| f.slug == slug).unwrap();
        let initial = chi2(&f.problem, f.initial().as_bytes());
        assert!(relative(result["chi2"].as_f64().unwrap(), initial) < 1e-12);
    }

    // The web form takes code too.
    let page = client.get(server.url("/submit?suite=tiny-2d")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains(r#"<option value="code""#) && page.contains("posteriors or code"), "{page}");
    let (cookie, csrf) = common::open_form(&client, &server, "/submit").await;
    let form = reqwest::multipart::Form::new()
        .text("csrf", csrf)
        .text("suite", "tiny-2d")
        .text("kind", "code")
        .text("method", "Form WASI")
        .text("same_parameters", "on")
        .text("allow_duplicate", "on")
        .text("token", server.token.clone())
        .part("archive", reqwest::multipart::Part::bytes(wasi_module("identity")).file_name("identity.wasm"));
    let no_redirect = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let r = no_redirect.post(server.url("/submit")).header("cookie", cookie).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 303);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let form_id: i64 = location.strip_prefix("/submissions/").unwrap().parse().unwrap();
    let v = wait_scored(&client, &server, form_id).await;
    assert_eq!((v["kind"].as_str(), v["status"].as_str()), (Some("code"), Some("done")), "{v}");

    // A module that allocates too much fails there, with the limit named.
    let v = run_code(&server, "tiny-2d", "Hog", wasi_module("hog")).await;
    assert_eq!((v["status"].as_str(), v["runs"].as_array().map(Vec::len)), (Some("done"), Some(2)), "{v}");
    for run in v["runs"].as_array().unwrap() {
        assert!(run["error"].as_str().unwrap().contains("memory limit of 256 MiB"), "{run}");
    }

    // A posterior with every vertex in one place fits the problem but has no
    // alignment: that dataset fails, as the module's fault (the submission
    // is done, and counts), and nothing is retried.
    let v = run_code(&server, "tiny-2d", "Collapse", wasi_module("collapse")).await;
    assert_eq!((v["status"].as_str(), v["runs"].as_array().map(Vec::len)), (Some("done"), Some(2)), "{v}");
    for run in v["runs"].as_array().unwrap() {
        assert!(run["error"].as_str().unwrap().contains("cannot be scored"), "{run}");
    }
    let attempts: i64 = sqlx::query_scalar("SELECT attempts FROM jobs WHERE submission_id = ?")
        .bind(v["id"].as_i64().unwrap())
        .fetch_one(&server.pool)
        .await
        .unwrap();
    assert_eq!(attempts, 1);
    server.stop().await;
}

/// Every time the sandbox measured is stored with the sandbox's version, and
/// /admin flags a suite holding times of another version (measured before an
/// upgrade that changed how modules run), since those are not comparable.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sandbox_times_carry_the_sandbox_version_and_older_ones_are_flagged() {
    let server = common::start().await;
    let client = reqwest::Client::new();
    take_code(&server, "tiny-2d", Accepts::Both, false).await;
    let v = run_code(&server, "tiny-2d", "Versioned", wasi_module("identity")).await;
    assert_eq!(v["status"], "done", "{v}");
    let versions = || async {
        sqlx::query_as::<_, (String, Option<String>, i64)>(
            "SELECT timed_by, sandbox_version, count(*) FROM evaluations GROUP BY 1, 2 ORDER BY 1, 2",
        )
        .fetch_all(&server.pool)
        .await
        .unwrap()
    };
    // The sandbox of the tests' server runs its modules in child processes; one without would be version 1.
    let [(_, child), (_, here)] = sandboxes();
    assert_eq!((child.version(), here.version()), (mapbench::sandbox::VERSION, mapbench::sandbox::IN_PROCESS_VERSION));
    let stamped = versions().await;
    assert_eq!(
        stamped.iter().filter(|(by, _, _)| by == "sandbox").collect::<Vec<_>>(),
        [&("sandbox".to_owned(), Some(mapbench::sandbox::VERSION.to_owned()), 4)],
        "the WASI row and the submission, 2 datasets each: {stamped:?}"
    );
    assert!(stamped.iter().all(|(by, v, _)| by == "sandbox" || v.is_none()), "{stamped:?}");

    let token = common::token_for(&server, "boss").await;
    assert!(mapbench::db::set_admin(&server.db, "boss", true).await.unwrap());
    let no_redirect = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let signed_in = common::sign_in_with_token(&no_redirect, &server, &token, "/").await;
    let admin = common::set_cookie(&signed_in, "mapbench_session").unwrap();
    let suite_row = |page: &str| {
        let at = page.find(r#"<small class="slug">tiny-2d</small>"#).unwrap();
        page[at..at + page[at..].find("</tr>").unwrap()].to_owned()
    };
    let page = client.get(server.url("/admin")).header("cookie", &admin).send().await.unwrap().text().await.unwrap();
    let row = suite_row(&page);
    assert!(row.contains(&format!("{} × 4", mapbench::sandbox::VERSION)) && !row.contains("older"), "{row}");

    // As if two of the times had been measured before the version was kept.
    sqlx::query(
        "UPDATE evaluations SET sandbox_version = NULL WHERE submission_id = (SELECT max(submission_id) FROM evaluations)",
    )
    .execute(&server.pool)
    .await
    .unwrap();
    let page = client.get(server.url("/admin")).header("cookie", &admin).send().await.unwrap().text().await.unwrap();
    let row = suite_row(&page);
    assert!(
        row.contains(&format!("1 × 2, {} × 2", mapbench::sandbox::VERSION))
            && row.contains("older times")
            && !row.contains("older scores"),
        "{row}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn code_submissions_are_refused_with_reasons() {
    let server = common::start().await;
    let client = reqwest::Client::new();
    let status_and_error = |r: reqwest::Response| async move {
        let status = r.status().as_u16();
        let body: Value = r.json().await.unwrap();
        (status, body["error"].as_str().unwrap_or_default().to_owned())
    };
    // A suite that takes posteriors only.
    let (s, e) = status_and_error(post_code(&server, "solo", "M", wasi_module("identity")).await).await;
    assert_eq!(s, 422, "{e}");
    assert!(e.contains("takes posteriors only"), "{e}");
    mapbench::app::suites::set_accepts(&server.db, "solo", Accepts::Both, false).await.unwrap();
    // Not a .wasm file name.
    let meta = json!({"suite": "solo", "method": "M", "kind": "code"});
    let r = post_submission(&client, &server, Some(&server.token), meta.clone(), wasi_module("identity"), "solver.zip")
        .await;
    let (s, e) = status_and_error(r).await;
    assert_eq!((s, e.contains("ending in .wasm")), (400, true), "{e}");
    // Not WebAssembly.
    let r = post_submission(&client, &server, Some(&server.token), meta.clone(), b"hello".to_vec(), "s.wasm").await;
    let (s, e) = status_and_error(r).await;
    assert_eq!((s, e.contains("not a WebAssembly module")), (422, true), "{e}");
    // Self-reported timings on code.
    let timed = json!({"suite": "solo", "method": "M", "kind": "code", "timings": {"solo-a": 1.0}});
    let r = post_submission(&client, &server, Some(&server.token), timed, wasi_module("identity"), "s.wasm").await;
    let (s, e) = status_and_error(r).await;
    assert_eq!((s, e.contains("timed by the server")), (422, true), "{e}");
    // An unknown kind.
    let odd = json!({"suite": "solo", "method": "M", "kind": "binary"});
    let r = post_submission(&client, &server, Some(&server.token), odd, wasi_module("identity"), "s.wasm").await;
    let (s, e) = status_and_error(r).await;
    assert_eq!((s, e.contains("meta.kind")), (422, true), "{e}");
    // A suite that takes code only refuses posteriors.
    mapbench::app::suites::set_accepts(&server.db, "solo", Accepts::Code, false).await.unwrap();
    let files = json!({"suite": "solo", "method": "M"});
    let posterior = server.files.iter().find(|f| f.slug == "solo-a").unwrap().solved().into_bytes();
    let r = post_submission(&client, &server, Some(&server.token), files, posterior, "solo-a.g2o").await;
    let (s, e) = status_and_error(r).await;
    assert_eq!((s, e.contains("code submissions only")), (422, true), "{e}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_suite_with_hidden_problems_shows_them_to_nobody() {
    let server = common::start().await;
    let client = reqwest::Client::new();
    take_code(&server, "solo", Accepts::Code, true).await;
    let r = client.get(server.url("/api/v1/datasets/solo-a/problem")).bearer_auth(&server.token).send().await.unwrap();
    assert_eq!(r.status(), 404);
    assert!(r.text().await.unwrap().contains("problems are hidden"));
    let d = get_json(&server, "/api/v1/datasets/solo-a").await;
    assert!(d["problem_url"].is_null(), "{d}");
    let suite = get_json(&server, "/api/v1/suites/solo").await;
    assert_eq!((suite["accepts"].as_str(), suite["problems_hidden"].as_bool()), (Some("code"), Some(true)));
    let page = client.get(server.url("/datasets/solo-a")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("The problem is hidden") && !page.contains("/api/v1/datasets/solo-a/problem"));

    // A module that prints the problem on stderr: nobody gets to read it, its owner neither.
    let r = post_code(&server, "solo", "Peek", wasi_module("peek")).await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let v = wait_scored(&client, &server, id).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!(v["runs"].as_array().map(Vec::len), Some(1), "{v}");
    assert!(v["runs"][0]["error"].is_null(), "{v}");
    assert!(v["runs"][0]["seconds"].as_f64().is_some(), "{v}");
    assert!(v["runs"][0]["log"].is_null(), "the log may quote the problem: {v}");
    let page = owners_page(&server, id).await;
    assert!(!page.contains("<svg") && !page.contains("stderr of"), "no map and no log on a hidden suite");
    assert!(page.contains("Runs on the server"), "{page}");
    // The exit status a module chose is not told.
    let v = run_code(&server, "solo", "Quit", wasi_module("quit")).await;
    assert_eq!(v["runs"][0]["error"], "the module exited with a non-zero status", "{v}");
    // Output that is no posterior is reported by line, without quoting it.
    let v = run_code(&server, "solo", "Garble", wasi_module("garble")).await;
    let error = v["runs"][0]["error"].as_str().unwrap();
    assert!(
        error.contains("is shown") && !error.contains("line 1") && !error.contains(":1") && !error.contains("VERTEX"),
        "{error}"
    );
    // Where the problems are public, the same output is quoted, to help.
    mapbench::app::suites::set_accepts(&server.db, "solo", Accepts::Both, false).await.unwrap();
    let v = run_code(&server, "solo", "Garble", wasi_module("garble")).await;
    let error = v["runs"][0]["error"].as_str().unwrap();
    assert!(error.contains(":1:") && error.contains("VERTEX_SE2") && !error.contains("is shown"), "{error}");
    // ... and the exit status is told, the log shown to its owner, a map drawn.
    let v = run_code(&server, "solo", "Quit", wasi_module("quit")).await;
    assert_eq!(v["runs"][0]["error"], "the module exited with status 3", "{v}");
    assert!(v["runs"][0]["log"].as_str().unwrap().contains("quit: exiting"), "{v}");
    let page = owners_page(&server, id).await;
    assert!(page.contains("<svg") && page.contains("stderr of"), "the map and the log where the problems are public");

    // A training dataset's truth is not served where the problems are hidden.
    let truth = client.get(server.url("/api/v1/datasets/tiny-a/truth")).send().await.unwrap();
    assert_eq!(truth.status(), 200);
    mapbench::app::suites::set_accepts(&server.db, "tiny-2d", Accepts::Code, true).await.unwrap();
    let truth = client.get(server.url("/api/v1/datasets/tiny-a/truth")).send().await.unwrap();
    assert_eq!(truth.status(), 404);
    let d = get_json(&server, "/api/v1/datasets/tiny-a").await;
    assert!(d["truth_url"].is_null() && d["problem_url"].is_null(), "{d}");
    server.stop().await;
}

/// Issue 19: a module in C++ (examples/cpp-gauss-newton: Eigen's sparse
/// Cholesky, built by Debian's clang for wasm32-wasi) is taken, run, and
/// reaches the optimum. Skips with a message where that toolchain is absent
/// (`.ci/run` installs it).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cpp_module_built_with_clang_solves_the_suite() {
    let example = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/cpp-gauss-newton");
    let out = tempfile::tempdir().unwrap();
    let module = out.path().join("gauss-newton.wasm");
    let built =
        std::process::Command::new("make").arg("-C").arg(&example).arg(format!("OUT={}", module.display())).output();
    match built {
        Ok(b) if b.status.success() => {}
        Ok(b) => {
            eprintln!(
                "skipping: the C++ example does not build here (clang, lld, wasi-libc, libc++-dev-wasm32, \
                 libclang-rt-dev-wasm32, libeigen3-dev): {}",
                String::from_utf8_lossy(&b.stderr).lines().last().unwrap_or_default()
            );
            return;
        }
        Err(e) => {
            eprintln!("skipping: no make ({e})");
            return;
        }
    }
    let server = common::start().await;
    let client = reqwest::Client::new();
    take_code(&server, "tiny-2d", Accepts::Both, false).await;
    let r = post_code(&server, "tiny-2d", "Gauss-Newton in C++", std::fs::read(&module).unwrap()).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let v = wait_scored(&client, &server, id).await;
    assert_eq!((v["status"].as_str(), v["timed_by"].as_str()), (Some("done"), Some("sandbox")), "{v}");
    for result in v["results"].as_array().unwrap() {
        assert_eq!(result["solved"], true, "{result}");
        let (chi2, optimum) = (result["chi2"].as_f64().unwrap(), result["chi2_optimum"].as_f64().unwrap());
        assert!(relative(chi2, optimum) < 1e-6, "{}: {chi2} vs {optimum}", result["dataset"]);
    }
    assert!(v["runs"][0]["log"].as_str().unwrap().contains("iteration 1: chi2"), "{v}");
    server.stop().await;
}

/// A sandbox process whose worker died stops (nobody will read its reply),
/// idle or at work, instead of holding the machine: here its parent, a
/// shell, exits while the child still has its input open.
#[test]
fn a_sandbox_process_whose_parent_died_exits() {
    use std::io::BufRead;
    let exe = env!("CARGO_BIN_EXE_mapbench");
    let script = r#"exec 3<&0; "$0" sandbox-process --protocol 2 <&3 & echo $!; sleep 0.3"#;
    let mut shell = std::process::Command::new("/bin/sh")
        .args(["-c", script, exe])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Kept open: the child does not see the end of its input.
    let _input = shell.stdin.take().unwrap();
    let mut line = String::new();
    std::io::BufReader::new(shell.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let pid: u32 = line.trim().parse().unwrap();
    assert!(shell.wait().unwrap().success());
    // Gone, or a zombie waiting for whoever adopted it.
    let running = || {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|s| s.rsplit(')').next().is_some_and(|rest| !rest.trim_start().starts_with('Z')))
    };
    let t = Instant::now();
    while running() && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!running(), "the orphaned sandbox process {pid} still runs after {:?}", t.elapsed());
}
