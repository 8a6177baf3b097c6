//! A 2D grid world in the spirit of Olson's M3500: the robot walks one cell
//! (1 m) per step on an integer grid, heading a multiple of 90 degrees, in a
//! bounded square world; odometry joins consecutive poses and loop closures
//! join a pose to earlier poses nearby.

use std::collections::HashMap;

use nalgebra::Matrix3;

use super::rng::{SplitMix64, Stream};
use super::{GenerateError, Generated, assemble, check_edges, check_poses, check_probability, invalid, se2_edge};
use crate::geometry::{Pose2, pose2};
use crate::graph::{Planar, PoseGraph, Value};
use crate::{Estimate, generate};

/// How loop closures are chosen. A candidate for pose i is an earlier pose j
/// with j < i - min_gap whose cell lies within a Chebyshev radius (in cells)
/// of pose i's cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopClosures {
    /// Each candidate within `radius` is kept with probability `prob`
    /// (oldest first), at most `max_per_pose` per pose.
    Random { prob: f64, radius: u32, max_per_pose: u32 },
    /// As many loop closures as make the average node degree `avg_degree`
    /// (2 * edges / poses, to the nearest edge): the smallest radius (at least
    /// `min_radius`) with enough candidates is found, and its candidates are
    /// subsampled uniformly to the count needed.
    AvgDegree { avg_degree: f64, min_radius: u32 },
}

/// The Manhattan generator's knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct ManhattanConfig {
    pub poses: usize,
    pub seed: u64,
    /// Side of the square world in cells of 1 m; `None`: round(0.8 sqrt(poses)), at least 8.
    pub world: Option<u32>,
    /// Probability of a 90 degree turn at each step (walls force turns too).
    pub turn_prob: f64,
    pub loop_closures: LoopClosures,
    /// A loop closure joins pose i to poses j < i - min_gap only (at least 1).
    pub min_gap: usize,
    /// Information matrix of every edge (EDGE_SE2 order x, y, theta).
    pub information: Matrix3<f64>,
    /// Write FIX for the first pose.
    pub fix_first: bool,
}

impl ManhattanConfig {
    /// The defaults with `poses` poses from `seed`.
    pub fn sized(poses: usize, seed: u64) -> Self {
        ManhattanConfig { poses, seed, ..ManhattanConfig::default() }
    }
}

impl Default for ManhattanConfig {
    fn default() -> Self {
        ManhattanConfig {
            poses: 3500,
            seed: 0,
            world: None,
            turn_prob: 0.25,
            loop_closures: LoopClosures::Random { prob: 0.6, radius: 0, max_per_pose: 3 },
            min_gap: 10,
            information: generate::se2_information(0.1, 0.02),
            fix_first: false,
        }
    }
}

/// The largest world side accepted.
const MAX_WORLD: u32 = 1_000_000;

type Cell = (i64, i64);

fn chebyshev(a: Cell, b: Cell) -> i64 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

/// The poses of each visited cell, in increasing order.
struct CellIndex {
    slot: HashMap<Cell, usize>,
    cells: Vec<Cell>,
    members: Vec<Vec<u32>>,
}

impl CellIndex {
    fn build(cells_of: &[Cell]) -> Self {
        let mut index = CellIndex { slot: HashMap::new(), cells: Vec::new(), members: Vec::new() };
        for (i, &c) in cells_of.iter().enumerate() {
            let s = *index.slot.entry(c).or_insert_with(|| {
                index.cells.push(c);
                index.members.push(Vec::new());
                index.cells.len() - 1
            });
            index.members[s].push(i as u32);
        }
        index
    }

    /// The poses of `slot` with index below `limit`.
    fn before(&self, slot: usize, limit: usize) -> &[u32] {
        let m = &self.members[slot];
        &m[..m.partition_point(|&j| (j as usize) < limit)]
    }

    /// Calls `f` with every visited cell within Chebyshev distance r of c.
    fn within(&self, c: Cell, r: i64, mut f: impl FnMut(usize)) {
        let side = 2 * r + 1;
        if side.saturating_mul(side) as u64 <= self.cells.len() as u64 {
            for dx in -r..=r {
                for dy in -r..=r {
                    if let Some(&s) = self.slot.get(&(c.0 + dx, c.1 + dy)) {
                        f(s);
                    }
                }
            }
        } else {
            for (s, &cell) in self.cells.iter().enumerate() {
                if chebyshev(cell, c) <= r {
                    f(s);
                }
            }
        }
    }

