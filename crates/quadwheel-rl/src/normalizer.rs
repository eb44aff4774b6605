//! Empirical (running) observation normalisation, as rsl_rl's `EmpiricalNormalization`:
//! `y = (x - mean) / (std + eps)` with `eps = 1e-2`, statistics updated from every training batch.

use serde::{Deserialize, Serialize};

/// Running mean / variance over batches (Chan's parallel update, f64 accumulators).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EmpiricalNormalizer {
    /// Running mean per feature.
    pub mean: Vec<f64>,
    /// Running (population) variance per feature.
    pub var: Vec<f64>,
    /// Samples seen.
    pub count: u64,
    /// Added to the std.
    pub eps: f64,
    #[serde(skip)]
    scratch: (Vec<f64>, Vec<f64>),
}

impl EmpiricalNormalizer {
    /// Normaliser with the given statistics.
    pub fn from_stats(mean: Vec<f64>, var: Vec<f64>, count: u64, eps: f64) -> Self {
        Self {
            mean,
            var,
            count,
            eps,
            scratch: (Vec::new(), Vec::new()),
        }
    }

    /// Identity-initialised normaliser for `dim` features.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0,
            eps: 1e-2,
            scratch: (Vec::new(), Vec::new()),
        }
    }

    /// Update with a batch `[rows x dim]`.
    pub fn update(&mut self, x: &[f32]) {
        let d = self.mean.len();
        if d == 0 {
            return;
        }
        let rows = x.len() / d;
        if rows == 0 {
            return;
        }
        let (mut bm, mut bv) = std::mem::take(&mut self.scratch);
        bm.clear();
        bm.resize(d, 0.0);
        bv.clear();
        bv.resize(d, 0.0);
        for r in x.chunks_exact(d) {
            for (m, &v) in bm.iter_mut().zip(r) {
                *m += v as f64;
            }
        }
        bm.iter_mut().for_each(|m| *m /= rows as f64);
        for r in x.chunks_exact(d) {
            for ((s, &v), &m) in bv.iter_mut().zip(r).zip(&bm) {
                let dv = v as f64 - m;
                *s += dv * dv;
            }
        }
        bv.iter_mut().for_each(|s| *s /= rows as f64);
        let (n0, n1) = (self.count as f64, rows as f64);
        let n = n0 + n1;
        for i in 0..d {
            let delta = bm[i] - self.mean[i];
            let m2 = if self.count == 0 {
                bv[i] * n1
            } else {
                self.var[i] * n0 + bv[i] * n1 + delta * delta * n0 * n1 / n
            };
            self.mean[i] += delta * n1 / n;
            self.var[i] = m2 / n;
        }
        self.count += rows as u64;
        self.scratch = (bm, bv);
    }

    /// `(mean, 1 / (std + eps))` as f32 for fast application.
    pub fn scale_offset(&self) -> (Vec<f32>, Vec<f32>) {
        let mean = self.mean.iter().map(|&m| m as f32).collect();
        let inv = self
            .var
            .iter()
            .map(|&v| (1.0 / (v.sqrt() + self.eps)) as f32)
            .collect();
        (mean, inv)
    }

    /// Normalise `x` `[rows x dim]` in place.
    pub fn apply(&self, x: &mut [f32]) {
        let d = self.mean.len();
        if d == 0 {
            return;
        }
        for r in x.chunks_exact_mut(d) {
            for ((v, &m), &s) in r.iter_mut().zip(&self.mean).zip(&self.var) {
                *v = ((*v as f64 - m) / (s.sqrt() + self.eps)) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_batch_stats() {
        let data: Vec<f32> = (0..200).map(|i| ((i * 37) % 101) as f32 * 0.1).collect();
        let mut n = EmpiricalNormalizer::new(2);
        n.update(&data[..60]);
        n.update(&data[60..]);
        for f in 0..2 {
            let col: Vec<f64> = data.iter().skip(f).step_by(2).map(|&v| v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[f] - m).abs() < 1e-9 && (n.var[f] - v).abs() < 1e-9);
        }
        assert_eq!(n.count, 100);
    }
}
