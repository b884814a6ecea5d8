//! Stratified batches for the reward model (SPEC §4): labels are cut into 10 equal-width
//! bins over their range and every batch draws equally from each non-empty bin (with
//! replacement within a bin), so rare label values are seen as often as common ones.

use rand::Rng;

/// Row indices grouped by label bin.
#[derive(Debug, Clone)]
pub struct StratifiedSampler {
    bins: Vec<Vec<usize>>,
}

impl StratifiedSampler {
    /// Bins `labels` into `n_bins` equal-width bins over [min, max].
    pub fn new(labels: &[f32], n_bins: usize) -> Self {
        assert!(n_bins >= 1 && !labels.is_empty());
        let (lo, hi) = labels.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let width = (hi - lo) / n_bins as f32;
        let mut bins = vec![Vec::new(); n_bins];
        for (i, &v) in labels.iter().enumerate() {
            let b = if width > 0.0 { (((v - lo) / width) as usize).min(n_bins - 1) } else { 0 };
            bins[b].push(i);
        }
        bins.retain(|b| !b.is_empty());
        Self { bins }
    }

    /// Non-empty bins.
    pub fn bins(&self) -> &[Vec<usize>] {
        &self.bins
    }

    /// A batch of `batch_size` rows: ⌊batch_size / bins⌋ from each bin, and one more from
    /// each of the first `batch_size mod bins` bins (the remainder goes to the first bins).
    pub fn batch<R: Rng>(&self, batch_size: usize, rng: &mut R) -> Vec<usize> {
        let k = self.bins.len();
        let mut out = Vec::with_capacity(batch_size);
        for (j, bin) in self.bins.iter().enumerate() {
            let take = batch_size / k + usize::from(j < batch_size % k);
            out.extend((0..take).map(|_| bin[rng.random_range(0..bin.len())]));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn batches_draw_equally_from_each_non_empty_bin() {
        // 1,000 labels near −1, 10 near +1, 5 in the middle: three non-empty bins.
        let mut labels = vec![-1.0f32; 1000];
        labels.extend([1.0f32; 10]);
        labels.extend([0.05f32; 5]);
        let s = StratifiedSampler::new(&labels, 10);
        assert_eq!(s.bins().len(), 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let batch = s.batch(129, &mut rng);
        assert_eq!(batch.len(), 129);
        let count = |pred: &dyn Fn(f32) -> bool| batch.iter().filter(|&&i| pred(labels[i])).count();
        assert_eq!(count(&|v| v == -1.0), 43);
        assert_eq!(count(&|v| v == 1.0), 43);
        assert_eq!(count(&|v| v == 0.05), 43);
        // constant labels: one bin
        assert_eq!(StratifiedSampler::new(&[0.3; 7], 10).bins().len(), 1);
    }
}
