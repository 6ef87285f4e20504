//! Running mean and variance of the observations (parallel Welford merge), saved with the
//! policy so that an evaluation sees the inputs the way training did.

use serde::{Deserialize, Serialize};

/// Per-component running statistics and the normalization `(x - mean) / sqrt(var + eps)`,
/// clipped to `+- clip`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running (population) variance.
    pub var: Vec<f64>,
    /// Samples seen (starts at a tiny pseudo-count, as in Stable-Baselines3).
    pub count: f64,
    /// Clip of the normalized value.
    pub clip: f64,
}

impl RunningNorm {
    /// Why these statistics cannot be used for observations of `len` values, if they cannot:
    /// other lengths, values that are not finite, a negative variance, a count or clip that is
    /// not positive (a file read back that was changed).
    pub fn problem(&self, len: usize) -> Option<String> {
        if self.mean.len() != len || self.var.len() != len {
            return Some(format!(
                "the observation statistics have {} means and {} variances for observations of {len} values",
                self.mean.len(),
                self.var.len()
            ));
        }
        let finite = self.mean.iter().chain(&self.var).all(|v| v.is_finite()) && self.var.iter().all(|&v| v >= 0.0);
        if !(finite && self.count.is_finite() && self.count > 0.0 && self.clip.is_finite() && self.clip > 0.0) {
            return Some(
                "the observation statistics (norm) are not finite, or a variance, count or clip is not positive".into(),
            );
        }
        None
    }

    /// Unit statistics for `dim` components.
    pub fn new(dim: usize, clip: f64) -> Self {
        Self { mean: vec![0.0; dim], var: vec![1.0; dim], count: 1e-4, clip }
    }

    /// Components.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch `[n x dim]` into the statistics.
    pub fn update(&mut self, batch: &[f32]) {
        let d = self.dim();
        if d == 0 || batch.is_empty() {
            return;
        }
        let n = (batch.len() / d) as f64;
        for j in 0..d {
            let col = batch.iter().skip(j).step_by(d).map(|&v| f64::from(v));
            let mean_b = col.clone().sum::<f64>() / n;
            let var_b = col.map(|v| (v - mean_b).powi(2)).sum::<f64>() / n;
            let delta = mean_b - self.mean[j];
            let total = self.count + n;
            self.mean[j] += delta * n / total;
            let m2 = self.var[j] * self.count + var_b * n + delta * delta * self.count * n / total;
            self.var[j] = m2 / total;
        }
        self.count += n;
    }

    /// Normalizes a batch `[n x dim]` in place.
    pub fn apply(&self, batch: &mut [f32]) {
        let d = self.dim();
        if d == 0 {
            return;
        }
        for (k, v) in batch.iter_mut().enumerate() {
            let j = k % d;
            let z = (f64::from(*v) - self.mean[j]) / (self.var[j] + 1e-8).sqrt();
            *v = z.clamp(-self.clip, self.clip) as f32;
        }
    }
}
