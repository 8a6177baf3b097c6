//! Products of the solvers' small fixed-size blocks (Jacobians, information
//! matrices, residuals), rounded exactly as nalgebra's `*` rounds them.
//!
//! Why: nalgebra's product of two fixed-size matrices is a general routine
//! (a loop of `gemv`s over strided storage) that the compiler does not
//! inline here (its own symbol, 30 % of a Gauss-Seidel sweep's time in space:
//! BENCHMARKS.md section 5). These are the same sums in the same
//! order, in loops of fixed length for the compiler to unroll: each entry of A B is
//! `a[i][0] b[0][j] + a[i][1] b[1][j] + ...`, added left to right from the
//! first product, as nalgebra's `gemv` adds them. Rust never fuses a
//! multiply and an add, so every solver's numbers stay the same to the bit
//! (the tests below compare them with nalgebra's).

use nalgebra::{ArrayStorage, SMatrix};

/// A B, as nalgebra's `a * b` rounds it.
#[inline(always)]
#[allow(clippy::needless_range_loop, reason = "the indices are the sums' order, written out")]
pub(super) fn mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    const { assert!(K > 0, "a product over no terms") };
    // Column-major: a[k] is A's column k, b[j][k] is B's entry (k, j).
    // Index loops over the constant sizes: the compiler unrolls them whatever
    // it decides about inlining iterator adapters, which it did not always do
    // in the solvers' larger functions (a zip and a skip left in the loop made
    // a parking_garage solve count 13 % more instructions in one build).
    let (a, b) = (&a.data.0, &b.data.0);
    let mut c = [[0.0; R]; C];
    for j in 0..C {
        for i in 0..R {
            c[j][i] = a[0][i] * b[j][0];
        }
        for k in 1..K {
            for i in 0..R {
                c[j][i] += a[k][i] * b[j][k];
            }
        }
    }
    SMatrix::from_data(ArrayStorage(c))
}

/// A^T B, as nalgebra's `a.transpose() * b` rounds it.
#[inline(always)]
pub(super) fn tr_mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, K, R>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    mul(&a.transpose(), b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Entries of every size and sign, whose sums round differently in
    /// another order: a change of order fails the bitwise comparison.
    fn awkward<const R: usize, const C: usize>(seed: &mut u64) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let mantissa = (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let exponent = ((*seed >> 3) % 40) as i32 - 20;
            mantissa * 2f64.powi(exponent)
        })
    }

    fn same_bits<const R: usize, const C: usize>(x: &SMatrix<f64, R, C>, y: &SMatrix<f64, R, C>) -> bool {
        x.iter().zip(y.iter()).all(|(p, q)| p.to_bits() == q.to_bits())
    }

    #[test]
    fn products_round_as_nalgebra_rounds_them() {
        let mut seed = 7;
        let mut reordered_differs = false;
        for _ in 0..2000 {
            let (j, w) = (awkward::<6, 6>(&mut seed), awkward::<6, 6>(&mut seed));
            let r = awkward::<6, 1>(&mut seed);
            assert!(same_bits(&mul(&w, &j), &(w * j)));
            assert!(same_bits(&tr_mul(&j, &w), &(j.transpose() * w)));
            assert!(same_bits(&mul(&tr_mul(&j, &w), &j), &(j.transpose() * w * j)));
            assert!(same_bits(&mul(&w, &r), &(w * r)));
            let (j3, w3) = (awkward::<3, 6>(&mut seed), awkward::<3, 3>(&mut seed));
            assert!(same_bits(&tr_mul(&j3, &mul(&w3, &j3)), &(j3.transpose() * (w3 * j3))));
            let (a, b) = (awkward::<2, 3>(&mut seed), awkward::<3, 2>(&mut seed));
            assert!(same_bits(&mul(&a, &b), &(a * b)));
            // The comparison can tell orders apart: summed from the last term, most differ.
            let backwards = SMatrix::<f64, 6, 6>::from_fn(|i, k| (0..6).rev().map(|m| w[(i, m)] * j[(m, k)]).sum());
            reordered_differs |= !same_bits(&backwards, &(w * j));
        }
        assert!(reordered_differs);
    }

    /// Structural zeros keep their sign as nalgebra's products keep it: a
    /// column of -0 times positive entries is -0, which a sum started from
    /// +0 would make +0.
    #[test]
    fn negative_zeros_stay_negative() {
        let mut seed = 11;
        let a = awkward::<6, 6>(&mut seed).abs();
        let mut b = awkward::<6, 6>(&mut seed);
        b.set_column(2, &SMatrix::<f64, 6, 1>::repeat(-0.0));
        let (ours, theirs) = (mul(&a, &b), a * b);
        assert!(same_bits(&ours, &theirs));
        assert!(ours.column(2).iter().all(|x| x.to_bits() == (-0.0f64).to_bits()), "{ours}");
        let mut j = awkward::<3, 3>(&mut seed);
        j.set_column(0, &SMatrix::<f64, 3, 1>::zeros());
        let w = awkward::<3, 3>(&mut seed);
        assert!(same_bits(&mul(&tr_mul(&j, &w), &j), &(j.transpose() * w * j)));
    }
}
