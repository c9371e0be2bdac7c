//! The no-contact deadband of a calibration: per dof, the torque G_h reads
//! on a finger that touches nothing.
//!
//! A free finger still makes G_h answer: its inputs (q, q̇, τ̃) move with
//! the finger's own dynamics, friction and the proxy's noise, and whatever
//! the network has not learnt of them comes out as torque. The contact
//! channel would turn that into phantom fingertip forces and the compliant
//! controller into retreats. The deadband is measured, not tuned: the
//! `NO_LOAD_QUANTILE` of |τ̂ − τ| over no-load trials no model was fitted
//! on — the calibration's *validation* no-load trials (the test trials stay
//! for reporting), or every no-load trial of a fresh log when an existing
//! bundle is re-packed — including the free-motion trials that move a whole
//! finger at full speed as a free hand does. The contact channel subtracts
//! it from |τ̂| before it computes tip forces and descriptors (a soft
//! threshold: below it reads 0, above it the excess); the controller keeps
//! the raw estimate.

use std::collections::BTreeMap;

use super::RigSample;
use super::dataset::Split;
use crate::predictor::TorquePredictor;

/// Share of the validation no-load samples each dof's deadband covers.
pub const NO_LOAD_QUANTILE: f64 = 0.999;

/// The validation trials of a split: the held-out trials a deadband may be
/// measured on when the bundle was trained on the same log.
pub fn validation(split: &BTreeMap<u32, Split>) -> impl Fn(u32) -> bool + '_ {
    |trial| split.get(&trial) == Some(&Split::Validation)
}

/// The no-load deadband per dof (N·m) from the no-load trials of `samples`
/// that `include` accepts (trials the bundle was not fitted on: its
/// validation split, or a fresh log), running a fresh predictor from
/// `make_predictor` over each trial from its first sample. `None` when no
/// such trial is in the log.
pub fn no_load_deadband<E>(
    samples: &[RigSample],
    include: impl Fn(u32) -> bool,
    n_dofs: usize,
    mut make_predictor: impl FnMut() -> Result<TorquePredictor, E>,
) -> Result<Option<Vec<f64>>, E> {
    let mut by_trial: BTreeMap<u32, Vec<&RigSample>> = BTreeMap::new();
    for s in samples {
        if !s.loaded && include(s.trial) {
            by_trial.entry(s.trial).or_default().push(s);
        }
    }
    if by_trial.is_empty() {
        return Ok(None);
    }
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); n_dofs];
    let mut tau = vec![0.0; n_dofs];
    for rows in by_trial.values_mut() {
        rows.sort_by_key(|s| s.t_ns);
        let mut p = make_predictor()?;
        for s in rows.iter() {
            if s.q_rad.len() != n_dofs || p.push(&s.q_rad, &s.q_dot_rad_s, &s.effort_proxy).is_err()
            {
                continue;
            }
            p.predict(&mut tau);
            for d in 0..n_dofs {
                let e = (tau[d] - s.tau_nm.get(d).copied().unwrap_or(0.0)).abs();
                if e.is_finite() {
                    errors[d].push(e);
                }
            }
        }
    }
    Ok(Some(
        errors
            .iter_mut()
            .map(|e| quantile(e, NO_LOAD_QUANTILE))
            .collect(),
    ))
}

/// The `q` quantile of `v` (nearest rank; 0 for an empty slice). Sorts `v`.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[k]
}

/// The rig's sample rate (Hz) from the median spacing of consecutive
/// samples within trials; `None` for a log too short to tell.
pub fn sample_rate_hz(samples: &[RigSample]) -> Option<f64> {
    let mut dts: Vec<f64> = samples
        .windows(2)
        .filter(|w| w[0].trial == w[1].trial && w[1].t_ns > w[0].t_ns)
        .map(|w| (w[1].t_ns - w[0].t_ns) as f64 * 1e-9)
        .collect();
    if dts.is_empty() {
        return None;
    }
    let dt = quantile(&mut dts, 0.5);
    // Round to a hundredth of a hertz (timestamps are whole nanoseconds).
    Some((100.0 / dt).round() / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_is_the_nearest_rank() {
        let mut v: Vec<f64> = (1..=200).map(f64::from).collect();
        assert_eq!(quantile(&mut v, 0.995), 199.0);
        assert_eq!(quantile(&mut v, 0.5), 100.0);
        assert_eq!(quantile(&mut [], 0.5), 0.0);
    }
}
