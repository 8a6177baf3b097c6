//! The use cases: what the pages, the API, the command line and the worker
//! ask the server to do, each owning its transaction. Below them is `db`
//! (queries, and writers that take the caller's transaction); above them,
//! `http`, `cli` and `jobs`, which never open a write transaction themselves.

pub mod accounts;
pub mod backup;
pub mod boards;
pub mod challenges;
pub mod generated;
pub mod import;
pub mod intake;
pub mod moderation;
pub mod planned;
pub mod publication;
pub mod suites;
pub mod tokens;
