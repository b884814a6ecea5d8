//! Would another f32 GEMM crate make the TD3+BC update faster on this CPU? Times `gemm`
//! (what the trainer calls), `faer` and `matrixmultiply` on every product shape of one
//! update of the paper's networks (actor and twin critics 2 × 256, batch 256; 20 features,
//! the critics read 21), on one thread, checks that they give the same bits, measures this
//! core's FMA peak, and prints the GEMM-only ceiling of updates/s: the time of one
//! update's products at each crate's per-shape rate, with nothing else in the update.
//! The crates take turns over rounds (this machine's speed drifts); each figure is the
//! median of its rounds.
//!
//!   cargo run --release --manifest-path benches/gemm-libraries/Cargo.toml
#![allow(unsafe_code)]

use std::time::Instant;

const BATCH: usize = 256;
const HIDDEN: usize = 256;
const ACTOR_IN: usize = 20;
const CRITIC_IN: usize = 21;
const ROUNDS: usize = 7;

/// A strided f32 matrix view: element (r, c) at `d[r·rs + c·cs]`.
#[derive(Clone, Copy)]
struct View<'a> {
    d: &'a [f32],
    rows: usize,
    cols: usize,
    rs: isize,
    cs: isize,
}

fn row_major(d: &[f32], rows: usize, cols: usize) -> View<'_> {
    assert_eq!(d.len(), rows * cols);
    View { d, rows, cols, rs: cols as isize, cs: 1 }
}

