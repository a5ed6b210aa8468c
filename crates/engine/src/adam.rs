//! Adam with per-group learning rates and schedules, and a lazy path for sparse grid
//! gradients.
//!
//! Each parameter group (a grid, an MLP, …) owns its own [`Adam`] state and learning-rate
//! [`Schedule`]. For large tables where a step touches few rows, [`Adam::step_rows`]
//! updates only the given rows (the "lazy Adam" variant: moments of untouched rows are not
//! decayed that step, the usual choice for embedding tables and hash grids).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig { beta1: 0.9, beta2: 0.99, eps: 1e-15 }
    }
}

/// A learning-rate schedule as a function of the step, `factor(step)` multiplies the base rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Schedule {
    Constant,
    /// Linear warm-up over `warmup` steps, then cosine decay to `min_factor` at `total`.
    WarmupCosine {
        warmup: usize,
        total: usize,
        min_factor: f32,
    },
    /// Exponential decay reaching `final_factor` at `total` (TensoRF: 0.1).
    Exponential {
        total: usize,
        final_factor: f32,
    },
    /// Multiply by `gamma` every `every` steps.
    Step {
        every: usize,
        gamma: f32,
    },
}

impl Schedule {
    pub fn factor(&self, step: usize) -> f32 {
        match *self {
            Schedule::Constant => 1.0,
            Schedule::WarmupCosine { warmup, total, min_factor } => {
                if step < warmup {
                    (step + 1) as f32 / warmup as f32
                } else {
                    let t = ((step - warmup) as f32 / (total.saturating_sub(warmup)).max(1) as f32).min(1.0);
                    min_factor + (1.0 - min_factor) * 0.5 * (1.0 + (std::f32::consts::PI * t).cos())
                }
            }
            Schedule::Exponential { total, final_factor } => {
                final_factor.powf((step as f32 / total.max(1) as f32).min(1.0))
            }
            Schedule::Step { every, gamma } => gamma.powi((step / every.max(1)) as i32),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Adam {
    pub config: AdamConfig,
    pub lr: f32,
    pub schedule: Schedule,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// Steps taken (for bias correction and the schedule).
    pub step: usize,
    /// Per-row step counts for the lazy path (empty until used).
    pub row_steps: Vec<u32>,
}

impl Adam {
    pub fn new(n: usize, lr: f32, schedule: Schedule, config: AdamConfig) -> Self {
        Adam { config, lr, schedule, m: vec![0.0; n], v: vec![0.0; n], step: 0, row_steps: Vec::new() }
    }

    /// The learning rate of the current step.
    pub fn current_lr(&self) -> f32 {
        self.lr * self.schedule.factor(self.step)
    }

    /// One dense Adam step.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        let lr = self.current_lr();
        self.step += 1;
        let AdamConfig { beta1, beta2, eps } = self.config;
        let t = self.step as i32;
        let c1 = 1.0 - beta1.powi(t);
        let c2 = 1.0 - beta2.powi(t);
        let a = lr * c2.sqrt() / c1;
        for ((p, g), (m, v)) in params.iter_mut().zip(grads).zip(self.m.iter_mut().zip(self.v.iter_mut())) {
            *m = beta1 * *m + (1.0 - beta1) * g;
            *v = beta2 * *v + (1.0 - beta2) * g * g;
            *p -= a * *m / (v.sqrt() + eps * c2.sqrt());
        }
    }

    /// Lazy step on rows of `row_len` values: only rows listed in `rows` are updated, each
    /// with its own step count for the bias correction.
    pub fn step_rows(&mut self, params: &mut [f32], grads: &[f32], rows: &[u32], row_len: usize) {
        let lr = self.current_lr();
        self.step += 1;
        if self.row_steps.len() != params.len() / row_len.max(1) {
            self.row_steps = vec![0; params.len() / row_len.max(1)];
        }
        let AdamConfig { beta1, beta2, eps } = self.config;
        for &r in rows {
            let r = r as usize;
            self.row_steps[r] += 1;
            let t = self.row_steps[r] as i32;
            let c1 = 1.0 - beta1.powi(t);
            let c2 = 1.0 - beta2.powi(t);
            let a = lr * c2.sqrt() / c1;
            for i in r * row_len..(r + 1) * row_len {
                let g = grads[i];
                self.m[i] = beta1 * self.m[i] + (1.0 - beta1) * g;
                self.v[i] = beta2 * self.v[i] + (1.0 - beta2) * g * g;
                params[i] -= a * self.m[i] / (self.v[i].sqrt() + eps * c2.sqrt());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic() {
        let target = [1.0f32, -2.0, 0.5];
        let mut p = vec![0.0f32; 3];
        let mut opt = Adam::new(3, 0.05, Schedule::Constant, AdamConfig::default());
        for _ in 0..2000 {
            let g: Vec<f32> = p.iter().zip(&target).map(|(x, t)| 2.0 * (x - t)).collect();
            opt.step(&mut p, &g);
        }
        for (x, t) in p.iter().zip(&target) {
            assert!((x - t).abs() < 1e-3, "{x} vs {t}");
        }
    }

    #[test]
    fn lazy_rows_match_dense_when_every_row_is_touched() {
        let g = vec![0.3f32, -0.1, 0.7, 0.2];
        let (mut a, mut b) = (vec![1.0f32; 4], vec![1.0f32; 4]);
        let mut da = Adam::new(4, 0.01, Schedule::Constant, AdamConfig::default());
        let mut db = da.clone();
        for _ in 0..5 {
            da.step(&mut a, &g);
            db.step_rows(&mut b, &g, &[0, 1], 2);
        }
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-6);
        }
    }

    #[test]
    fn schedules() {
        let e = Schedule::Exponential { total: 100, final_factor: 0.1 };
        assert!((e.factor(0) - 1.0).abs() < 1e-6 && (e.factor(100) - 0.1).abs() < 1e-6);
        let c = Schedule::WarmupCosine { warmup: 10, total: 110, min_factor: 0.0 };
        assert!((c.factor(9) - 1.0).abs() < 1e-6 && c.factor(110).abs() < 1e-6 && (c.factor(60) - 0.5).abs() < 1e-3);
        assert!((Schedule::Step { every: 10, gamma: 0.5 }.factor(25) - 0.25).abs() < 1e-6);
    }
}
