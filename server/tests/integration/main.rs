//! mapbench's integration tests: real servers on port 0, real SQLite files,
//! the real binary, a real browser, PostgreSQL and Docker where they run. One
//! test binary with a module per area, because each binary links the whole
//! server with wasmtime: one link instead of one per file. Three stay binaries
//! of their own: `security.rs` measures this process's memory, `fuzz.rs`
//! builds and runs the fuzz crate for minutes, and `lighthouse.rs` times
//! pages, which needs the cores to itself.
//!
//! One area: `cargo test -p mapbench --test integration api::`.

#[path = "../common/mod.rs"]
mod common;

mod accounts;
mod api;
mod backup;
mod browser;
mod challenges;
mod cli;
mod code;
mod compose;
mod conventions;
mod forms;
mod generate;
mod jobs;
mod layers;
mod leaks;
mod limits;
mod moderation;
mod observability;
mod online;
mod openapi;
mod outliers;
mod own;
mod pages;
mod planned;
mod plots;
mod postgres;
mod processes;
mod publishing;
mod quotas;
mod readme;
mod schemathesis;
mod solve;
mod submit;
mod ties;
mod traces;
mod web;
