//! The one place the trainer calls `gemm` (the f32 GEMM crate burn's `flex` backend also
//! uses): a safe, bounds-checked wrapper over strided matrix views, and the element-wise
//! SIMD dispatch. Each product is one gemm call on one thread: whether gemm computes a
//! product's halves exactly as the whole depends on the shape (for an `m × k` by `k × 1`
//! product with 257 ≤ m ≤ 512 it picks another kernel for the halves), so the update does
//! not split products; its parallelism is in independent pieces of work (the twin critics,
//! the members of an ensemble), whose numbers cannot depend on the thread count.
#![allow(unsafe_code)]

use gemm::Parallelism;

/// A read-only matrix view: element (r, c) is `data[r·rs + c·cs]`.
#[derive(Debug, Clone, Copy)]
pub struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// A row-major `rows × cols` matrix.
    ///
    /// # Panics
    /// If `data` does not hold exactly `rows · cols` values.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert_eq!(Some(data.len()), rows.checked_mul(cols), "a {rows} x {cols} matrix needs rows · cols values");
        Self { data, rows, cols, rs: cols, cs: 1 }
    }

    /// The transpose (a view, no copy).
    pub fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs, ..self }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Whether every element the view names lies inside its slice (no arithmetic wraps).
    fn in_bounds(&self) -> bool {
        if self.rows == 0 || self.cols == 0 {
            return true;
        }
        let last = (self.rows - 1)
            .checked_mul(self.rs)
            .zip((self.cols - 1).checked_mul(self.cs))
            .and_then(|(r, c)| r.checked_add(c));
        last.is_some_and(|last| last < self.data.len())
            && isize::try_from(self.rs).is_ok()
            && isize::try_from(self.cs).is_ok()
    }
}

/// `dst = a · b` (or `dst += a · b` with `accumulate`), `dst` row-major `a.rows × b.cols`.
///
/// # Panics
/// On mismatched shapes or a view outside its slice.
pub fn matmul(dst: &mut [f32], a: Mat<'_>, b: Mat<'_>, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions differ: {m} x {k} times {} x {n}", b.rows);
    assert_eq!(dst.len(), m * n, "the product is {m} x {n}");
    assert!(a.in_bounds() && b.in_bounds(), "matrix view outside its data");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    // SAFETY: `dst` is a row-major m × n buffer of exactly m·n values (checked above) and
    // exclusively borrowed; every element gemm reads from `a` and `b` lies inside their
    // slices (`in_bounds`, with nonnegative strides); the shapes agree (checked above).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// Runs `f` compiled for the best instruction set this CPU has (AVX-512, AVX2 or plain
/// x86-64, chosen at run time by `pulp`, gemm's dispatcher), so that the element-wise loops
/// inside it vectorise. Integer and float results are those of the plain code: Rust does
/// not contract `a * b + c` into an FMA.
#[inline(always)]
pub fn simd<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: Mat<'_>, b: Mat<'_>) -> Vec<f32> {
        let mut out = vec![0.0f32; a.rows * b.cols];
        for r in 0..a.rows {
            for c in 0..b.cols {
                out[r * b.cols + c] =
                    (0..a.cols).map(|k| a.data[r * a.rs + k * a.cs] * b.data[k * b.rs + c * b.cs]).sum();
            }
        }
        out
    }

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|k| (((k * 31 + seed * 17) % 23) as f32 - 11.0) / 7.0).collect()
    }

    #[test]
    fn products_of_transposed_views_match_the_naive_product() {
        let (x, y) = (values(37 * 5, 1), values(5 * 9, 2));
        let (a, b) = (Mat::new(&x, 37, 5), Mat::new(&y, 5, 9));
        let want = naive(a, b);
        let mut got = vec![0.0; 37 * 9];
        matmul(&mut got, a, b, false);
        // aᵀ stored as its own matrix, then viewed back through .t()
        let xr = &x;
        let at: Vec<f32> = (0..5).flat_map(|c| (0..37).map(move |r| xr[r * 5 + c])).collect();
        let mut via_t = vec![0.0; 37 * 9];
        matmul(&mut via_t, Mat::new(&at, 5, 37).t(), b, false);
        for ((g, t), w) in got.iter().zip(&via_t).zip(&want) {
            assert!((g - w).abs() < 1e-4 && (t - w).abs() < 1e-4, "{g} {t} {w}");
        }
        // accumulate adds
        matmul(&mut got, a, b, true);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - 2.0 * w).abs() < 2e-4);
        }
    }

    #[test]
    fn views_that_would_wrap_are_refused() {
        let x = values(4, 0);
        let wide = Mat { data: &x, rows: 2, cols: 2, rs: usize::MAX / 2, cs: 1 };
        assert!(!wide.in_bounds());
        assert!(Mat::new(&x, 2, 2).in_bounds() && Mat::new(&x, 2, 2).t().in_bounds());
        assert!(std::panic::catch_unwind(|| Mat::new(&x, 274_177, 67_280_421_310_721)).is_err());
    }

    #[test]
    #[should_panic(expected = "inner dimensions differ")]
    fn mismatched_shapes_are_refused() {
        let (x, y) = (values(6, 0), values(6, 0));
        let mut out = vec![0.0; 4];
        matmul(&mut out, Mat::new(&x, 2, 3), Mat::new(&y, 2, 3), false);
    }
}
