//! A ReLU MLP with its forward pass kept for the backward pass, the backward pass itself
//! (parameter gradients and, where asked, the gradient of one input column), Adam as burn
//! implements it, and the soft target update — on preallocated buffers, with every
//! product through [`super::linalg`].

use controller::checkpoint::Dense;

use super::linalg::{matmul, simd, Mat};

/// Dense layers (`inputs × outputs` row-major weights, as burn and the checkpoints store
/// them) with ReLU between them; the output layer is linear.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Dense>,
}

/// The outputs of each layer of one forward pass (ReLU applied, but for the last layer).
#[derive(Debug, Default, Clone)]
pub struct Activations {
    /// `h[l]`: rows × layer l's outputs.
    pub h: Vec<Vec<f32>>,
}

impl Activations {
    /// The network's output (the last layer's, linear).
    pub fn output(&self) -> &[f32] {
        self.h.last().map_or(&[], Vec::as_slice)
    }

    /// tanh of the output: the actor's normalised actions.
    pub fn tanh_output(&self) -> Vec<f32> {
        self.output().iter().map(|z| z.tanh()).collect()
    }
}

/// Scratch for the backward pass: two buffers the layer gradients alternate between.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Mlp {
    /// Inputs of the first layer.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    /// Zeros of every parameter's shape (a gradient or a moment).
    pub fn zeros_like(&self) -> Vec<Dense> {
        self.layers
            .iter()
            .map(|l| Dense {
                inputs: l.inputs,
                outputs: l.outputs,
                weight: vec![0.0; l.weight.len()],
                bias: vec![0.0; l.bias.len()],
            })
            .collect()
    }

    /// The forward pass of `n` rows of `x` (row-major `n × inputs`) into `acts`.
    pub fn forward(&self, x: &[f32], n: usize, acts: &mut Activations) {
        assert_eq!(x.len(), n * self.inputs(), "{n} rows of {} inputs", self.inputs());
        acts.h.resize_with(self.layers.len(), Vec::new);
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (done, rest) = acts.h.split_at_mut(l);
            let input = if l == 0 { x } else { done[l - 1].as_slice() };
            let out = &mut rest[0];
            out.resize(n * layer.outputs, 0.0);
            matmul(out, Mat::new(input, n, layer.inputs), Mat::new(&layer.weight, layer.inputs, layer.outputs), false);
            let hidden = l < last;
            simd(|| {
                for row in out.chunks_exact_mut(layer.outputs) {
                    for (v, b) in row.iter_mut().zip(&layer.bias) {
                        let z = *v + b;
                        *v = if hidden && z < 0.0 { 0.0 } else { z };
                    }
                }
            });
        }
    }

    /// The backward pass of the forward pass `acts` of input `x` (`n` rows), from the
    /// gradient `d_out` of the loss with respect to the network's (linear) output.
    /// Writes the parameter gradients into `grads` when given, and returns into
    /// `d_input_col` (when given) the gradient with respect to input column `col`.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        x: &[f32],
        n: usize,
        acts: &Activations,
        d_out: &[f32],
        mut grads: Option<&mut [Dense]>,
        input_col: Option<(usize, &mut [f32])>,
        scratch: &mut Scratch,
    ) {
        let last = self.layers.len() - 1;
        assert_eq!(d_out.len(), n * self.layers[last].outputs, "one output gradient per row and output");
        scratch.a.clear();
        scratch.a.extend_from_slice(d_out);
        for l in (0..self.layers.len()).rev() {
            let layer = &self.layers[l];
            let input = if l == 0 { x } else { acts.h[l - 1].as_slice() };
            let dz = Mat::new(&scratch.a, n, layer.outputs);
            if let Some(g) = grads.as_deref_mut() {
                // dW = inputᵀ · dz, db = Σ_rows dz
                let g = &mut g[l];
                matmul(&mut g.weight, Mat::new(input, n, layer.inputs).t(), dz, false);
                let dz = &scratch.a;
                simd(|| {
                    g.bias.fill(0.0);
                    for row in dz.chunks_exact(layer.outputs) {
                        for (gb, d) in g.bias.iter_mut().zip(row) {
                            *gb += d;
                        }
                    }
                });
            }
            if l > 0 {
                // d input = dz · Wᵀ, through the ReLU of the layer below
                scratch.b.resize(n * layer.inputs, 0.0);
                matmul(&mut scratch.b, dz, Mat::new(&layer.weight, layer.inputs, layer.outputs).t(), false);
                let (db, h) = (&mut scratch.b, &acts.h[l - 1]);
                simd(|| {
                    for (d, h) in db.iter_mut().zip(h) {
                        // branch-free, so that it vectorises
                        *d = if *h > 0.0 { *d } else { 0.0 };
                    }
                });
                std::mem::swap(&mut scratch.a, &mut scratch.b);
            }
        }
        if let Some((col, out)) = input_col {
            // d x[:, col] = dz₀ · W₀[col, :]ᵀ
            let layer = &self.layers[0];
            assert_eq!(out.len(), n, "one input gradient per row");
            let w = &layer.weight[col * layer.outputs..(col + 1) * layer.outputs];
            for (o, row) in out.iter_mut().zip(scratch.a.chunks_exact(layer.outputs)) {
                *o = row.iter().zip(w).map(|(d, w)| d * w).sum();
            }
        }
    }

    /// Moves every parameter a fraction `tau` of the way towards `online`'s:
    /// θ′ ← θ′·(1 − τ) + θ·τ.
    pub fn soft_update(&mut self, online: &Mlp, tau: f32) {
        simd(|| {
            for (t, o) in self.layers.iter_mut().zip(&online.layers) {
                for (t, o) in [(&mut t.weight, &o.weight), (&mut t.bias, &o.bias)] {
                    for (t, o) in t.iter_mut().zip(o) {
                        *t = *t * (1.0 - tau) + o * tau;
                    }
                }
            }
        });
    }
}

