//! How strongly λ acts on a trained policy's critic (`trainer critic-scale`): over a
//! dataset's states, the critic Q₁ at the policy's own action — what the actor loss
//! −λ·Q₁(s, π(s))/mean|Q₁| + (π(s) − anchor)² reads — and its slope in the action.
//!
//! The actor's step from the Q term is λ·∂Q₁/∂a / mean|Q₁| per row; from the anchor term
//! 2·(π(s) − anchor). They balance at π − anchor = λ·push/2 (normalised action units) where
//! the critic's slope is average, with `push` = mean|∂Q₁/∂a| / mean|Q₁|: λ·push measures how
//! far λ pulls the policy off its anchor. A critic whose value carries a large offset (the
//! Magni value π_priori's critics learnt) has a large mean|Q₁| for the same slope, so a
//! small push: the same λ moves the policy less. The offset-free normalisers beside it say
//! what λ would mean without the offset: mean|Q₁ − mean Q₁| (centred) and mean|∂Q₁/∂a|
//! (the slope itself), each as the factor by which it would multiply SPEC's λ.

use std::path::Path;

use anyhow::{bail, Context};
use sim_server::controller::N_FEATURES;

use crate::data::PatientData;
use crate::learn::checkpoint_io::load_networks;
use crate::learn::fast::mlp::{Activations, Mlp};
use crate::learn::inputs::ModelInputs;

/// Half-width of the central difference for ∂Q₁/∂a, in normalised action units (the
/// actions span −1…1).
pub const SLOPE_STEP: f32 = 1e-3;

/// One checkpoint's critic over a dataset's states, at the policy's own actions.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CriticScale {
    /// The checkpoint's folder.
    pub checkpoint: String,
    /// Its λ (the tuning's; π_priori's α).
    pub lambda: f64,
    /// States read.
    pub rows: usize,
    /// mean Q₁(s, π(s)).
    pub mean_q: f64,
    /// mean|Q₁(s, π(s))|: SPEC's normaliser.
    pub mean_abs_q: f64,
    /// mean|Q₁ − mean Q₁|: the normaliser without the value's offset.
    pub mean_abs_centred_q: f64,
    /// mean|∂Q₁/∂a| at π(s).
    pub mean_abs_slope: f64,
    /// mean|∂Q₁/∂a| / mean|Q₁|: twice the distance (normalised action units) one unit of λ
    /// moves π from its anchor where the slope is average (see the module's text).
    pub push: f64,
}

impl CriticScale {
    /// The factor by which a centred normaliser would multiply λ's effect.
    pub fn centred_factor(&self) -> f64 {
        self.mean_abs_q / self.mean_abs_centred_q
    }
}

/// [`CriticScale`] of the checkpoint in `dir` (with its critics: π_priori's or a tuned
/// policy's) over every state of `d`, normalised with the checkpoint's own statistics.
pub fn critic_scale(dir: &Path, d: &PatientData) -> anyhow::Result<CriticScale> {
    let (checkpoint, nets) = load_networks(dir)?;
    checkpoint.check_matches(dir, "the critic's dataset", &d.transitions.patient, d.action.max_u_per_min)?;
    let meta = &checkpoint.meta;
    let inputs = ModelInputs::of(&d.transitions, &meta.normalization, meta.action);
    let n = inputs.actions.len();
    if n == 0 {
        bail!("the dataset holds no transitions for {}", d.transitions.patient);
    }
    let (actor, q1) = (Mlp { layers: nets.actor }, Mlp { layers: nets.q1 });
    Ok(scale_of(&actor, &q1, &inputs.states, dir.display().to_string(), meta.lambda))
}

