//! Large synthetic g2o problems for benchmarks, written to any `impl Write`:
//! a random walk of N poses with odometry and loop closures, numbers at full
//! precision (shortest round-trip). Deterministic: the same N gives the same
//! bytes. Shared by `benches/parse.rs` and `examples/large_g2o.rs`.
//!
//! The walk: the true heading changes by a uniform step in [-0.3, 0.3] and
//! the robot moves 1 m; the problem's vertices are a drifting dead reckoning;
//! every pose has an odometry edge from its predecessor, and after pose 50
//! half of the poses also get a loop closure to a random earlier pose. About
//! 240 bytes of 2D text per pose (1.5 edges per pose); the 3D variant writes
//! the same walk lifted to `VERTEX_SE3:QUAT` / `EDGE_SE3:QUAT` (z = 0, yaw-only
//! quaternions, about 1.8 times the bytes).

use std::io::{self, Write};

/// Which tags to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// `VERTEX_SE2` / `EDGE_SE2`.
    Two,
    /// `VERTEX_SE3:QUAT` / `EDGE_SE3:QUAT`.
    Three,
}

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

type Pose = (f64, f64, f64);

fn vertex(w: &mut impl Write, dim: Dim, id: usize, p: Pose) -> io::Result<()> {
    match dim {
        Dim::Two => writeln!(w, "VERTEX_SE2 {id} {:?} {:?} {:?}", p.0, p.1, p.2),
        Dim::Three => {
            let (s, c) = (0.5 * p.2).sin_cos();
            writeln!(w, "VERTEX_SE3:QUAT {id} {:?} {:?} 0.0 0.0 0.0 {s:?} {c:?}", p.0, p.1)
        }
    }
}

fn edge(w: &mut impl Write, dim: Dim, from: usize, to: usize, z: Pose) -> io::Result<()> {
    match dim {
        Dim::Two => writeln!(w, "EDGE_SE2 {from} {to} {:?} {:?} {:?} 100.0 0.0 0.0 100.0 0.0 400.0", z.0, z.1, z.2),
        Dim::Three => {
            let (s, c) = (0.5 * z.2).sin_cos();
            writeln!(
                w,
                "EDGE_SE3:QUAT {from} {to} {:?} {:?} 0.0 0.0 0.0 {s:?} {c:?} \
                 100.0 0.0 0.0 0.0 0.0 0.0 100.0 0.0 0.0 0.0 0.0 100.0 0.0 0.0 0.0 \
                 400.0 0.0 0.0 400.0 0.0 400.0",
                z.0, z.1
            )
        }
    }
}

/// Writes a problem of `n` poses to `problem` and its ground truth (vertex
/// lines only) to `truth` (pass `std::io::sink()` when it is not wanted).
pub fn write(n: usize, dim: Dim, problem: &mut impl Write, truth: &mut impl Write) -> io::Result<()> {
    let mut rng = SplitMix64(7);
    let mut poses = Vec::with_capacity(n);
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..n {
        poses.push((x, y, th));
        th += rng.noise(0.3);
        x += th.cos();
        y += th.sin();
    }
    let mut est = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        vertex(problem, dim, i, est)?;
        est.0 += 1.0 + rng.noise(0.05);
        est.1 += rng.noise(0.05);
        est.2 += rng.noise(0.01);
    }
    let relative = |a: Pose, b: Pose| {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (s, c) = a.2.sin_cos();
        (c * dx + s * dy, -s * dx + c * dy, b.2 - a.2)
    };
    for i in 1..n {
        let z = relative(poses[i - 1], poses[i]);
        edge(problem, dim, i - 1, i, (z.0 + rng.noise(0.1), z.1 + rng.noise(0.1), z.2 + rng.noise(0.05)))?;
        if i > 50 && rng.uniform() < 0.5 {
            let j = (rng.next_u64() % (i as u64 - 10)) as usize;
            let z = relative(poses[j], poses[i]);
            edge(problem, dim, j, i, (z.0 + rng.noise(0.1), z.1 + rng.noise(0.1), z.2 + rng.noise(0.05)))?;
        }
    }
    for (i, p) in poses.iter().enumerate() {
        vertex(truth, dim, i, *p)?;
    }
    Ok(())
}