/// Adam with burn 0.22's arithmetic (`burn_optim::AdaptiveMomentum`), ε = 1e-8: per
/// parameter m ← β₁m + (1 − β₁)g, v ← β₂v + (1 − β₂)g², and
/// θ ← θ − lr · m·√(1 − β₂ᵗ)/(1 − β₁ᵗ) / (√v + ε·√(1 − β₂ᵗ)).
#[derive(Debug, Clone)]
pub struct Adam {
    m: Vec<Dense>,
    v: Vec<Dense>,
    time: i32,
}

const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;
const EPSILON: f32 = 1e-8;

impl Adam {
    /// Zero moments for `net`'s parameters.
    pub fn new(net: &Mlp) -> Self {
        Self { m: net.zeros_like(), v: net.zeros_like(), time: 0 }
    }

    /// The first and second moments and the step count: what a resumed training needs
    /// besides the weights.
    pub fn parts_mut(&mut self) -> (&mut [Dense], &mut [Dense], &mut i32) {
        (&mut self.m, &mut self.v, &mut self.time)
    }

    /// The moments and the step count, read-only.
    pub fn parts(&self) -> (&[Dense], &[Dense], i32) {
        (&self.m, &self.v, self.time)
    }

    /// One step of `net` along `grads` with learning rate `lr`.
    pub fn step(&mut self, net: &mut Mlp, grads: &[Dense], lr: f32) {
        self.time += 1;
        let bias_correction2_sqrt = (1.0 - BETA_2.powi(self.time)).sqrt();
        let factor = bias_correction2_sqrt / (1.0 - BETA_1.powi(self.time));
        let eps = EPSILON * bias_correction2_sqrt;
        for (((layer, g), m), v) in net.layers.iter_mut().zip(grads).zip(&mut self.m).zip(&mut self.v) {
            let parts = [
                (&mut layer.weight, &g.weight, &mut m.weight, &mut v.weight),
                (&mut layer.bias, &g.bias, &mut m.bias, &mut v.bias),
            ];
            for (p, g, m, v) in parts {
                simd(|| adam_slice(p, g, m, v, factor, eps, lr));
            }
        }
    }
}

/// Adam's update of one parameter tensor (see [`Adam`]); inlined into [`simd`]'s dispatch.
#[inline(always)]
fn adam_slice(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], factor: f32, eps: f32, lr: f32) {
    for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = *m * BETA_1 + g * (1.0 - BETA_1);
        *v = *v * BETA_2 + g * g * (1.0 - BETA_2);
        *p -= (*m * factor) / (v.sqrt() + eps) * lr;
    }
}
