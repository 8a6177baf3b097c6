//! The `mapbench` binary's code: the command line, the HTTP server (axum),
//! the database (sqlx on SQLite), the worker, and the views. The scores
//! themselves all come from `mapbench-evaluator`.

#![cfg_attr(test, allow(clippy::panic, clippy::unwrap_used))]

/// Submission archives (a crate of their own, so that the fuzzer builds them alone).
pub use mapbench_archive as archive;
pub mod app;
pub mod cli;
pub mod code;
pub mod config;
pub mod db;
mod files;
pub mod http;
pub mod jobs;
pub mod leaderboard;
pub mod metrics;
pub mod model;
mod parsed;
pub mod plots;
pub mod sandbox;
pub mod scoring;
pub mod serve;
pub mod text;
pub mod truth;