/// [`CriticScale`] of the actor `actor` and critic `q1` over normalised `states` (row-major).
fn scale_of(actor: &Mlp, q1: &Mlp, states: &[f32], checkpoint: String, lambda: f64) -> CriticScale {
    let n = states.len() / N_FEATURES;
    let mut acts = Activations::default();
    actor.forward(states, n, &mut acts);
    let pi = acts.tanh_output();
    let q_at = |shift: f32| -> Vec<f64> {
        let mut x = Vec::with_capacity(n * (N_FEATURES + 1));
        for (s, a) in states.chunks_exact(N_FEATURES).zip(&pi) {
            x.extend_from_slice(s);
            x.push(a + shift);
        }
        let mut acts = Activations::default();
        q1.forward(&x, n, &mut acts);
        acts.output().iter().map(|&q| f64::from(q)).collect()
    };
    let (q, up, down) = (q_at(0.0), q_at(SLOPE_STEP), q_at(-SLOPE_STEP));
    let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / n as f64;
    let mean_q = mean(&mut q.iter().copied());
    let mean_abs_q = mean(&mut q.iter().map(|v| v.abs()));
    let mean_abs_centred_q = mean(&mut q.iter().map(|v| (v - mean_q).abs()));
    let h = 2.0 * f64::from(SLOPE_STEP);
    let mean_abs_slope = mean(&mut up.iter().zip(&down).map(|(u, d)| ((u - d) / h).abs()));
    CriticScale {
        checkpoint,
        lambda,
        rows: n,
        mean_q,
        mean_abs_q,
        mean_abs_centred_q,
        mean_abs_slope,
        push: mean_abs_slope / mean_abs_q.max(1e-12),
    }
}

/// [`critic_scale`] of each checkpoint, as a Markdown table.
pub fn markdown(scales: &[CriticScale]) -> String {
    let mut md = String::from(
        "| checkpoint | λ | mean Q₁ | mean \\|Q₁\\| (SPEC's normaliser) | mean \\|Q₁ − mean Q₁\\| | mean \\|∂Q₁/∂a\\| | push = slope / mean \\|Q₁\\| | λ·push | centred: × λ |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for s in scales {
        md.push_str(&format!(
            "| {} | {} | {:.4} | {:.4} | {:.4} | {:.5} | {:.5} | {:.4} | {:.2} |\n",
            s.checkpoint,
            s.lambda,
            s.mean_q,
            s.mean_abs_q,
            s.mean_abs_centred_q,
            s.mean_abs_slope,
            s.push,
            s.lambda * s.push,
            s.centred_factor()
        ));
    }
    md
}

/// [`critic_scale`] of several checkpoints on one dataset.
pub fn critic_scales(dirs: &[impl AsRef<Path>], d: &PatientData) -> anyhow::Result<Vec<CriticScale>> {
    dirs.iter()
        .map(|dir| {
            critic_scale(dir.as_ref(), d).with_context(|| format!("reading the critic of {}", dir.as_ref().display()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use controller::checkpoint::Dense;

    /// One linear layer: `weights[k]` on input k, then `bias`.
    fn linear(inputs: usize, weights: &[(usize, f32)], bias: f32) -> Mlp {
        let mut weight = vec![0.0; inputs];
        for &(k, w) in weights {
            weight[k] = w;
        }
        Mlp { layers: vec![Dense { inputs, outputs: 1, weight, bias: vec![bias] }] }
    }

    #[test]
    fn a_value_offset_shrinks_the_push_and_leaves_the_offset_free_normalisers() {
        // π(s) = tanh(s₀); Q₁(s, a) = 0.3·a + c, so ∂Q₁/∂a = 0.3 everywhere
        let actor = linear(N_FEATURES, &[(0, 1.0)], 0.0);
        let states: Vec<f32> = (0..100)
            .flat_map(|i| {
                let mut s = [0.0f32; N_FEATURES];
                s[0] = (i as f32 - 49.5) / 25.0;
                s
            })
            .collect();
        let at = |c: f32| scale_of(&actor, &linear(N_FEATURES + 1, &[(N_FEATURES, 0.3)], c), &states, "t".into(), 1.0);
        let (near, far) = (at(0.0), at(-4.0));
        for s in [&near, &far] {
            assert!((s.mean_abs_slope - 0.3).abs() < 1e-3, "{s:?}");
        }
        assert!((far.mean_q + 4.0).abs() < 1e-4 && near.mean_q.abs() < 1e-4, "{near:?} {far:?}");
        assert!((near.mean_abs_centred_q - far.mean_abs_centred_q).abs() < 1e-4, "centred: no offset");
        // without an offset the centred normaliser is SPEC's; −4 makes mean|Q₁| ≈ 4
        assert!((near.centred_factor() - 1.0).abs() < 1e-3, "{near:?}");
        assert!((far.mean_abs_q - 4.0).abs() < 1e-3, "{far:?}");
        assert!((far.push - 0.3 / far.mean_abs_q).abs() < 1e-6);
        assert!(far.push < near.push / 10.0, "the offset weakens λ: {} vs {}", far.push, near.push);
        assert!(far.centred_factor() > 10.0, "{far:?}");
    }
}
