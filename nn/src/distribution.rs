//! The action distribution: STOP with probability `p = sigmoid(stop_logit)`, otherwise a waypoint
//! `u ~ N(mean, diag(exp(log_std))^2)` in normalised units. A sample is `(u, stop)`; when `stop`
//! is set, `u` is ignored.
//!
//! log pi(u, stop) = stop * log p + (1 - stop) * (log(1 - p) + log N(u; mean, std))
//! H(pi)           = H_bernoulli(p) + (1 - p) * H_gaussian
//! KL(pi || ref)   = KL_bernoulli(p || p_ref) + (1 - p) * KL_gaussian
//! (the last two are exact for this mixture: the STOP outcome carries no waypoint).

use candle_core::{D, Result, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::action::ACTION_DIM;
use crate::backbone::softplus;

const LOG_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

#[derive(Debug, Clone)]
pub struct ActionDist {
    /// `[B, ACTION_DIM]`.
    pub mean: Tensor,
    /// `[B, ACTION_DIM]` (broadcast from a state-independent parameter).
    pub log_std: Tensor,
    /// `[B]`.
    pub stop_logit: Tensor,
}

/// One drawn action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionSample {
    pub u: [f32; ACTION_DIM],
    pub stop: bool,
}

impl ActionDist {
    fn log_p_stop(&self) -> Result<Tensor> {
        softplus(&self.stop_logit.neg()?)?.neg()
    }

    fn log_p_go(&self) -> Result<Tensor> {
        softplus(&self.stop_logit)?.neg()
    }

    /// `[B]` log-density of the Gaussian part at `u [B, ACTION_DIM]`.
    pub fn gaussian_log_prob(&self, u: &Tensor) -> Result<Tensor> {
        let z = (u - &self.mean)?.div(&self.log_std.exp()?)?;
        ((z.sqr()? * -0.5)? - &self.log_std)?.affine(1.0, -LOG_SQRT_2PI)?.sum(D::Minus1)
    }

    /// `[B]` log pi(u, stop); `stop` is `[B]` of 0.0 / 1.0.
    pub fn log_prob(&self, u: &Tensor, stop: &Tensor) -> Result<Tensor> {
        let go = (1.0 - stop)?;
        (stop * self.log_p_stop()?)?.add(&(go * (self.log_p_go()? + self.gaussian_log_prob(u)?)?)?)
    }

    /// `[B]` entropy.
    pub fn entropy(&self) -> Result<Tensor> {
        let p = candle_nn::ops::sigmoid(&self.stop_logit)?;
        let bernoulli = ((&p * self.log_p_stop()?)? + ((1.0 - &p)? * self.log_p_go()?)?)?.neg()?;
        let gaussian = self.log_std.affine(1.0, 0.5 + LOG_SQRT_2PI)?.sum(D::Minus1)?;
        bernoulli.add(&((1.0 - p)? * gaussian)?)
    }

    /// `[B]` KL(self || other).
    pub fn kl(&self, other: &ActionDist) -> Result<Tensor> {
        let p = candle_nn::ops::sigmoid(&self.stop_logit)?;
        let bernoulli = ((&p * (self.log_p_stop()? - other.log_p_stop()?)?)?
            + ((1.0 - &p)? * (self.log_p_go()? - other.log_p_go()?)?)?)?;
        let var_ratio = ((&self.log_std - &other.log_std)? * 2.0)?.exp()?;
        let mean_term = (&self.mean - &other.mean)?.sqr()?.div(&(&other.log_std * 2.0)?.exp()?)?;
        let gaussian = (((&other.log_std - &self.log_std)? + ((var_ratio + mean_term)? * 0.5)?)? - 0.5)?.sum(D::Minus1)?;
        bernoulli.add(&((1.0 - p)? * gaussian)?)
    }

    /// Rows of the distribution as plain numbers (for sampling and storage).
    pub fn rows(&self) -> Result<Vec<DistRow>> {
        let mean = self.mean.to_vec2::<f32>()?;
        let log_std = self.log_std.to_vec2::<f32>()?;
        let stop = self.stop_logit.to_vec1::<f32>()?;
        Ok(mean
            .into_iter()
            .zip(log_std)
            .zip(stop)
            .map(|((m, s), z)| DistRow { mean: m.try_into().expect("4"), log_std: s.try_into().expect("4"), stop_logit: z })
            .collect())
    }
}

/// One state's distribution parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistRow {
    pub mean: [f32; ACTION_DIM],
    pub log_std: [f32; ACTION_DIM],
    pub stop_logit: f32,
}

impl DistRow {
    pub fn stop_probability(&self) -> f64 {
        1.0 / (1.0 + (-self.stop_logit as f64).exp())
    }

    pub fn sample(&self, rng: &mut impl Rng) -> ActionSample {
        let stop = rng.random_bool(self.stop_probability().clamp(0.0, 1.0));
        let mut u = [0f32; ACTION_DIM];
        for ((u, m), s) in u.iter_mut().zip(self.mean).zip(self.log_std) {
            let e: f64 = rng.sample(StandardNormal);
            *u = m + (s as f64).exp() as f32 * e as f32;
        }
        ActionSample { u, stop }
    }

