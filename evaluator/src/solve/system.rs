//! The normal equations H dx = -b of one linearisation, in a block-sparse
//! pattern fixed by the graph, and their solution by sparse Cholesky (faer).
//!
//! The pattern and its fill-reducing ordering (AMD, or COLAMD where its
//! factor is lighter) and symbolic factorisation
//! are computed once per pattern (a solve builds one; GNC-TLS another when its
//! set of weightless edges changes); every iteration only refills the values
//! and factorises numerically.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::{SupernodalThreshold, amd, colamd};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use nalgebra::SMatrix;

/// "No block": the vertex is fixed, or the pair is not in the pattern.
pub const NONE: u32 = u32::MAX;

/// Which vertices are variables, and where their scalars live.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Per vertex: its block index, or [`NONE`] when the vertex is held fixed.
    pub block_of: Vec<u32>,
    /// Per block: its first scalar and its size.
    pub start: Vec<usize>,
    pub size: Vec<usize>,
    /// Number of scalars.
    pub n: usize,
}

impl Layout {
    /// `sizes[v]` scalars for each vertex, none for the fixed ones.
    pub fn new(sizes: impl Iterator<Item = usize>, fixed: &[bool]) -> Self {
        let mut block_of = Vec::new();
        let (mut start, mut size) = (Vec::new(), Vec::new());
        let mut n = 0;
        for (v, s) in sizes.enumerate() {
            if fixed[v] {
                block_of.push(NONE);
            } else {
                block_of.push(start.len() as u32);
                start.push(n);
                size.push(s);
                n += s;
            }
        }
        Layout { block_of, start, size, n }
    }

    /// The same blocks numbered in `order` (position -> block; `position` its inverse).
    fn reordered(&self, order: &[usize], position: &[u32]) -> Self {
        let block_of = self.block_of.iter().map(|&b| if b == NONE { NONE } else { position[b as usize] }).collect();
        let size: Vec<usize> = order.iter().map(|&b| self.size[b]).collect();
        let mut start = Vec::with_capacity(size.len());
        let mut n = 0;
        for &s in &size {
            start.push(n);
            n += s;
        }
        Layout { block_of, start, size, n }
    }
}

/// Why a linear solve failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinearError {
    /// The system is not positive definite: the problem is under-determined
    /// (a vertex no edge constrains fully) or the linearisation is degenerate.
    NotPositiveDefinite,
    /// faer could not allocate or analyse the system.
    Setup(String),
}

/// The normal equations with their fixed pattern: the lower triangle by
/// columns, the blocks in the factorisation's order (see [`System::new`]).
pub struct System {
    /// The blocks in the fill-reducing order: block k is the k-th to be eliminated.
    pub layout: Layout,
    col_ptr: Vec<usize>,
    /// Per pair of blocks (a < b): its position within a's columns after the
    /// diagonal block's part, sorted by (a, b).
    pairs: Vec<(u32, u32, usize)>,
    symbolic_pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    /// H's values (lower triangle) and the right-hand side -b.
    pub values: Vec<f64>,
    pub rhs: Vec<f64>,
    /// The last solution; `rhs` is kept, so a damped system can be solved again.
    step: Vec<f64>,
    factor: Vec<f64>,
    buffer: MemBuffer,
}

impl std::fmt::Debug for System {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("System").field("n", &self.layout.n).field("nnz", &self.values.len()).finish_non_exhaustive()
    }
}

