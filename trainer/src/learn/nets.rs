//! The networks (burn 0.22, `flex` CPU backend): a ReLU MLP for the actor (tanh on its
//! output), the twin critics and the reward model; soft target updates; and the conversion
//! to and from the plain weights (`Dense`) that checkpoints hold and the controller runs.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use controller::checkpoint::{ActorNet, Dense};

/// The CPU device training runs on, and its autodiff twin.
pub fn devices() -> (Device, Device) {
    let dev = Device::flex();
    let ad = dev.clone().autodiff();
    (dev, ad)
}

/// Initialises networks with `init` on the autodiff device after seeding burn's generator
/// with `seed`, holding a process-wide lock for both. burn-flex keeps its generator in a
/// process-wide static, so two initialisations on two threads (two tests of one binary, or
/// two trainings in one process) would otherwise interleave their draws and give other
/// weights than a run alone.
pub fn seeded_init<T>(seed: u64, init: impl FnOnce(&Device) -> T) -> T {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let (dev, ad) = devices();
    dev.seed(seed);
    ad.seed(seed);
    init(&ad)
}

/// A `rows × cols` tensor from row-major values.
pub fn matrix(values: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, [rows, cols]), device)
}

/// A tensor's values, row-major.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Dense layers with ReLU between them; the output layer is linear.
#[derive(Module, Debug, Default)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// `sizes[0]` inputs, hidden layers `sizes[1..n-1]`, `sizes[n-1]` outputs; burn's default
    /// (PyTorch-like Kaiming-uniform) initialisation from the device's seeded generator.
    pub fn new(sizes: &[usize], device: &Device) -> Self {
        Self { layers: sizes.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect() }
    }

    /// The output for a batch `[n, inputs]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        self.layers.iter().enumerate().fold(x, |h, (i, l)| {
            let y = l.forward(h);
            if i < last {
                relu(y)
            } else {
                y
            }
        })
    }

    /// Moves `self` a fraction `tau` of the way towards `online` (same shapes), keeping
    /// `self`'s parameter ids; `online` may live on the autodiff device.
    pub fn soft_update(self, online: &Mlp, tau: f32) -> Self {
        let blend = |target: Param<Tensor<2>>, source: &Param<Tensor<2>>| {
            let s = source.val().inner();
            target.map(|t| t * (1.0 - tau) + s * tau)
        };
        let blend1 = |target: Param<Tensor<1>>, source: &Param<Tensor<1>>| {
            let s = source.val().inner();
            target.map(|t| t * (1.0 - tau) + s * tau)
        };
        let layers = self
            .layers
            .into_iter()
            .zip(&online.layers)
            .map(|(t, o)| Linear {
                weight: blend(t.weight, &o.weight),
                bias: match (t.bias, &o.bias) {
                    (Some(tb), Some(ob)) => Some(blend1(tb, ob)),
                    (b, _) => b,
                },
            })
            .collect();
        Self { layers }
    }

    /// The layers as plain weights (`inputs × outputs`, row-major, as burn stores them).
    pub fn to_dense(&self) -> Vec<Dense> {
        self.layers
            .iter()
            .map(|l| {
                let [inputs, outputs] = l.weight.val().dims();
                Dense {
                    inputs,
                    outputs,
                    weight: values(l.weight.val().inner()),
                    bias: l.bias.as_ref().map_or_else(|| vec![0.0; outputs], |b| values(b.val().inner())),
                }
            })
            .collect()
    }

    /// An MLP holding exactly these weights (tests and hand-built cases).
    pub fn from_dense(layers: &[Dense], device: &Device) -> Self {
        Self {
            layers: layers
                .iter()
                .map(|d| Linear {
                    weight: Param::from_tensor(matrix(d.weight.clone(), d.inputs, d.outputs, device)),
                    bias: Some(Param::from_tensor(Tensor::from_data(
                        TensorData::new(d.bias.clone(), [d.outputs]),
                        device,
                    ))),
                })
                .collect(),
        }
    }
}

/// The actor: an MLP with tanh on its single output (normalised action −1…1).
#[derive(Module, Debug, Default)]
pub struct Actor {
    /// The network.
    pub net: Mlp,
}

impl Actor {
    /// Normalised actions `[n, 1]` for normalised states `[n, features]`.
    pub fn forward(&self, s: Tensor<2>) -> Tensor<2> {
        self.net.forward(s).tanh()
    }

    /// Soft update towards `online` (see [`Mlp::soft_update`]).
    pub fn soft_update(self, online: &Actor, tau: f32) -> Self {
        Self { net: self.net.soft_update(&online.net, tau) }
    }

    /// The controller's plain-Rust copy.
    pub fn export(&self) -> ActorNet {
        ActorNet { layers: self.net.to_dense() }
    }
}

/// Twin critics Q₁, Q₂ on (state, action).
#[derive(Module, Debug, Default)]
pub struct TwinCritic {
    /// Q₁.
    pub q1: Mlp,
    /// Q₂.
    pub q2: Mlp,
}

impl TwinCritic {
    /// (Q₁, Q₂), each `[n, 1]`.
    pub fn forward(&self, s: Tensor<2>, a: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let x = Tensor::cat(vec![s, a], 1);
        (self.q1.forward(x.clone()), self.q2.forward(x))
    }

    /// Q₁ only (the actor's objective).
    pub fn q1(&self, s: Tensor<2>, a: Tensor<2>) -> Tensor<2> {
        self.q1.forward(Tensor::cat(vec![s, a], 1))
    }

    /// Soft update of both critics.
    pub fn soft_update(self, online: &TwinCritic, tau: f32) -> Self {
        Self { q1: self.q1.soft_update(&online.q1, tau), q2: self.q2.soft_update(&online.q2, tau) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_server::controller::N_FEATURES;

    #[test]
    fn burn_forward_matches_the_controller_forward() {
        let (dev, _) = devices();
        dev.seed(7);
        let actor = Actor { net: Mlp::new(&[N_FEATURES, 256, 256, 1], &dev) };
        let plain = actor.export();
        let xs: Vec<f32> = (0..4 * N_FEATURES).map(|k| ((k * 37 % 17) as f32 - 8.0) / 5.0).collect();
        let burn_out = values(actor.forward(matrix(xs.clone(), 4, N_FEATURES, &dev)));
        for (row, b) in xs.chunks(N_FEATURES).zip(burn_out) {
            assert!((plain.forward(row) - b).abs() < 1e-5, "{} vs {b}", plain.forward(row));
        }
        let back = Mlp::from_dense(&plain.layers, &dev);
        assert_eq!(back.to_dense(), plain.layers);
    }

    #[test]
    fn soft_update_moves_tau_of_the_way() {
        let (dev, _) = devices();
        dev.seed(1);
        let a = Mlp::new(&[2, 3, 1], &dev);
        let b = Mlp::new(&[2, 3, 1], &dev);
        let (wa, wb) = (a.to_dense(), b.to_dense());
        let c = a.soft_update(&b, 0.25).to_dense();
        for ((la, lb), lc) in wa.iter().zip(&wb).zip(&c) {
            for ((x, y), z) in la.weight.iter().zip(&lb.weight).zip(&lc.weight) {
                assert!((z - (0.75 * x + 0.25 * y)).abs() < 1e-6);
            }
        }
    }
}
