//! What the second vCPU gives to the products TD3+BC is made of: GFLOP/s of f32 GEMMs of
//! the paper's hidden-layer shape (256 × 256 × 256) through the trainer's own wrapper, on
//! one thread and on two — one product split in two halves, and two independent products.
//! The four set-ups take turns over several rounds (this machine's speed drifts); each
//! figure is the median of its rounds.
//!
//!   cargo bench -p benches --bench gemm_threads

use std::time::Instant;

use trainer::learn::fast::linalg::{matmul, Mat};

const N: usize = 256;
const REPS: usize = 1000;
const ROUNDS: usize = 7;

fn gflops(products: usize, seconds: f64) -> f64 {
    (2 * N * N * N * products) as f64 / seconds / 1e9
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let a: Vec<f32> = (0..N * N).map(|k| ((k * 31 % 97) as f32 - 48.0) / 97.0).collect();
    let b: Vec<f32> = (0..N * N).map(|k| ((k * 17 % 89) as f32 - 44.0) / 89.0).collect();
    let (ma, mb) = (Mat::new(&a, N, N), Mat::new(&b, N, N));
    // one product as two halves by rows (row-major rows are contiguous)
    let halves = |c: &mut [f32]| {
        let (top, bottom) = c.split_at_mut(N / 2 * N);
        rayon::join(
            || matmul(top, Mat::new(&a[..N / 2 * N], N / 2, N), mb, false),
            || matmul(bottom, Mat::new(&a[N / 2 * N..], N / 2, N), mb, false),
        );
    };
    let pool = |t: usize| rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("pool");
    let (one, two) = (pool(1), pool(2));
    let mut c = vec![0.0f32; N * N];
    let mut d = vec![0.0f32; N * N];
    let time = |f: &mut dyn FnMut()| {
        let start = Instant::now();
        for _ in 0..REPS {
            f();
        }
        start.elapsed().as_secs_f64()
    };
    let mut figures = [vec![], vec![], vec![], vec![]];
    for round in 0..=ROUNDS {
        let whole = one.install(|| time(&mut || matmul(&mut c, ma, mb, false)));
        let halves_1 = one.install(|| time(&mut || halves(&mut c)));
        let halves_2 = two.install(|| time(&mut || halves(&mut c)));
        let pair_2 = two.install(|| {
            time(&mut || {
                rayon::join(|| matmul(&mut c, ma, mb, false), || matmul(&mut d, ma, mb, false));
            })
        });
        if round > 0 {
            // round 0 warms caches and clocks
            figures[0].push(gflops(REPS, whole));
            figures[1].push(gflops(REPS, halves_1));
            figures[2].push(gflops(REPS, halves_2));
            figures[3].push(gflops(2 * REPS, pair_2));
        }
    }
    let [whole, halves_1, halves_2, pair_2] = figures.map(median);
    println!("f32 GEMM {N}x{N}x{N}, median of {ROUNDS} rounds of {REPS} products:");
    println!("  1 thread, whole product:          {whole:6.1} GFLOP/s");
    println!("  1 thread, two halves in turn:     {halves_1:6.1} GFLOP/s");
    println!("  2 threads, two halves at once:    {halves_2:6.1} GFLOP/s");
    println!("  2 threads, two whole products:    {pair_2:6.1} GFLOP/s");
    println!(
        "  second vCPU: x{:.2} (split product), x{:.2} (independent products) over one thread, whole product",
        halves_2 / whole,
        pair_2 / whole
    );
}