impl System {
    /// The pattern of `layout` with the given couplings (pairs of its vertex
    /// blocks; fixed ends are skipped).
    ///
    /// The blocks are put in a fill-reducing order (of the block graph, see
    /// [`block_ordering`]) here, once: the system's layout numbers them in that order, and H is
    /// filled as the factorisation takes it (its lower triangle, by columns).
    /// So faer factorises it in place, where with H in vertex order it copied
    /// and permuted the whole matrix at every factorisation (6 % of an M3500
    /// Gauss-Newton run's profile, BENCHMARKS.md section 4). Callers take block ids from
    /// the returned system's layout.
    pub fn new(layout: Layout, couplings: impl Iterator<Item = (u32, u32)>) -> Result<Self, LinearError> {
        let blocks = layout.start.len();
        let in_vertex_order = sorted_pairs(couplings);
        let order = block_ordering(&layout.size, &in_vertex_order)?;
        let mut position = vec![0u32; blocks];
        for (k, &b) in order.iter().enumerate() {
            position[b] = k as u32;
        }
        let layout = layout.reordered(&order, &position);
        let relabel = |b: u32| if b == NONE { NONE } else { position[b as usize] };
        let pairs = sorted_pairs(in_vertex_order.iter().map(|&(a, b)| (relabel(a), relabel(b))));

        // Each column of block a holds: its diagonal block's rows from the
        // diagonal down, then the rows of its neighbours b > a (ascending).
        let mut offsets = Vec::with_capacity(pairs.len());
        let mut col_ptr = Vec::with_capacity(layout.n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        let mut k = 0;
        for a in 0..blocks {
            let first = k;
            let mut off = 0;
            while k < pairs.len() && pairs[k].0 as usize == a {
                let b = pairs[k].1;
                offsets.push((a as u32, b, off));
                off += layout.size[b as usize];
                k += 1;
            }
            let s = layout.start[a];
            for c in 0..layout.size[a] {
                row_idx.extend(s + c..s + layout.size[a]);
                for &(_, b, _) in &offsets[first..k] {
                    let t = layout.start[b as usize];
                    row_idx.extend(t..t + layout.size[b as usize]);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let nnz = row_idx.len();
        let n = layout.n;
        // faer's symbolic analysis reads a pattern in the identity ordering as
        // an upper triangle whatever side it is told, so it gets an upper one,
        // built from the blocks as the lower one was (a scalar transpose of the
        // lower one took as long as the analysis itself on small problems).
        let (upper_col_ptr, upper_row_idx) = analysed_pattern(&layout, &offsets);
        let upper = SymbolicSparseColMat::new_checked(n, n, upper_col_ptr, None, upper_row_idx);
        let symbolic_pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr.clone(), None, row_idx);
        let symbolic = analyse(upper.as_ref())?;
        let scratch = symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let buffer = MemBuffer::try_new(scratch).map_err(|e| LinearError::Setup(format!("{e:?}")))?;
        let factor = vec![0.0; symbolic.len_val()];

        Ok(System {
            layout,
            col_ptr,
            pairs: offsets,
            symbolic_pattern,
            symbolic,
            values: vec![0.0; nnz],
            rhs: vec![0.0; n],
            step: vec![0.0; n],
            factor,
            buffer,
        })
    }

    /// The number of entries of the Cholesky factor.
    #[cfg(test)]
    pub fn factor_len(&self) -> usize {
        self.factor.len()
    }

    /// Zeroes H and -b for a new linearisation.
    pub fn clear(&mut self) {
        self.values.fill(0.0);
        self.rhs.fill(0.0);
    }

    /// Where the pair of blocks (a < b) sits within a's columns.
    pub fn pair_offset(&self, a: u32, b: u32) -> usize {
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        let k = self.pairs.partition_point(|&(pa, pb, _)| (pa, pb) < (a, b));
        debug_assert!(self.pairs[k].0 == a && self.pairs[k].1 == b, "pair in the pattern");
        self.pairs[k].2
    }

    /// H[a, a] += m (lower triangle of the diagonal block).
    pub fn add_diagonal<const N: usize>(&mut self, a: u32, m: &SMatrix<f64, N, N>) {
        let start = self.layout.start[a as usize];
        for c in 0..N {
            let base = self.col_ptr[start + c];
            for r in c..N {
                self.values[base + r - c] += m[(r, c)];
            }
        }
    }

    /// H[a, b] += m for blocks a < b, where `offset` is [`Self::pair_offset`]`(a, b)`:
    /// stored as H[b, a] = m^T in a's columns.
    pub fn add_off_diagonal<const R: usize, const C: usize>(&mut self, a: u32, offset: usize, m: &SMatrix<f64, R, C>) {
        let start = self.layout.start[a as usize];
        for c in 0..R {
            // Past the diagonal block's R - c rows in column c.
            let base = self.col_ptr[start + c] + (R - c) + offset;
            for r in 0..C {
                self.values[base + r] += m[(c, r)];
            }
        }
    }

    /// -b[a] += g.
    pub fn add_rhs<const N: usize>(&mut self, a: u32, g: &nalgebra::SVector<f64, N>) {
        let start = self.layout.start[a as usize];
        for r in 0..N {
            self.rhs[start + r] += g[r];
        }
    }

    /// The diagonal of H, scalar by scalar.
    pub fn diagonal(&self) -> Vec<f64> {
        let mut d = Vec::with_capacity(self.layout.n);
        for col in 0..self.layout.n {
            // The diagonal entry is the first of each lower-triangle column.
            d.push(self.values[self.col_ptr[col]]);
        }
        d
    }

    /// Sets the diagonal to `diagonal[i] + lambda * scale[i]` (Levenberg-Marquardt
    /// damping; with lambda = 0 it restores the undamped system).
    pub fn set_diagonal(&mut self, diagonal: &[f64], lambda: f64, scale: &[f64]) {
        for col in 0..self.layout.n {
            let k = self.col_ptr[col];
            self.values[k] = diagonal[col] + lambda * scale[col];
        }
    }

    /// The solution of the last [`Self::solve`].
    pub fn step(&self) -> &[f64] {
        &self.step
    }

    /// Solves H dx = rhs into [`Self::step`] (H and rhs are left as they are).
    pub fn solve(&mut self) -> Result<(), LinearError> {
        let stack = MemStack::new(&mut self.buffer);
        let h = SparseColMatRef::new(self.symbolic_pattern.as_ref(), &self.values);
        let llt = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                h,
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| LinearError::NotPositiveDefinite)?;
        let n = self.layout.n;
        self.step.copy_from_slice(&self.rhs);
        let x = MatMut::from_column_major_slice_mut(&mut self.step, n, 1);
        llt.solve_in_place_with_conj(Conj::No, x, Par::Seq, stack);
        if self.step.iter().any(|v| !v.is_finite()) {
            return Err(LinearError::NotPositiveDefinite);
        }
        Ok(())
    }
}

/// AMD of a symmetric pattern given by its upper triangle by columns (each
/// column's rows ascending, its diagonal last): position -> index.
fn amd_of_upper(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>) -> Result<Vec<usize>, LinearError> {
    let nnz = row_idx.len();
    let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
    let mut perm = vec![0usize; n];
    let mut perm_inv = vec![0usize; n];
    let mut buffer =
        MemBuffer::try_new(amd::order_scratch::<usize>(n, nnz)).map_err(|e| LinearError::Setup(format!("{e:?}")))?;
    amd::order(&mut perm, &mut perm_inv, pattern.as_ref(), Default::default(), MemStack::new(&mut buffer))
        .map_err(|e| LinearError::Setup(format!("{e:?}")))?;
    Ok(perm)
}

/// A fill-reducing ordering (AMD) of `n` nodes joined by `pairs`: position -> node.
pub fn fill_reducing_order(n: usize, pairs: &[(usize, usize)]) -> Result<Vec<usize>, LinearError> {
    amd_of_pairs(n, pairs.iter().copied())
}

/// AMD of `n` nodes joined by `pairs` (in any order, either way round,
/// repeated or not; a node's pair with itself is no coupling): position -> node.
fn amd_of_pairs(n: usize, pairs: impl Iterator<Item = (usize, usize)>) -> Result<Vec<usize>, LinearError> {
    // The upper triangle by columns: each column's neighbours before it, then itself.
    let mut upper: Vec<(usize, usize)> =
        pairs.filter(|(a, b)| a != b).map(|(a, b)| if a < b { (b, a) } else { (a, b) }).collect();
    upper.sort_unstable();
    upper.dedup();
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::with_capacity(upper.len() + n);
    col_ptr.push(0);
    let mut k = 0;
    for b in 0..n {
        while k < upper.len() && upper[k].0 == b {
            row_idx.push(upper[k].1);
            k += 1;
        }
        row_idx.push(b);
        col_ptr.push(row_idx.len());
    }
    amd_of_upper(n, col_ptr, row_idx)
}

/// faer's symbolic analysis of an upper triangle's pattern, in its order.
///
/// [`System::new`] hands it fewer entries than H has ([`analysed_pattern`]),
/// and faer 0.24's numeric step reads only the factor's structure on the
/// path taken here: no permutation (the identity ordering) and H given by
/// its lower triangle, the side the supernodal factor wants. faer keeps the
/// analysed count of entries, and sizes by it the copies it makes to permute
/// or transpose H; with another ordering, `Side::Upper` or the simplicial
/// factor those copies would be too short (a panic, not a wrong factor).
/// The unit tests run the numeric step on such a system; check them after
/// a faer upgrade.
fn analyse(upper: SymbolicSparseColMatRef<'_, usize>) -> Result<SymbolicCholesky<usize>, LinearError> {
    factorize_symbolic_cholesky(
        upper,
        Side::Upper,
        SymmetricOrdering::Identity,
        // Pose graphs have dense 3x3 / 6x6 blocks: the supernodal factorisation
        // works on them with dense kernels, which faer's automatic choice
        // does not always see (on parking_garage it picks the simplicial one: 0.087 s
        // against 0.049 s forced, BENCHMARKS.md section 4).
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        },
    )
    .map_err(|e| LinearError::Setup(format!("{e:?}")))
}

/// The pattern faer's symbolic analysis gets, by columns of an upper
/// triangle: each diagonal block's upper triangle whole, and of each pair of
/// blocks (a < b, sorted, as [`System::new`] keeps them) only the first row of
/// a, against every column of b. Its factor has H's factor's structure, entry
/// for entry: a's dense diagonal block joins a's first scalar to the others,
/// so eliminating it couples them all to b, and the entries left out come
/// back as fill. The filled graph, so the tree, the column counts and the
/// supernodes, are the same; the analysis reads a block's row once, not once
/// per scalar (on sphere2500 a third of the entries).
fn analysed_pattern(layout: &Layout, pairs: &[(u32, u32, usize)]) -> (Vec<usize>, Vec<usize>) {
    let mut by_column: Vec<(u32, u32)> = pairs.iter().map(|&(a, b, _)| (b, a)).collect();
    by_column.sort_unstable();
    let mut col_ptr = Vec::with_capacity(layout.n + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0);
    let mut k = 0;
    for b in 0..layout.start.len() {
        let first = k;
        while k < by_column.len() && by_column[k].0 as usize == b {
            k += 1;
        }
        let s = layout.start[b];
        for c in 0..layout.size[b] {
            row_idx.extend(by_column[first..k].iter().map(|&(_, a)| layout.start[a as usize]));
            row_idx.extend(s..=s + c);
            col_ptr.push(row_idx.len());
        }
    }
    (col_ptr, row_idx)
}

/// The distinct pairs (a, b) with a < b of the couplings between two
/// different blocks, sorted (fixed ends skipped).
fn sorted_pairs(couplings: impl Iterator<Item = (u32, u32)>) -> Vec<(u32, u32)> {
    let mut pairs: Vec<(u32, u32)> = couplings
        .filter(|&(a, b)| a != NONE && b != NONE && a != b)
        .map(|(a, b)| if a < b { (a, b) } else { (b, a) })
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

/// A fill-reducing ordering of the block graph given by its pairs (a < b,
/// sorted) and its blocks' sizes: position -> block. The blocks of a vertex
/// stay together: ordering the small block graph is cheaper than the scalars,
/// and gives the factorisation dense blocks to work on.
///
/// AMD's order, unless its factorisation is heavy: then COLAMD's of the
/// distinct pairs taken as a Jacobian's rows (GTSAM orders by its constrained
/// variant, on one row per factor; here faer's defaults but for aggressive
/// absorption) is computed too, and the one whose factorisation takes fewer
/// flops is kept, AMD's on a tie (CHOLMOD likewise tries a second ordering
/// after a heavy AMD factor, and keeps the smaller factor). Neither is
/// better everywhere: COLAMD's factor of sphere2500 takes 10 % fewer flops,
/// of sphere_bignoise 23 % fewer, of cubicle 16 % more, of City10000 30 % more
/// (BENCHMARKS.md section 4). The trial costs about what AMD does, some 200 ns
/// an entry of the block pattern, or the flops of a factorisation at 13
/// GFLOP/s of 2,600 per entry; at a few percent saved over a handful of
/// factorisations it pays only beyond [`HEAVY_FACTOR`] flops per entry.
fn block_ordering(sizes: &[usize], pairs: &[(u32, u32)]) -> Result<Vec<usize>, LinearError> {
    let blocks = sizes.len();
    let amd = amd_of_pairs(blocks, pairs.iter().map(|&(a, b)| (a as usize, b as usize)))?;
    let amd_flops = factor_flops(&amd, sizes, pairs);
    if amd_flops <= HEAVY_FACTOR * (blocks + pairs.len()) as f64 {
        return Ok(amd);
    }
    let colamd = colamd_of_pairs(blocks, pairs)?;
    Ok(if factor_flops(&colamd, sizes, pairs) < amd_flops { colamd } else { amd })
}

/// Flops of one factorisation per entry of the block pattern (blocks and
/// pairs) beyond which [`block_ordering`] tries a second ordering.
const HEAVY_FACTOR: f64 = 10_000.0;

/// COLAMD of the matrix whose rows are the pairs and whose columns are the
/// blocks (a Jacobian's pattern, one row per coupling): position -> block.
fn colamd_of_pairs(blocks: usize, pairs: &[(u32, u32)]) -> Result<Vec<usize>, LinearError> {
    let mut col_ptr = vec![0usize; blocks + 1];
    for &(a, b) in pairs {
        col_ptr[a as usize + 1] += 1;
        col_ptr[b as usize + 1] += 1;
    }
    for b in 0..blocks {
        col_ptr[b + 1] += col_ptr[b];
    }
    let mut next = col_ptr.clone();
    let mut row_idx = vec![0usize; 2 * pairs.len()];
    for (row, &(a, b)) in pairs.iter().enumerate() {
        for end in [a as usize, b as usize] {
            row_idx[next[end]] = row;
            next[end] += 1;
        }
    }
    let nnz = row_idx.len();
    let pattern = SymbolicSparseColMat::new_checked(pairs.len(), blocks, col_ptr, None, row_idx);
    let mut perm = vec![0usize; blocks];
    let mut perm_inv = vec![0usize; blocks];
    let mut buffer = MemBuffer::try_new(colamd::order_scratch::<usize>(pairs.len(), blocks, nnz))
        .map_err(|e| LinearError::Setup(format!("{e:?}")))?;
    let control = colamd::Control { aggressive: false, ..Default::default() };
    colamd::order(&mut perm, &mut perm_inv, pattern.as_ref(), control, MemStack::new(&mut buffer))
        .map_err(|e| LinearError::Setup(format!("{e:?}")))?;
    Ok(perm)
}

/// The flops of a Cholesky factorisation of the block graph (`sizes` per
/// block, `pairs` a < b) eliminated in `order` (position -> block): each
/// scalar column with m entries on and below the diagonal counts m^2. The
/// factor's block pattern comes from its elimination tree, each row's
/// subtree walked once (Liu's algorithm), so the cost is the factor's
/// number of blocks (and a sort of the pairs).
fn factor_flops(order: &[usize], sizes: &[usize], pairs: &[(u32, u32)]) -> f64 {
    let n = order.len();
    let mut position = vec![0usize; n];
    for (k, &b) in order.iter().enumerate() {
        position[b] = k;
    }
    // Each pair as (later, earlier) in the order, grouped by the later one.
    let mut lower: Vec<(usize, usize)> = pairs
        .iter()
        .map(|&(a, b)| {
            let (p, q) = (position[a as usize], position[b as usize]);
            if p > q { (p, q) } else { (q, p) }
        })
        .collect();
    lower.sort_unstable();
    let mut parent = vec![usize::MAX; n];
    let mut visited = vec![usize::MAX; n];
    // Per position: the scalars of the factor's rows below its diagonal block.
    let mut below = vec![0usize; n];
    let mut k = 0;
    for j in 0..n {
        visited[j] = j;
        let size_j = sizes[order[j]];
        while k < lower.len() && lower[k].0 == j {
            // Row j of the factor holds every column on the path up from
            // this neighbour to the part of the tree row j already reached.
            let mut i = lower[k].1;
            while visited[i] != j {
                visited[i] = j;
                below[i] += size_j;
                if parent[i] == usize::MAX {
                    parent[i] = j;
                }
                i = parent[i];
            }
            k += 1;
        }
    }
    let mut flops = 0.0;
    for (p, &b) in order.iter().enumerate() {
        for c in 0..sizes[b] {
            let m = (below[p] + sizes[b] - c) as f64;
            flops += m * m;
        }
    }
    flops
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    use super::*;

    /// Deterministic numbers in [-1, 1).
    struct Numbers(u64);
    impl Numbers {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// H[a, b] += m through the system's block calls, for blocks of 2 or 3 scalars.
    fn add(sys: &mut System, a: u32, b: u32, m: &DMatrix<f64>) {
        fn fixed<const R: usize, const C: usize>(m: &DMatrix<f64>) -> SMatrix<f64, R, C> {
            SMatrix::<f64, R, C>::from_iterator(m.iter().copied())
        }
        if a == b {
            match m.nrows() {
                2 => sys.add_diagonal(a, &fixed::<2, 2>(m)),
                _ => sys.add_diagonal(a, &fixed::<3, 3>(m)),
            }
            return;
        }
        // The call takes the earlier block's rows.
        let (a, b, m) = if a < b { (a, b, m.clone()) } else { (b, a, m.transpose()) };
        let offset = sys.pair_offset(a, b);
        match (m.nrows(), m.ncols()) {
            (2, 2) => sys.add_off_diagonal(a, offset, &fixed::<2, 2>(&m)),
            (2, 3) => sys.add_off_diagonal(a, offset, &fixed::<2, 3>(&m)),
            (3, 2) => sys.add_off_diagonal(a, offset, &fixed::<3, 2>(&m)),
            _ => sys.add_off_diagonal(a, offset, &fixed::<3, 3>(&m)),
        }
    }

    /// The blocks go in the system's own order and H in its lower triangle;
    /// whatever the order, the step is the one a dense Cholesky gives, in the
    /// layout's scalars.
    #[test]
    fn the_system_solves_what_a_dense_cholesky_solves() {
        let sizes = [3usize, 2, 3, 3, 2, 3, 2];
        let fixed = [false, false, true, false, false, false, false];
        let vertex_pairs = [(4, 0), (0, 1), (1, 3), (3, 4), (2, 3), (0, 3), (6, 5), (5, 1), (4, 0), (6, 0)];
        let layout = Layout::new(sizes.iter().copied(), &fixed);
        let couplings: Vec<(u32, u32)> =
            vertex_pairs.iter().map(|&(u, v)| (layout.block_of[u], layout.block_of[v])).collect();
        let Ok(mut sys) = System::new(layout, couplings.into_iter()) else { panic!("a valid pattern") };
        let (n, block_of) = (sys.layout.n, sys.layout.block_of.clone());
        let mut numbers = Numbers(7);
        let mut dense = DMatrix::<f64>::zeros(n, n);
        let add_dense = |sys: &System, dense: &mut DMatrix<f64>, a: u32, b: u32, m: &DMatrix<f64>| {
            let (ra, rb) = (sys.layout.start[a as usize], sys.layout.start[b as usize]);
            let mut view = dense.view_mut((ra, rb), (m.nrows(), m.ncols()));
            view += m;
        };
        for &(u, v) in &vertex_pairs {
            let (a, b) = (block_of[u], block_of[v]);
            if a == NONE || b == NONE {
                continue;
            }
            let m = DMatrix::from_fn(sizes[u], sizes[v], |_, _| numbers.next());
            add(&mut sys, a, b, &m);
            add_dense(&sys, &mut dense, a, b, &m);
            add_dense(&sys, &mut dense, b, a, &m.transpose());
        }
        // Diagonal blocks that make H diagonally dominant, so positive definite.
        for (v, &size) in sizes.iter().enumerate() {
            let a = block_of[v];
            if a == NONE {
                continue;
            }
            let s = DMatrix::from_fn(size, size, |_, _| 0.1 * numbers.next());
            let m = &s + s.transpose() + DMatrix::identity(size, size) * 20.0;
            add(&mut sys, a, a, &m);
            add_dense(&sys, &mut dense, a, a, &m);
        }
        let rhs = DVector::from_fn(n, |_, _| numbers.next());
        sys.rhs.copy_from_slice(rhs.as_slice());
        assert_eq!(sys.solve(), Ok(()));
        let Some(chol) = dense.clone().cholesky() else { panic!("H is positive definite") };
        let want = chol.solve(&rhs);
        for (got, want) in sys.step().iter().zip(want.iter()) {
            assert!((got - want).abs() < 1e-12, "{got} against {want}");
        }
        // And the diagonal is read where it was written.
        let diagonal = sys.diagonal();
        for (k, d) in diagonal.iter().enumerate() {
            assert_eq!(*d, dense[(k, k)]);
        }
    }

    /// A random block graph: a chain of `n` blocks of `sizes` (cycled), and
    /// `closures` pairs between blocks at random, sorted and distinct as
    /// [`System::new`] keeps them.
    fn random_graph(n: usize, sizes: &[usize], closures: usize, seed: u64) -> (Vec<usize>, Vec<(u32, u32)>) {
        let sizes: Vec<usize> = (0..n).map(|b| sizes[b % sizes.len()]).collect();
        let mut numbers = Numbers(seed);
        let mut pairs: Vec<(u32, u32)> = (1..n as u32).map(|b| (b - 1, b)).collect();
        for _ in 0..closures {
            let a = ((numbers.next() + 1.0) * 0.5 * n as f64) as u32 % n as u32;
            let b = ((numbers.next() + 1.0) * 0.5 * n as f64) as u32 % n as u32;
            if a != b {
                pairs.push((a.min(b), a.max(b)));
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        (sizes, pairs)
    }

    /// The flops counted from the block elimination tree are those of the
    /// scalar factor faer's own analysis finds: the sum of its columns'
    /// counts squared, with blocks of different sizes, in a random order.
    #[test]
    fn factor_flops_are_the_scalar_factors() {
        use faer::sparse::linalg::cholesky::simplicial::prefactorize_symbolic_cholesky;
        for seed in 1..6 {
            let (sizes, mut pairs) = random_graph(60, &[3, 2, 6], 40, seed);
            // A forest: some chain links out, the last block alone.
            pairs.retain(|&(a, b)| (b - a != 1 || a % 7 != 3) && b != 59);
            let mut numbers = Numbers(seed + 100);
            let mut order: Vec<usize> = (0..sizes.len()).collect();
            for k in (1..order.len()).rev() {
                let j = ((numbers.next() + 1.0) * 0.5 * (k + 1) as f64) as usize % (k + 1);
                order.swap(k, j);
            }
            // The scalar pattern's upper triangle in that order.
            let mut start = vec![0usize; sizes.len()];
            let mut n = 0;
            for &b in &order {
                start[b] = n;
                n += sizes[b];
            }
            let mut columns: Vec<Vec<usize>> = vec![Vec::new(); n];
            let mut couple = |a: usize, b: usize| {
                let end = start[b] + sizes[b];
                for r in start[a]..start[a] + sizes[a] {
                    for column in &mut columns[r.clamp(start[b], end)..end] {
                        column.push(r);
                    }
                }
            };
            for b in 0..sizes.len() {
                couple(b, b);
            }
            for &(a, b) in &pairs {
                couple(a as usize, b as usize);
                couple(b as usize, a as usize);
            }
            let mut col_ptr = vec![0usize];
            let mut row_idx = Vec::new();
            for mut c in columns {
                c.sort_unstable();
                c.dedup();
                row_idx.extend(c);
                col_ptr.push(row_idx.len());
            }
            let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
            let (mut etree, mut counts) = (vec![0isize; n], vec![0usize; n]);
            let mut buffer =
                MemBuffer::new(faer::sparse::linalg::cholesky::simplicial::prefactorize_symbolic_cholesky_scratch::<
                    usize,
                >(n, 0));
            prefactorize_symbolic_cholesky(&mut etree, &mut counts, pattern.as_ref(), MemStack::new(&mut buffer));
            let want: f64 = counts.iter().map(|&m| (m * m) as f64).sum();
            assert_eq!(factor_flops(&order, &sizes, &pairs), want, "seed {seed}");
        }
    }

    /// The pattern faer's analysis gets (a block's first row per pair) gives
    /// the factor of H's whole upper triangle: the same supernodes with the
    /// same rows, with blocks of different sizes and a fixed vertex.
    #[test]
    fn the_analysed_pattern_gives_the_whole_triangles_factor() {
        use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;
        for seed in 1..6 {
            let (sizes, pairs) = random_graph(80, &[3, 2, 6], 60, seed);
            let mut fixed = vec![false; sizes.len()];
            fixed[7] = true;
            let layout = Layout::new(sizes.iter().copied(), &fixed);
            let couplings: Vec<(u32, u32)> =
                pairs.iter().map(|&(a, b)| (layout.block_of[a as usize], layout.block_of[b as usize])).collect();
            let Ok(sys) = System::new(layout, couplings.into_iter()) else { panic!("a valid pattern") };
            // H's whole upper triangle: the transpose of the lower one the system fills.
            let n = sys.layout.n;
            let mut columns: Vec<Vec<usize>> = vec![Vec::new(); n];
            for c in 0..n {
                for &r in &sys.symbolic_pattern.row_idx()[sys.col_ptr[c]..sys.col_ptr[c + 1]] {
                    columns[r].push(c);
                }
            }
            let mut col_ptr = vec![0usize];
            let mut row_idx = Vec::new();
            for c in columns {
                row_idx.extend(c);
                col_ptr.push(row_idx.len());
            }
            let whole = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
            let Ok(want) = analyse(whole.as_ref()) else { panic!("an analysis") };
            let (SymbolicCholeskyRaw::Supernodal(got), SymbolicCholeskyRaw::Supernodal(want)) =
                (sys.symbolic.raw(), want.raw())
            else {
                panic!("supernodal, as forced")
            };
            assert!(got.n_supernodes() > 1, "seed {seed}: more than one supernode");
            assert_eq!(got.supernode_begin(), want.supernode_begin(), "seed {seed}");
            assert_eq!(got.col_ptr_for_row_idx(), want.col_ptr_for_row_idx(), "seed {seed}");
            assert_eq!(got.row_idx(), want.row_idx(), "seed {seed}");
            assert_eq!(got.len_val(), want.len_val(), "seed {seed}");
        }
    }

    /// A light factor keeps AMD's order even where COLAMD's is lighter (the
    /// trial would cost more than it saves); a heavy one gets the ordering
    /// with the fewer flops, which is COLAMD's on some graphs and AMD's on others.
    #[test]
    fn a_heavy_factor_gets_the_lighter_of_two_orderings() {
        let (sizes, pairs) = random_graph(40, &[3], 10, 11);
        let Ok(order) = block_ordering(&sizes, &pairs) else { panic!("an ordering") };
        let amd = amd_of(&pairs, sizes.len());
        let Ok(colamd) = colamd_of_pairs(sizes.len(), &pairs) else { panic!("an ordering") };
        let amd_flops = factor_flops(&amd, &sizes, &pairs);
        assert!(amd_flops <= HEAVY_FACTOR * (sizes.len() + pairs.len()) as f64, "a chain with a few closures is light");
        assert!(factor_flops(&colamd, &sizes, &pairs) < amd_flops, "and COLAMD's factor of it lighter");
        assert_eq!(order, amd);
        let (mut colamd_kept, mut amd_kept) = (0, 0);
        for seed in 1..13 {
            let (sizes, pairs) = random_graph(300, &[6], 300, seed);
            let Ok(order) = block_ordering(&sizes, &pairs) else { panic!("an ordering") };
            let Ok(colamd) = colamd_of_pairs(sizes.len(), &pairs) else { panic!("an ordering") };
            let (flops, amd_flops, colamd_flops) = (
                factor_flops(&order, &sizes, &pairs),
                factor_flops(&amd_of(&pairs, sizes.len()), &sizes, &pairs),
                factor_flops(&colamd, &sizes, &pairs),
            );
            assert!(amd_flops > HEAVY_FACTOR * (sizes.len() + pairs.len()) as f64, "seed {seed} is heavy");
            assert_eq!(flops, amd_flops.min(colamd_flops), "seed {seed}");
            if colamd_flops < amd_flops {
                colamd_kept += 1;
            } else {
                amd_kept += 1;
            }
        }
        assert!(colamd_kept > 0 && amd_kept > 0, "COLAMD kept {colamd_kept} times, AMD {amd_kept}");
    }

    fn amd_of(pairs: &[(u32, u32)], n: usize) -> Vec<usize> {
        let Ok(order) = amd_of_pairs(n, pairs.iter().map(|&(a, b)| (a as usize, b as usize))) else {
            panic!("an ordering")
        };
        order
    }
}