    /// Calls `f` with every visited cell at Chebyshev distance exactly r (> 0) of c.
    fn ring(&self, c: Cell, r: i64, mut f: impl FnMut(usize)) {
        if (8 * r) as u64 <= self.cells.len() as u64 {
            let mut visit = |cell: Cell| {
                if let Some(&s) = self.slot.get(&cell) {
                    f(s);
                }
            };
            for dx in -r..=r {
                visit((c.0 + dx, c.1 - r));
                visit((c.0 + dx, c.1 + r));
            }
            for dy in (1 - r)..r {
                visit((c.0 - r, c.1 + dy));
                visit((c.0 + r, c.1 + dy));
            }
        } else {
            for (s, &cell) in self.cells.iter().enumerate() {
                if chebyshev(cell, c) == r {
                    f(s);
                }
            }
        }
    }

    /// The candidates of pose i within radius r (poses j < limit), in increasing order.
    fn candidates(&self, c: Cell, r: i64, limit: usize, out: &mut Vec<u32>) {
        out.clear();
        self.within(c, r, |s| out.extend_from_slice(self.before(s, limit)));
        out.sort_unstable();
    }
}

const HEADINGS: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];
const ANGLES: [f64; 4] = [0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::PI, -std::f64::consts::FRAC_PI_2];

/// The walk: a cell and a heading (quarter turns) per pose.
fn walk(cfg: &ManhattanConfig, world: u32) -> (Vec<Cell>, Vec<usize>) {
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Walk);
    let lo = -i64::from(world / 2);
    let hi = lo + i64::from(world) - 1;
    let inside = |c: Cell| (lo..=hi).contains(&c.0) && (lo..=hi).contains(&c.1);
    let mut cells = Vec::with_capacity(cfg.poses);
    let mut heads = Vec::with_capacity(cfg.poses);
    let (mut c, mut h) = ((0i64, 0i64), 0usize);
    cells.push(c);
    heads.push(h);
    for _ in 1..cfg.poses {
        let turn = rng.chance(cfg.turn_prob);
        let left_first = rng.chance(0.5);
        let (first, second) = if left_first { (1, 3) } else { (3, 1) };
        // The wanted heading, then the other ways forward, then back.
        let order = if turn { [first, 0, second, 2] } else { [0, first, second, 2] };
        for k in order {
            let hn = (h + k) % 4;
            let next = (c.0 + HEADINGS[hn].0, c.1 + HEADINGS[hn].1);
            if inside(next) {
                c = next;
                h = hn;
                break;
            }
        }
        cells.push(c);
        heads.push(h);
    }
    (cells, heads)
}

