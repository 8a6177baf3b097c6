//! Writes a large g2o problem (and its truth) for benchmarks: a random walk
//! of N poses with odometry and loop closures, numbers at full precision
//! (the generator is `benches/support/large_g2o.rs`, shared with the benches).
//!
//! cargo run --release -p mapbench-evaluator --example large_g2o -- [--3d] 1000000 /tmp/large.g2o [/tmp/large_truth.g2o]

#[path = "../benches/support/large_g2o.rs"]
mod large_g2o;

use std::fs::File;
use std::io::{BufWriter, Write};

fn main() -> std::io::Result<()> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let dim = match args.iter().position(|a| a == "--3d") {
        Some(k) => {
            args.remove(k);
            large_g2o::Dim::Three
        }
        None => large_g2o::Dim::Two,
    };
    let n: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let out = args.get(1).cloned().unwrap_or_else(|| "/tmp/large.g2o".into());
    let mut problem = BufWriter::new(File::create(&out)?);
    match args.get(2) {
        Some(t) => {
            let mut truth = BufWriter::new(File::create(t)?);
            large_g2o::write(n, dim, &mut problem, &mut truth)?;
            truth.flush()?;
        }
        None => large_g2o::write(n, dim, &mut problem, &mut std::io::sink())?,
    }
    problem.flush()
}
