//! Writes a large 2D g2o problem (and its truth) for benchmarks: a random walk
//! of N poses with odometry and loop closures, numbers at full precision.
//!
//! cargo run --release -p mapbench-evaluator --example large_g2o -- 1000000 /tmp/large.g2o [/tmp/large_truth.g2o]

use std::io::{BufWriter, Write};

/// SplitMix64: a small deterministic generator, enough for benchmark data.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn noise(&mut self, sigma: f64) -> f64 {
        (self.uniform() - 0.5) * 2.0 * sigma
    }
}

fn main() -> std::io::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let out = args.get(2).cloned().unwrap_or_else(|| "/tmp/large.g2o".into());
    let truth_out = args.get(3).cloned();
    let mut rng = SplitMix64(7);
    let mut truth = Vec::with_capacity(n);
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..n {
        truth.push((x, y, th));
        th += rng.noise(0.3);
        x += th.cos();
        y += th.sin();
    }
    let mut w = BufWriter::new(std::fs::File::create(&out)?);
    let mut est = (0.0f64, 0.0f64, 0.0f64);
    for (i, _) in truth.iter().enumerate() {
        writeln!(w, "VERTEX_SE2 {i} {:?} {:?} {:?}", est.0, est.1, est.2)?;
        est.0 += 1.0 + rng.noise(0.05);
        est.1 += rng.noise(0.05);
        est.2 += rng.noise(0.01);
    }
    let relative = |a: (f64, f64, f64), b: (f64, f64, f64)| {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (s, c) = a.2.sin_cos();
        (c * dx + s * dy, -s * dx + c * dy, b.2 - a.2)
    };
    let info = "100.0 0.0 0.0 100.0 0.0 400.0";
    for i in 1..n {
        let z = relative(truth[i - 1], truth[i]);
        writeln!(
            w,
            "EDGE_SE2 {} {i} {:?} {:?} {:?} {info}",
            i - 1,
            z.0 + rng.noise(0.1),
            z.1 + rng.noise(0.1),
            z.2 + rng.noise(0.05)
        )?;
        if i > 50 && rng.uniform() < 0.5 {
            let j = (rng.next_u64() % (i as u64 - 10)) as usize;
            let z = relative(truth[j], truth[i]);
            writeln!(
                w,
                "EDGE_SE2 {j} {i} {:?} {:?} {:?} {info}",
                z.0 + rng.noise(0.1),
                z.1 + rng.noise(0.1),
                z.2 + rng.noise(0.05)
            )?;
        }
    }
    w.flush()?;
    if let Some(t) = truth_out {
        let mut w = BufWriter::new(std::fs::File::create(t)?);
        for (i, p) in truth.iter().enumerate() {
            writeln!(w, "VERTEX_SE2 {i} {:?} {:?} {:?}", p.0, p.1, p.2)?;
        }
        w.flush()?;
    }
    Ok(())
}
