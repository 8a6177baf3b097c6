//! Builds the crate `mapbench-wasi` (../wasi) for wasm32-wasip1, in release,
//! into a target dir of its own, `wasi/` inside the workspace's target dir (a
//! second cargo on the workspace's own target dir would wait for the lock this
//! build holds). One dir for every profile and host target: the tests' build,
//! a release build and CI's static build share one WASI build. The
//! server embeds its reference solver, `gauss-newton.wasm`, and the tests run
//! the other modules from MAPBENCH_WASI_MODULES.
//!
//! Without the wasm32-wasip1 target the build goes on without the modules
//! (with a warning saying how to add it): the server then refuses code
//! submissions and says why. With the target, a failure to build them (an
//! error in ../wasi or the evaluator) fails this build.

// A build script fails the build by panicking, with the reason.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::Command;

const TARGET: &str = "wasm32-wasip1";
const MODULES: [&str; 15] = [
    "gauss-newton",
    "identity",
    "spin",
    "hog",
    "peek",
    "garble",
    "nap",
    "collapse",
    "quit",
    "dead-reckoning",
    "incremental-batch",
    "incremental-naive",
    "incremental-smoothing",
    "out-of-order",
    "forgetful",
];

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let root = manifest.parent().expect("the server crate sits in the workspace").to_path_buf();
    for path in ["wasi", "evaluator/src", "evaluator/Cargo.toml", "Cargo.lock", "Cargo.toml"] {
        println!("cargo:rerun-if-changed={}", root.join(path).display());
    }
    let modules = out.join("wasi-modules");
    std::fs::create_dir_all(&modules).expect("creating OUT_DIR/wasi-modules");
    println!("cargo:rustc-env=MAPBENCH_WASI_MODULES={}", modules.display());
    println!("cargo:rustc-check-cfg=cfg(mapbench_reference_wasm)");
    // A relative CARGO_TARGET_DIR is relative to where cargo was started, which this script does not know.
    let outer = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).filter(|dir| dir.is_absolute());
    let target_dir = outer.unwrap_or_else(|| root.join("target")).join("wasi");
    match build(&root, &target_dir) {
        Ok(built) => {
            for name in MODULES {
                let from = built.join(format!("{name}.wasm"));
                std::fs::copy(&from, modules.join(format!("{name}.wasm")))
                    .unwrap_or_else(|e| panic!("copying {}: {e}", from.display()));
            }
            println!("cargo:rustc-cfg=mapbench_reference_wasm");
        }
        Err(why) => {
            for name in MODULES {
                let _ = std::fs::remove_file(modules.join(format!("{name}.wasm")));
            }
            println!("cargo:warning=built without the WASI reference solver: {why}");
        }
    }
}

/// Runs cargo for the WASI target; returns the folder of the built modules.
fn build(root: &Path, target_dir: &Path) -> Result<PathBuf, String> {
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let sysroot = Command::new(&rustc)
        .args(["--print", "target-libdir", "--target", TARGET])
        .output()
        .map_err(|e| format!("running rustc: {e}"))?;
    let libdir = String::from_utf8_lossy(&sysroot.stdout).trim().to_owned();
    // Built again once the target is added (a path that does not exist makes cargo run this script each build).
    println!("cargo:rerun-if-changed={libdir}");
    if !sysroot.status.success() || !Path::new(&libdir).exists() {
        return Err(format!("the {TARGET} target is not installed (rustup target add {TARGET})"));
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(root)
        .args(["build", "--release", "--bins", "-p", "mapbench-wasi", "--target", TARGET, "--target-dir"])
        .arg(target_dir)
        // The outer build's settings are for the host, not for this target.
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("RUSTC_WORKSPACE_WRAPPER")
        .env_remove("RUSTC_WRAPPER")
        // Small modules: no debug info.
        .env("CARGO_PROFILE_RELEASE_DEBUG", "false")
        .env("CARGO_PROFILE_RELEASE_STRIP", "debuginfo")
        // This script's stdout is read by cargo as instructions: the inner build's goes to stderr.
        .stdout(std::io::stderr());
    let status = cmd.status().map_err(|e| format!("running cargo: {e}"))?;
    if !status.success() {
        panic!("building the WASI modules (crate mapbench-wasi, target {TARGET}) failed: see the errors above");
    }
    Ok(target_dir.join(TARGET).join("release"))
}