fn t(v: View<'_>) -> View<'_> {
    View { rows: v.cols, cols: v.rows, rs: v.cs, cs: v.rs, ..v }
}

type Product = fn(&mut [f32], View<'_>, View<'_>);

/// `(m, k, n)` of `dst = a · b`, after checking that the inner dimensions agree and that
/// `dst` holds exactly the m × n product.
fn dims(dst: &[f32], a: View<'_>, b: View<'_>) -> (usize, usize, usize) {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    assert_eq!(dst.len(), a.rows * b.cols, "the product is {} x {}", a.rows, b.cols);
    (a.rows, a.cols, b.cols)
}

// SAFETY (all three): `dims` checked the shapes and that `dst` is the row-major m × n
// buffer, and the views are built by `row_major`/`t` over slices that hold every element
// they name.
fn by_gemm(dst: &mut [f32], a: View<'_>, b: View<'_>) {
    let (m, k, n) = dims(dst, a, b);
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.d.as_ptr(),
            a.cs,
            a.rs,
            b.d.as_ptr(),
            b.cs,
            b.rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn by_faer(dst: &mut [f32], a: View<'_>, b: View<'_>) {
    let (m, k, n) = dims(dst, a, b);
    let lhs = unsafe { faer::MatRef::from_raw_parts(a.d.as_ptr(), m, k, a.rs, a.cs) };
    let rhs = unsafe { faer::MatRef::from_raw_parts(b.d.as_ptr(), k, n, b.rs, b.cs) };
    let out = faer::MatMut::from_row_major_slice_mut(dst, m, n);
    faer::linalg::matmul::matmul(out, faer::Accum::Replace, lhs, rhs, 1.0f32, faer::Par::Seq);
}

fn by_matrixmultiply(dst: &mut [f32], a: View<'_>, b: View<'_>) {
    let (m, k, n) = dims(dst, a, b);
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.d.as_ptr(),
            a.rs,
            a.cs,
            b.d.as_ptr(),
            b.rs,
            b.cs,
            0.0,
            dst.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Seeded values in [−0.5, 0.5).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// FLOP/s of independent 8-wide FMA chains (12 accumulators hide the latency).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_peak_gflops() -> f64 {
    use std::arch::x86_64::*;
    let (b, c) = (_mm256_set1_ps(1.000_000_1), _mm256_set1_ps(1e-7));
    let mut acc = [_mm256_setzero_ps(); 12];
    let iterations = 20_000_000usize;
    let start = Instant::now();
    for _ in 0..iterations {
        for a in &mut acc {
            *a = _mm256_fmadd_ps(*a, b, c);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let mut out = [0f32; 8];
    let mut sum = 0.0;
    for a in acc {
        // SAFETY: `out` holds 8 f32, what an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), a) };
        sum += out[0];
    }
    std::hint::black_box(sum);
    (iterations * 12 * 8 * 2) as f64 / seconds / 1e9
}

fn main() {
    let x_actor = values(BATCH * ACTOR_IN, 1);
    let x_critic = values(BATCH * CRITIC_IN, 2);
    let h = values(BATCH * HIDDEN, 3);
    let dz = values(BATCH * HIDDEN, 4);
    let w = values(HIDDEN * HIDDEN, 5);
    let w_actor = values(ACTOR_IN * HIDDEN, 6);
    let w_critic = values(CRITIC_IN * HIDDEN, 7);
    let w_out = values(HIDDEN, 8);
    let d_out = values(BATCH, 9);
    // (name, lhs, rhs, products of this shape per update in π_priori mode: the critic
    // step's target actor, target critics, critics' forward and backward every update;
    // the actor step's actor and Q₁ forward, Q₁'s backward to its action column and the
    // actor's backward every second update, the policy delay)
    let shapes: Vec<(&str, View<'_>, View<'_>, f64)> = vec![
        ("hidden forward   h·W", row_major(&h, BATCH, HIDDEN), row_major(&w, HIDDEN, HIDDEN), 6.0),
        ("hidden dW        hᵀ·dz", t(row_major(&h, BATCH, HIDDEN)), row_major(&dz, BATCH, HIDDEN), 2.5),
        ("hidden dX        dz·Wᵀ", row_major(&dz, BATCH, HIDDEN), t(row_major(&w, HIDDEN, HIDDEN)), 3.0),
        ("actor input      x·W₀", row_major(&x_actor, BATCH, ACTOR_IN), row_major(&w_actor, ACTOR_IN, HIDDEN), 1.5),
        ("critic input     x·W₀", row_major(&x_critic, BATCH, CRITIC_IN), row_major(&w_critic, CRITIC_IN, HIDDEN), 4.5),
        ("actor dW₀        xᵀ·dz", t(row_major(&x_actor, BATCH, ACTOR_IN)), row_major(&dz, BATCH, HIDDEN), 0.5),
        ("critic dW₀       xᵀ·dz", t(row_major(&x_critic, BATCH, CRITIC_IN)), row_major(&dz, BATCH, HIDDEN), 2.0),
        ("output forward   h·w", row_major(&h, BATCH, HIDDEN), row_major(&w_out, HIDDEN, 1), 6.0),
        ("output dW        hᵀ·d", t(row_major(&h, BATCH, HIDDEN)), row_major(&d_out, BATCH, 1), 2.5),
        ("output dX        d·wᵀ", row_major(&d_out, BATCH, 1), t(row_major(&w_out, HIDDEN, 1)), 3.0),
    ];
    let crates: [(&str, Product); 3] = [("gemm", by_gemm), ("faer", by_faer), ("matrixmultiply", by_matrixmultiply)];

    println!("same bits as gemm (max |difference| where not):");
    for (name, a, b, _) in &shapes {
        let mut reference = vec![0f32; a.rows * b.cols];
        by_gemm(&mut reference, *a, *b);
        let verdicts: Vec<String> = crates[1..]
            .iter()
            .map(|(crate_name, product)| {
                let mut out = vec![0f32; a.rows * b.cols];
                product(&mut out, *a, *b);
                let diff = out.iter().zip(&reference).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
                if out == reference {
                    format!("{crate_name} yes")
                } else {
                    format!("{crate_name} no ({diff:.1e})")
                }
            })
            .collect();
        println!("  {name:24} {}", verdicts.join(", "));
    }

    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        let peak = median((0..3).map(|_| unsafe { fma_peak_gflops() }).collect());
        println!("this core's 256-bit FMA peak: {peak:.1} GFLOP/s");
    }

    println!("\nµs per product (GFLOP/s), one thread, median of {ROUNDS} rounds:");
    println!("  {:24} {:>8} {:>22} {:>22} {:>22}", "shape", "per upd.", crates[0].0, crates[1].0, crates[2].0);
    let mut update_us = [0.0f64; 3];
    let mut best_us = 0.0f64;
    let mut flop_per_update = 0.0f64;
    for (name, a, b, per_update) in &shapes {
        let flop = 2.0 * (a.rows * a.cols * b.cols) as f64;
        flop_per_update += flop * per_update;
        let reps = ((1e8 / flop) as usize).max(20);
        let mut dst = vec![0f32; a.rows * b.cols];
        let mut seconds = [Vec::new(), Vec::new(), Vec::new()];
        for _ in 0..ROUNDS {
            for (i, (_, product)) in crates.iter().enumerate() {
                let start = Instant::now();
                for _ in 0..reps {
                    product(&mut dst, *a, *b);
                }
                seconds[i].push(start.elapsed().as_secs_f64() / reps as f64);
            }
        }
        let us: Vec<f64> = seconds.into_iter().map(|s| median(s) * 1e6).collect();
        let cells: Vec<String> = us.iter().map(|u| format!("{u:8.1} ({:5.1})", flop / u / 1e3)).collect();
        println!("  {name:24} {per_update:>8} {:>22} {:>22} {:>22}", cells[0], cells[1], cells[2]);
        for (total, u) in update_us.iter_mut().zip(&us) {
            *total += u * per_update;
        }
        best_us += us.iter().copied().fold(f64::INFINITY, f64::min) * per_update;
    }
    println!(
        "\none update's products: {:.0} MFLOP; GEMM-only ceiling (nothing else in the update):",
        flop_per_update / 1e6
    );
    for ((name, _), us) in crates.iter().zip(update_us) {
        println!("  {name:16} {us:7.0} µs → {:5.1} updates/s", 1e6 / us);
    }
    println!("  {:16} {best_us:7.0} µs → {:5.1} updates/s", "best per shape", 1e6 / best_us);
}