    /// The most likely action: the mean waypoint, or STOP when p > 0.5.
    pub fn mode(&self) -> ActionSample {
        ActionSample { u: self.mean, stop: self.stop_probability() > 0.5 }
    }

    /// log pi(sample) in f64 (independent of the tensor code; used to cross-check it).
    pub fn log_prob(&self, a: &ActionSample) -> f64 {
        let p = self.stop_probability();
        if a.stop {
            return p.ln();
        }
        let g: f64 = (0..ACTION_DIM)
            .map(|i| {
                let s = (self.log_std[i] as f64).exp();
                let z = (a.u[i] as f64 - self.mean[i] as f64) / s;
                -0.5 * z * z - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum();
        (1.0 - p).ln() + g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use rand::SeedableRng;

    fn dist(mean: [[f32; 4]; 2], log_std: [f32; 4], stop: [f32; 2]) -> ActionDist {
        let dev = Device::Cpu;
        ActionDist {
            mean: Tensor::new(&mean, &dev).unwrap(),
            log_std: Tensor::new(&[log_std, log_std], &dev).unwrap(),
            stop_logit: Tensor::new(&stop, &dev).unwrap(),
        }
    }

    #[test]
    fn log_prob_matches_the_closed_form() {
        let d = dist([[0.1, -0.2, 0.3, 0.0], [1.0, 0.5, -0.5, 0.2]], [-1.0, -0.5, 0.0, 0.3], [-2.0, 1.5]);
        let u = Tensor::new(&[[0.3f32, 0.1, 0.0, -0.4], [0.9, 0.4, -0.2, 0.0]], &Device::Cpu).unwrap();
        let lp = d.log_prob(&u, &Tensor::new(&[0f32, 1.0], &Device::Cpu).unwrap()).unwrap().to_vec1::<f32>().unwrap();
        // Row 0 by hand: log(1 - sigmoid(-2)) + sum of N(u; m, s) log-densities.
        let (m, s, x) = ([0.1f64, -0.2, 0.3, 0.0], [-1.0f64, -0.5, 0.0, 0.3], [0.3f64, 0.1, 0.0, -0.4]);
        let gauss: f64 = (0..4)
            .map(|i| {
                let sd = s[i].exp();
                -(x[i] - m[i]).powi(2) / (2.0 * sd * sd) - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum();
        let want0 = (1.0 - 1.0 / (1.0 + 2f64.exp())).ln() + gauss;
        let want1 = (1.0 / (1.0 + (-1.5f64).exp())).ln();
        assert!((lp[0] as f64 - want0).abs() < 1e-5, "{} vs {want0}", lp[0]);
        assert!((lp[1] as f64 - want1).abs() < 1e-6);
        let rows = d.rows().unwrap();
        let a = ActionSample { u: [0.3, 0.1, 0.0, -0.4], stop: false };
        assert!((rows[0].log_prob(&a) - want0).abs() < 1e-5);
    }

    #[test]
    fn kl_and_entropy_match_closed_forms() {
        let a = dist([[0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0]], [0.0; 4], [0.0, 0.0]);
        let b = dist([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]], [2f32.ln(); 4], [0.0, 1.0]);
        let kl = a.kl(&b).unwrap().to_vec1::<f32>().unwrap();
        // Row 0: same stop probability, Gaussians N(0,1) vs N(0,4) per dim: ln2 + 1/8 - 1/2.
        let g = 2f64.ln() + 1.0 / 8.0 - 0.5;
        assert!((kl[0] as f64 - 0.5 * 4.0 * g).abs() < 1e-6);
        // Row 1: Bernoulli(0.5) vs Bernoulli(sigmoid 1) plus half of the Gaussian KL with the mean shift.
        let q = 1.0 / (1.0 + (-1f64).exp());
        let bern = 0.5 * (0.5 / q).ln() + 0.5 * (0.5 / (1.0 - q)).ln();
        let want = bern + 0.5 * (4.0 * g + 0.25 / 8.0);
        assert!((kl[1] as f64 - want).abs() < 1e-6);
        assert!(a.kl(&a).unwrap().to_vec1::<f32>().unwrap().iter().all(|k| k.abs() < 1e-6));
        // Entropy of row 0: ln 2 (fair coin) + half of 4 unit-Gaussian entropies.
        let h = a.entropy().unwrap().to_vec1::<f32>().unwrap();
        let hg = 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
        assert!((h[0] as f64 - (2f64.ln() + 0.5 * 4.0 * hg)).abs() < 1e-5);
    }

    #[test]
    fn sampling_follows_the_distribution() {
        let row = DistRow { mean: [0.5, 0.0, 0.0, 0.0], log_std: [-1.0; 4], stop_logit: -1.0 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let samples: Vec<_> = (0..4000).map(|_| row.sample(&mut rng)).collect();
        let stops = samples.iter().filter(|s| s.stop).count() as f64 / 4000.0;
        assert!((stops - row.stop_probability()).abs() < 0.03);
        let mean = samples.iter().map(|s| s.u[0] as f64).sum::<f64>() / 4000.0;
        assert!((mean - 0.5).abs() < 0.02);
    }
}