/// Loop closures (j, i), j < i, sorted by i then j.
fn loop_closures(cfg: &ManhattanConfig, cells: &[Cell]) -> Result<Vec<(u32, u32)>, GenerateError> {
    let n = cfg.poses;
    // A gap beyond the walk means no loop closures.
    let gap = cfg.min_gap.min(n);
    let index = CellIndex::build(cells);
    let mut rng = SplitMix64::stream(cfg.seed, Stream::Edges);
    let mut out = Vec::new();
    let mut cand = Vec::new();
    // Poses j < i - gap only.
    let limit = |i: usize| i.saturating_sub(gap);
    match cfg.loop_closures {
        LoopClosures::Random { prob, radius, max_per_pose } => {
            check_probability("the loop-closure probability", prob)?;
            let r = i64::from(radius);
            for (i, &c) in cells.iter().enumerate().skip(gap + 1) {
                index.candidates(c, r, limit(i), &mut cand);
                let mut added = 0;
                for &j in &cand {
                    if added >= max_per_pose {
                        break;
                    }
                    if rng.chance(prob) {
                        out.push((j, i as u32));
                        added += 1;
                    }
                }
                check_edges(out.len() + n)?;
            }
        }
        LoopClosures::AvgDegree { avg_degree, min_radius } => {
            let odometry = n - 1;
            let wanted_edges = avg_degree * n as f64 / 2.0;
            let min_degree = 2.0 * odometry as f64 / n as f64;
            if !(wanted_edges.is_finite() && wanted_edges.round() >= odometry as f64) {
                return Err(invalid(format!(
                    "the average degree must be at least {min_degree:.4} with {n} poses (the odometry chain alone; got \
                     {avg_degree})"
                )));
            }
            let m = n.saturating_sub(gap + 1) as u64;
            let all_pairs = m * (m + 1) / 2;
            let max_degree = 2.0 * (odometry as f64 + all_pairs as f64) / n as f64;
            if wanted_edges.round() - odometry as f64 > all_pairs as f64 {
                return Err(invalid(format!(
                    "an average degree of {avg_degree} is out of reach with {n} poses and a minimum gap of {gap}: at \
                     most {max_degree:.4}"
                )));
            }
            let target = wanted_edges.round() as u64 - odometry as u64;
            check_edges(target as usize + odometry)?;
            if target == 0 {
                return Ok(out);
            }
            let extent = {
                let (mut x0, mut x1, mut y0, mut y1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
                for &(x, y) in &index.cells {
                    (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
                }
                (x1 - x0).max(y1 - y0)
            };
            // The smallest radius with enough candidates (every pair lies within `extent`).
            let mut r = i64::from(min_radius).min(extent);
            let mut count: u64 = 0;
            for (i, &c) in cells.iter().enumerate().skip(gap + 1) {
                index.within(c, r, |s| count += index.before(s, limit(i)).len() as u64);
            }
            while count < target && r < extent {
                r += 1;
                for (i, &c) in cells.iter().enumerate().skip(gap + 1) {
                    index.ring(c, r, |s| count += index.before(s, limit(i)).len() as u64);
                }
            }
            // Selection sampling (Knuth's algorithm S): each of the `count`
            // candidates, in order, is kept with probability needed / remaining.
            let (mut remaining, mut needed) = (count, target);
            for (i, &c) in cells.iter().enumerate().skip(gap + 1) {
                if needed == 0 {
                    break;
                }
                index.candidates(c, r, limit(i), &mut cand);
                for &j in &cand {
                    if needed == 0 {
                        break;
                    }
                    if rng.below(remaining) < needed {
                        out.push((j, i as u32));
                        needed -= 1;
                    }
                    remaining -= 1;
                }
            }
            debug_assert_eq!(needed, 0);
        }
    }
    Ok(out)
}

/// A Manhattan-world problem: odometry and loop closures on a grid walk.
pub fn manhattan(cfg: &ManhattanConfig) -> Result<Generated, GenerateError> {
    check_poses(cfg.poses, 2)?;
    check_probability("the turn probability", cfg.turn_prob)?;
    if cfg.min_gap < 1 {
        return Err(invalid("the minimum loop-closure gap must be at least 1 (gap 0 would repeat odometry)"));
    }
    let world = match cfg.world {
        Some(w) if (2..=MAX_WORLD).contains(&w) => w,
        Some(w) => return Err(invalid(format!("the world size must be between 2 and {MAX_WORLD} cells (got {w})"))),
        None => ((0.8 * (cfg.poses as f64).sqrt()).round() as u32).max(8),
    };
    if let LoopClosures::Random { radius, .. } | LoopClosures::AvgDegree { min_radius: radius, .. } = cfg.loop_closures
        && radius > MAX_WORLD
    {
        return Err(invalid(format!("the loop-closure radius must be at most {MAX_WORLD} cells (got {radius})")));
    }
    let noise = super::se2_noise(cfg.information, "edge information")?;

    let (cells, heads) = walk(cfg, world);
    let truth: Vec<Pose2> =
        cells.iter().zip(&heads).map(|(&(x, y), &h)| pose2(x as f64, y as f64, ANGLES[h])).collect();
    let closures = loop_closures(cfg, &cells)?;

    let mut rng = SplitMix64::stream(cfg.seed, Stream::Noise);
    let mut edges = Vec::with_capacity(cfg.poses - 1 + closures.len());
    let mut initial = Vec::with_capacity(cfg.poses);
    initial.push(truth[0]);
    let mut noise_chi2 = 0.0;
    let mut next = closures.iter().peekable();
    for i in 1..cfg.poses {
        let (odo, c) = se2_edge(&mut rng, &noise, (i as u32 - 1, &truth[i - 1]), (i as u32, &truth[i]))?;
        noise_chi2 += c;
        initial.push(initial[i - 1] * odo.measurement);
        edges.push(odo);
        while let Some(&(j, _)) = next.next_if(|&&(_, to)| to as usize == i) {
            let (e, c) = se2_edge(&mut rng, &noise, (j, &truth[j as usize]), (i as u32, &truth[i]))?;
            noise_chi2 += c;
            edges.push(e);
        }
    }
    let pose = |p: &Pose2| Value::<Planar>::Pose(*p);
    let (graph, truth) = assemble(
        initial.iter().map(pose).collect(),
        truth.iter().map(pose).collect(),
        edges,
        noise.information,
        Vec::new(),
        cfg.fix_first,
    );
    Ok(Generated { problem: PoseGraph::Planar(graph), truth: Estimate::Planar(truth), noise_chi2 })
}
