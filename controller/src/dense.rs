//! One dense layer of the networks as the checkpoints store them, and its forward pass.

/// One dense layer: `weight` is `inputs × outputs`, row-major (burn's `Linear` layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Inputs.
    pub inputs: usize,
    /// Outputs.
    pub outputs: usize,
    /// Weights, `inputs × outputs`.
    pub weight: Vec<f32>,
    /// Biases, `outputs`.
    pub bias: Vec<f32>,
}

/// Outputs summed together in registers: a strip of `STRIP` outputs stays in registers over
/// all inputs, so each weight is loaded once and no output is stored back per input. Each
/// output still adds its inputs in order (bias, then x₀w₀ⱼ, x₁w₁ⱼ, …), so the sums are the
/// same, bit for bit, as one output at a time.
const STRIP: usize = 32;

impl Dense {
    /// `out` = bias + x·weight.
    pub(crate) fn forward(&self, x: &[f32], out: &mut Vec<f32>) {
        debug_assert_eq!(x.len(), self.inputs, "a {}-input layer given {} inputs", self.inputs, x.len());
        out.clear();
        out.resize(self.outputs, 0.0);
        accumulate(x, &self.weight, &self.bias, out);
    }
}

/// `out` = `bias` + `x`·`weight` (`weight` row-major, `x.len()` × `out.len()`). Kept out of
/// line so that its slices keep their no-alias guarantee and the strips vectorise (inlined
/// into the actor's loop the compiler reloaded every input and stored every output per
/// input: 70 % of an evaluation's time in scalar code, measured with perf).
#[inline(never)]
fn accumulate(x: &[f32], weight: &[f32], bias: &[f32], out: &mut [f32]) {
    let n = out.len();
    let strips = n / STRIP * STRIP;
    for j in (0..strips).step_by(STRIP) {
        let mut acc: [f32; STRIP] = bias[j..j + STRIP].try_into().expect("a strip of biases");
        for (i, &xi) in x.iter().enumerate() {
            let w: &[f32; STRIP] = weight[i * n + j..i * n + j + STRIP].try_into().expect("a strip of weights");
            for (a, &wk) in acc.iter_mut().zip(w) {
                *a += xi * wk;
            }
        }
        out[j..j + STRIP].copy_from_slice(&acc);
    }
    for j in strips..n {
        let mut a = bias[j];
        for (i, &xi) in x.iter().enumerate() {
            a += xi * weight[i * n + j];
        }
        out[j] = a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sums one output at a time, in the order the strips keep.
    fn by_hand(d: &Dense, x: &[f32]) -> Vec<f32> {
        (0..d.outputs)
            .map(|j| {
                let mut a = d.bias[j];
                for (i, xi) in x.iter().enumerate() {
                    a += xi * d.weight[i * d.outputs + j];
                }
                a
            })
            .collect()
    }

    #[test]
    fn strips_give_the_sums_of_one_output_at_a_time_bit_for_bit() {
        // shapes with whole strips, a remainder, and fewer outputs than a strip
        for (inputs, outputs) in [(22, 256), (23, 70), (5, 1), (256, 33)] {
            let weight: Vec<f32> = (0..inputs * outputs).map(|k| ((k * 7919 % 1000) as f32 - 500.0) * 1e-3).collect();
            let bias: Vec<f32> = (0..outputs).map(|j| (j as f32 - 10.0) * 0.013).collect();
            let d = Dense { inputs, outputs, weight, bias };
            let x: Vec<f32> = (0..inputs).map(|i| ((i * 31 % 17) as f32 - 8.0) * 0.37).collect();
            let mut out = vec![99.0; 3];
            d.forward(&x, &mut out);
            let want = by_hand(&d, &x);
            assert_eq!(out.len(), outputs);
            assert!(out.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{inputs}×{outputs}");
        }
    }
}
