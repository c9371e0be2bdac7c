//! Flow matching (paper Eq. 6–7): the linear path from noise to the
//! demonstrated chunk, the flow-time distribution, and the Euler sampler.

use candle_core::{DType, Tensor};
use retarget::rng::Rng;

use super::net::Marc;

type Result<T> = candle_core::Result<T>;

/// u = 0.999 · Beta(1, 1.5) (u = 0 is noise): ManiFlow's and π0's choice in
/// this convention; Beta(1, b) by its inverse CDF 1 − (1 − U)^(1/b).
pub fn sample_u(rng: &mut Rng) -> f32 {
    const B: f64 = 1.5;
    (0.999 * (1.0 - (1.0 - rng.uniform()).powf(1.0 / B))) as f32
}

/// Standard normal noise of `shape`, drawn from `rng` (seeded, so training
/// and sampling are reproducible).
pub fn noise(rng: &mut Rng, shape: &[usize], device: &candle_core::Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
    Tensor::from_vec(v, shape, device)
}

/// `a_u = (1 − u) a₀ + u a₁` and the target velocity `a₁ − a₀`; `u` `[B]`.
pub fn interpolate(a0: &Tensor, a1: &Tensor, u: &Tensor) -> Result<(Tensor, Tensor)> {
    let u = u.to_dtype(DType::F32)?.reshape((u.dim(0)?, 1, 1))?;
    let one_minus = (u.ones_like()? - &u)?;
    let a_u = (a0.broadcast_mul(&one_minus)? + a1.broadcast_mul(&u)?)?;
    Ok((a_u, (a1 - a0)?))
}

/// The flow-matching loss: mean squared error of the predicted velocity.
pub fn loss(v: &Tensor, target: &Tensor) -> Result<Tensor> {
    (v - target)?.sqr()?.mean_all()
}

/// Euler integration of the velocity field from `noise` (u = 0) to u = 1 in
/// the config's number of steps; the chunk clamped to [−1, 1].
pub fn sample_chunk(net: &Marc, vis: &Tensor, state: &Tensor, noise: &Tensor) -> Result<Tensor> {
    let steps = net.cfg.euler_steps;
    let b = state.dim(0)?;
    let s_emb = net.state_embedding(state)?;
    let dt = 1.0 / steps as f64;
    let kv = net.cross_kv(vis)?;
    let mut a = noise.clone();
    for k in 0..steps {
        let u = Tensor::full((k as f64 * dt) as f32, b, state.device())?;
        let cond = (net.time_embedding(&u)? + &s_emb)?;
        let v = net.velocity_kv(&a, &cond, &kv)?;
        a = (a + (v * dt)?)?;
    }
    a.clamp(-1f32, 1f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn flow_time_follows_beta_1_1_5() {
        let mut rng = Rng::new(3);
        let n = 20_000;
        let us: Vec<f64> = (0..n).map(|_| f64::from(sample_u(&mut rng))).collect();
        assert!(us.iter().all(|u| (0.0..0.999).contains(u)));
        // Beta(1, 1.5): mean 1 / 2.5 = 0.4, scaled by 0.999.
        let mean = us.iter().sum::<f64>() / n as f64;
        assert!((mean - 0.3996).abs() < 0.01, "{mean}");
        // More mass near the noise end: P(u < 0.5) = 1 − 0.5^1.5 ≈ 0.646.
        let low = us.iter().filter(|u| **u < 0.5).count() as f64 / n as f64;
        assert!((low - 0.646).abs() < 0.02, "{low}");
    }

    #[test]
    fn the_path_runs_from_noise_to_the_data() {
        let dev = Device::Cpu;
        let a0 = Tensor::new(&[[[1f32, 2.0]], [[1.0, 2.0]]], &dev).unwrap();
        let a1 = Tensor::new(&[[[3f32, -2.0]], [[3.0, -2.0]]], &dev).unwrap();
        let u = Tensor::new(&[0f32, 1.0], &dev).unwrap();
        let (a_u, t) = interpolate(&a0, &a1, &u).unwrap();
        let a_u: Vec<Vec<Vec<f32>>> = a_u.to_vec3().unwrap();
        assert_eq!(a_u[0][0], vec![1.0, 2.0]);
        assert_eq!(a_u[1][0], vec![3.0, -2.0]);
        assert_eq!(t.to_vec3::<f32>().unwrap()[0][0], vec![2.0, -4.0]);
    }
}
