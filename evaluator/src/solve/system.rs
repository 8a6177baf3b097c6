//! The normal equations H dx = -b of one linearisation, in a block-sparse
//! pattern fixed by the graph, and their solution by sparse Cholesky (faer).
//!
//! The pattern and its fill-reducing ordering (AMD) and symbolic factorisation
//! are computed once; every iteration only refills the values and factorises
//! numerically.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::{SupernodalThreshold, amd};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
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

/// The normal equations with their fixed pattern (upper triangle, by columns).
pub struct System {
    pub layout: Layout,
    col_ptr: Vec<usize>,
    /// Per block: where its diagonal block starts within each of its columns.
    diag_offset: Vec<usize>,
    /// Per pair of blocks (a < b): its position within b's columns, sorted by (b, a).
    pairs: Vec<(u32, u32, usize)>,
    symbolic_pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    /// H's values (upper triangle) and the right-hand side -b.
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
    /// The pattern of `layout` with the given couplings (pairs of vertex blocks; fixed ends are skipped).
    pub fn new(layout: Layout, couplings: impl Iterator<Item = (u32, u32)>) -> Result<Self, LinearError> {
        let blocks = layout.start.len();
        let mut pairs: Vec<(u32, u32)> = couplings
            .filter(|&(a, b)| a != NONE && b != NONE && a != b)
            .map(|(a, b)| if a < b { (b, a) } else { (a, b) })
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        // Each column of block b holds: the rows of its neighbours a < b (ascending), then its diagonal block.
        let mut offsets = Vec::with_capacity(pairs.len());
        let mut diag_offset = Vec::with_capacity(blocks);
        let mut k = 0;
        for b in 0..blocks {
            let mut off = 0;
            while k < pairs.len() && pairs[k].0 as usize == b {
                let a = pairs[k].1;
                offsets.push((b as u32, a, off));
                off += layout.size[a as usize];
                k += 1;
            }
            diag_offset.push(off);
        }
        let mut col_ptr = Vec::with_capacity(layout.n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        let mut k = 0;
        for b in 0..blocks {
            let first = k;
            while k < offsets.len() && offsets[k].0 as usize == b {
                k += 1;
            }
            for c in 0..layout.size[b] {
                for &(_, a, _) in &offsets[first..k] {
                    let s = layout.start[a as usize];
                    row_idx.extend(s..s + layout.size[a as usize]);
                }
                let s = layout.start[b];
                row_idx.extend(s..=s + c);
                col_ptr.push(row_idx.len());
            }
        }
        let nnz = row_idx.len();
        let n = layout.n;
        let symbolic_pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr.clone(), None, row_idx);
        let (fwd, inv) = block_ordering(&layout, &offsets)?;
        let perm = PermRef::new_checked(&fwd, &inv, n);
        let symbolic = factorize_symbolic_cholesky(
            symbolic_pattern.as_ref(),
            Side::Upper,
            SymmetricOrdering::Custom(perm),
            // Pose graphs have dense 3x3 / 6x6 blocks: the supernodal factorisation
            // works on them with dense kernels, which faer's automatic choice
            // does not always see (on parking_garage it picks the simplicial one: 0.087 s
            // against 0.049 s forced, BENCHMARKS.md section 4).
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| LinearError::Setup(format!("{e:?}")))?;
        let scratch = symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let buffer = MemBuffer::try_new(scratch).map_err(|e| LinearError::Setup(format!("{e:?}")))?;
        let factor = vec![0.0; symbolic.len_val()];

        Ok(System {
            layout,
            col_ptr,
            diag_offset,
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

    /// Zeroes H and -b for a new linearisation.
    pub fn clear(&mut self) {
        self.values.fill(0.0);
        self.rhs.fill(0.0);
    }

    /// Where the pair of blocks (a < b) sits within b's columns.
    pub fn pair_offset(&self, a: u32, b: u32) -> usize {
        let (b, a) = if a < b { (b, a) } else { (a, b) };
        let k = self.pairs.partition_point(|&(pb, pa, _)| (pb, pa) < (b, a));
        debug_assert!(self.pairs[k].0 == b && self.pairs[k].1 == a, "pair in the pattern");
        self.pairs[k].2
    }

    /// H[a, a] += m (upper triangle of the diagonal block).
    pub fn add_diagonal<const N: usize>(&mut self, a: u32, m: &SMatrix<f64, N, N>) {
        let (start, off) = (self.layout.start[a as usize], self.diag_offset[a as usize]);
        for c in 0..N {
            let base = self.col_ptr[start + c] + off;
            for r in 0..=c {
                self.values[base + r] += m[(r, c)];
            }
        }
    }

    /// H[a, b] += m for blocks a < b, where `offset` is [`Self::pair_offset`]`(a, b)`.
    pub fn add_off_diagonal<const R: usize, const C: usize>(&mut self, b: u32, offset: usize, m: &SMatrix<f64, R, C>) {
        let start = self.layout.start[b as usize];
        for c in 0..C {
            let base = self.col_ptr[start + c] + offset;
            for r in 0..R {
                self.values[base + r] += m[(r, c)];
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
            // The diagonal entry is the last of each upper-triangle column.
            d.push(self.values[self.col_ptr[col + 1] - 1]);
        }
        d
    }

    /// Sets the diagonal to `diagonal[i] + lambda * scale[i]` (Levenberg-Marquardt
    /// damping; with lambda = 0 it restores the undamped system).
    pub fn set_diagonal(&mut self, diagonal: &[f64], lambda: f64, scale: &[f64]) {
        for col in 0..self.layout.n {
            let k = self.col_ptr[col + 1] - 1;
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
                Side::Upper,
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
    let mut upper: Vec<(usize, usize)> =
        pairs.iter().filter(|(a, b)| a != b).map(|&(a, b)| if a < b { (b, a) } else { (a, b) }).collect();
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

/// A fill-reducing ordering (AMD) of the block graph, expanded to scalars: the
/// blocks of a vertex stay together, and ordering the small block graph is
/// cheaper and gives the factorisation dense blocks to work on.
fn block_ordering(layout: &Layout, pairs: &[(u32, u32, usize)]) -> Result<(Vec<usize>, Vec<usize>), LinearError> {
    let blocks = layout.start.len();
    // The upper triangle of the block graph by columns: neighbours a < b, then b itself.
    let mut col_ptr = Vec::with_capacity(blocks + 1);
    let mut row_idx = Vec::with_capacity(pairs.len() + blocks);
    col_ptr.push(0);
    let mut k = 0;
    for b in 0..blocks {
        while k < pairs.len() && pairs[k].0 as usize == b {
            row_idx.push(pairs[k].1 as usize);
            k += 1;
        }
        row_idx.push(b);
        col_ptr.push(row_idx.len());
    }
    let perm = amd_of_upper(blocks, col_ptr, row_idx)?;
    let mut fwd = Vec::with_capacity(layout.n);
    for &b in &perm {
        let s = layout.start[b];
        fwd.extend(s..s + layout.size[b]);
    }
    let mut inv = vec![0usize; layout.n];
    for (new, &old) in fwd.iter().enumerate() {
        inv[old] = new;
    }
    Ok((fwd, inv))
}
