//! The raw effort proxy τ̃ a hand reports: a seeded, nonlinear, hysteretic,
//! velocity- and temperature-dependent, noisy function of the true joint
//! torque — the thing calibration (G_h) must undo.
//!
//! **Wuji family** (non-backdrivable worm-gear servos, τ̃ = motor current in
//! A). The gear self-locks: while the joint is still, a change of the load
//! first reaches the motor in full (the worm's elastic wind-up turns the
//! rotor a little and the position loop answers with current), then static
//! friction in the worm takes it over and the current relaxes to a small
//! holding share of the load with a time constant of its own; the held load
//! is remembered from the side it came (a play-type hysteresis). So a locked
//! joint's current is the holding share of the load plus the load's recent
//! changes, and reading the load back means undoing that relaxation over
//! the last ≈ 0.7 s of the signal. While it
//! moves, the current reflects the load through a direction-dependent
//! efficiency (driving against the load vs. being helped by it), plus viscous
//! and Coulomb friction. Locking fades out with speed along a Stribeck curve,
//! exp(−(q̇/v_s)²): a servo crawling against a load near its torque limit is
//! neither locked nor freely moving (a hard speed threshold made its current
//! jump 5× as the speed wobbled across it). Copper heats with I²; the torque
//! constant drops with temperature. The ADC quantises and adds noise. So the same torque reads
//! differently depending on the recent history — strongly dynamic, as in the
//! paper's ablation (the LSTM with a long history wins there).
//!
//! **Inspire** (linear actuators with a strain gauge, τ̃ = raw force counts).
//! Nearly static: a mildly nonlinear gain of the instantaneous torque, a small
//! velocity term and noise (MLP and LSTM tie).

use crate::types::HandFamily;
use retarget::rng::Rng;

/// Parameters of the Wuji-family proxy (one set for every joint; each joint
/// draws its own ±5 % variation from the seed).
///
/// No datasheet gives these for the Wuji servos; they are set so that the
/// simulated hand's calibration behaves like the real one in paper
/// Table S1. The play band and the ADC noise are what set the floor every
/// regressor hits on j3/j4 (measured in issue "Torque calibration": with a
/// band of 0.03 N·m — 5 % of the joints' 0.6 N·m rating — and 10 mA of
/// noise, every model type, history and size ended at 0.04–0.05 NMSE, above
/// the paper's 0.017–0.031, so the history the LSTM reads had nothing left
/// to resolve). A band of 0.005 N·m (≈ 1 % of rating, still 25 % of the
/// smallest loads grasps put on a joint) and 5 mA (2.5 quanta) of noise
/// leave the hysteresis and the locked dynamics as what a model must undo.
///
/// The locked dynamics set the history a model needs. Most of a rig's j3/j4
/// samples are joints held still while another joint of the finger moves
/// and changes their load. With a locked current that only lagged the
/// holding share (0.4 s), everything was readable from 0.35 s of signal:
/// converged flat models tied the LSTM and the history table stopped
/// falling at n = 7. A locked gear that first passes a load change in full
/// and then relaxes (`pass_share`, `pass_time_constant_s`) must be undone
/// over ≈ 0.7 s; on the full protocol the MLP 256-128-64 then falls from
/// n = 7 to n = 25 and the LSTM at n = 25 beats the MLP 64-32 at n = 7
/// severalfold (figures in `assets/calibration/README.md`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WujiProxyParams {
    /// Torque constant at 25 °C, N·m per A.
    pub torque_constant_nm_per_a: f64,
    /// Gear efficiency driving against the load.
    pub efficiency_drive: f64,
    /// Share of the load the motor feels when the load back-drives it.
    pub efficiency_back: f64,
    /// Share of the load the motor still carries when the gear has locked.
    pub holding_share: f64,
    /// Current time constant while still, s (the loop's own lag).
    pub lock_time_constant_s: f64,
    /// Share of a load change a locked gear first passes to the motor
    /// (1: all of it, as when driving), relaxing to `holding_share` with
    /// `pass_time_constant_s`. Undoing it needs ≈ pass / holding × that time
    /// of history (0.7 s: at 20 Hz the history table falls to n = 25 and
    /// is flat to n = 40, as the paper's nearly is).
    pub pass_share: f64,
    /// Time constant of the friction taking a load change over, s.
    pub pass_time_constant_s: f64,
    /// Hysteresis band (play operator width) in N·m of load: while the gear
    /// is locked, a load change inside it does not reach the motor.
    pub play_nm: f64,
    pub viscous_a_per_rad_s: f64,
    pub coulomb_a: f64,
    /// Thermal: K per (A²·s) heating and cooling time constant (s).
    pub heating_k_per_a2_s: f64,
    pub cooling_time_constant_s: f64,
    /// Torque constant drop per K above 25 °C.
    pub torque_constant_per_k: f64,
    pub noise_a: f64,
    pub quantum_a: f64,
    /// Stribeck speed v_s, rad/s: the gear's share of locking at speed q̇ is
    /// exp(−(q̇/v_s)²).
    pub stribeck_rad_s: f64,
    /// Current time constant while moving, s.
    pub moving_time_constant_s: f64,
}

impl Default for WujiProxyParams {
    fn default() -> Self {
        Self {
            torque_constant_nm_per_a: 0.12,
            efficiency_drive: 0.55,
            efficiency_back: 0.30,
            holding_share: 0.35,
            lock_time_constant_s: 0.05,
            pass_share: 1.0,
            pass_time_constant_s: 0.25,
            play_nm: 0.005,
            viscous_a_per_rad_s: 0.08,
            coulomb_a: 0.06,
            heating_k_per_a2_s: 0.02,
            cooling_time_constant_s: 120.0,
            torque_constant_per_k: 0.004,
            noise_a: 0.005,
            quantum_a: 0.002,
            stribeck_rad_s: 0.02,
            moving_time_constant_s: 0.02,
        }
    }
}

/// Parameters of the Inspire proxy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InspireProxyParams {
    pub counts_per_nm: f64,
    /// Quadratic stiffening of the gauge (1/N·m).
    pub quadratic_per_nm: f64,
    pub viscous_counts_per_rad_s: f64,
    pub offset_counts: f64,
    pub noise_counts: f64,
}

impl Default for InspireProxyParams {
    fn default() -> Self {
        Self {
            counts_per_nm: 1500.0,
            quadratic_per_nm: 0.4,
            viscous_counts_per_rad_s: 6.0,
            offset_counts: 12.0,
            noise_counts: 2.0,
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct WujiJoint {
    gain: f64,
    current_a: f64,
    play_nm: f64,
    /// The held load the worm's friction has taken over (a low-pass of the
    /// remembered load).
    settled_nm: f64,
    temperature_c: f64,
}

/// τ̃ for every dof of a hand, with its state.
#[derive(Clone, Debug)]
pub struct EffortProxy {
    family: HandFamily,
    wuji: WujiProxyParams,
    inspire: InspireProxyParams,
    joints: Vec<WujiJoint>,
    rng: Rng,
    noise: bool,
}

impl EffortProxy {
    pub fn new(family: HandFamily, n_dofs: usize, seed: u64, noise: bool) -> Self {
        let mut rng = Rng::new(seed ^ 0x5eed_e4f0_7a11_0001);
        let joints = (0..n_dofs)
            .map(|_| WujiJoint {
                gain: rng.range(0.95, 1.05),
                current_a: 0.0,
                play_nm: 0.0,
                settled_nm: 0.0,
                temperature_c: 25.0,
            })
            .collect();
        Self {
            family,
            wuji: WujiProxyParams::default(),
            inspire: InspireProxyParams::default(),
            joints,
            rng,
            noise,
        }
    }

    pub fn family(&self) -> HandFamily {
        self.family
    }

    pub fn set_wuji_params(&mut self, p: WujiProxyParams) {
        self.wuji = p;
    }

    pub fn set_inspire_params(&mut self, p: InspireProxyParams) {
        self.inspire = p;
    }

    /// Winding temperature of a joint (°C; Wuji family).
    pub fn temperature_c(&self, dof: usize) -> f64 {
        self.joints.get(dof).map_or(25.0, |j| j.temperature_c)
    }

    /// Advances the proxy by `dt_s` and writes τ̃ into `out`.
    pub fn step(&mut self, tau_nm: &[f64], q_dot_rad_s: &[f64], dt_s: f64, out: &mut [f64]) {
        match self.family {
            // A hand of no known family is simulated with Wuji's servos.
            HandFamily::Wuji | HandFamily::Other => self.step_wuji(tau_nm, q_dot_rad_s, dt_s, out),
            HandFamily::Inspire => self.step_inspire(tau_nm, q_dot_rad_s, out),
        }
    }

    fn step_wuji(&mut self, tau_nm: &[f64], q_dot: &[f64], dt_s: f64, out: &mut [f64]) {
        let p = self.wuji;
        for (j, s) in self.joints.iter_mut().enumerate() {
            let tau = tau_nm[j];
            let v = q_dot[j];
            // Play operator: the load the gear "remembers".
            let lo = tau - p.play_nm;
            let hi = tau + p.play_nm;
            s.play_nm = s.play_nm.clamp(lo, hi);
            let kt = p.torque_constant_nm_per_a
                * s.gain
                * (1.0 - p.torque_constant_per_k * (s.temperature_c - 25.0));
            // Moving: driving against the load costs more than being helped.
            let share = if v * tau >= 0.0 {
                1.0 / p.efficiency_drive
            } else {
                p.efficiency_back
            };
            let moving_a =
                tau * share / kt + p.viscous_a_per_rad_s * v + p.coulomb_a * (v / 0.05).tanh();
            // Locked: the holding share of the remembered load, plus its
            // recent change in full until the worm's friction takes it over.
            s.settled_nm += (s.play_nm - s.settled_nm) * (dt_s / p.pass_time_constant_s).min(1.0);
            let locked_a = (p.holding_share * s.play_nm
                + (p.pass_share - p.holding_share) * (s.play_nm - s.settled_nm))
                / kt;
            let x = v / p.stribeck_rad_s;
            let locking = (-x * x).exp();
            let target_a = locking * locked_a + (1.0 - locking) * moving_a;
            let rate_per_s =
                locking / p.lock_time_constant_s + (1.0 - locking) / p.moving_time_constant_s;
            s.current_a += (target_a - s.current_a) * (dt_s * rate_per_s).min(1.0);
            s.temperature_c += dt_s
                * (p.heating_k_per_a2_s * s.current_a * s.current_a
                    - (s.temperature_c - 25.0) / p.cooling_time_constant_s);
            let mut reading = s.current_a;
            if self.noise {
                reading += p.noise_a * self.rng.normal();
            }
            out[j] = (reading / p.quantum_a).round() * p.quantum_a;
        }
    }

    fn step_inspire(&mut self, tau_nm: &[f64], q_dot: &[f64], out: &mut [f64]) {
        let p = self.inspire;
        for j in 0..out.len() {
            let tau = tau_nm[j];
            let mut counts = p.offset_counts
                + p.counts_per_nm * tau * (1.0 + p.quadratic_per_nm * tau.abs())
                + p.viscous_counts_per_rad_s * q_dot[j];
            if self.noise {
                counts += p.noise_counts * self.rng.normal();
            }
            out[j] = counts.round();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wuji_reads_the_same_torque_differently_by_history() {
        let mut e = EffortProxy::new(HandFamily::Wuji, 1, 1, false);
        let mut out = [0.0];
        // Loading while moving, then holding still at the same torque.
        for _ in 0..200 {
            e.step(&[0.3], &[1.0], 0.001, &mut out);
        }
        let moving = out[0];
        for _ in 0..3000 {
            e.step(&[0.3], &[0.0], 0.001, &mut out);
        }
        let held = out[0];
        assert!(moving > 2.0 * held, "moving {moving} A vs held {held} A");
        assert!(held > 0.0);
    }

    /// The current settles to a continuous function of speed: no jump as a
    /// servo crawling against a load wobbles around the Stribeck speed.
    #[test]
    fn wuji_current_is_continuous_in_speed() {
        let settled = |v: f64| {
            let mut e = EffortProxy::new(HandFamily::Wuji, 1, 1, false);
            let mut out = [0.0];
            for _ in 0..5000 {
                e.step(&[0.4], &[v], 0.001, &mut out);
            }
            e.joints[0].current_a
        };
        let mut last = settled(0.0);
        for k in 1..=60 {
            let now = settled(0.001 * f64::from(k));
            assert!(
                (now - last).abs() < 0.3,
                "{} rad/s: {last} → {now} A",
                0.001 * f64::from(k)
            );
            last = now;
        }
        // Still it reads the holding share, fast the driving share.
        assert!(
            settled(0.0) < 1.5 && settled(0.1) > 5.0,
            "{} {}",
            settled(0.0),
            settled(0.1)
        );
    }

    /// Locked, the current remembers from which side the load came (the
    /// play band), and a change inside the band does not reach it.
    #[test]
    fn wuji_locked_current_is_hysteretic() {
        let held = |path: &[f64]| {
            let mut e = EffortProxy::new(HandFamily::Wuji, 1, 1, false);
            let mut out = [0.0];
            for &tau in path {
                for _ in 0..5000 {
                    e.step(&[tau], &[0.0], 0.001, &mut out);
                }
            }
            e.joints[0].current_a
        };
        let p = WujiProxyParams::default();
        let kt = p.torque_constant_nm_per_a * held_gain();
        let from_below = held(&[0.0, 0.2]);
        let from_above = held(&[0.4, 0.2]);
        let band_a = 2.0 * p.play_nm * p.holding_share / kt;
        assert!(
            ((from_above - from_below) - band_a).abs() < 0.05 * band_a,
            "from above {from_above} A, from below {from_below} A, band {band_a} A"
        );
        // Inside the band nothing changes (but for the copper warming by a
        // few mK: 1e-3 of the current; the half-band step would move it 1 %).
        let nudged = held(&[0.0, 0.2, 0.2 - 0.5 * p.play_nm]);
        assert!(
            (nudged - from_below).abs() < 1e-3 * from_below,
            "{nudged} vs {from_below}"
        );
    }

    /// A load change on a locked joint first reaches the motor in full (the
    /// pass share of the change), then relaxes to the holding share: the
    /// current a second later no longer tells the step, its history does.
    #[test]
    fn wuji_locked_current_passes_a_load_change_then_relaxes() {
        let p = WujiProxyParams::default();
        let kt = p.torque_constant_nm_per_a * held_gain();
        let mut e = EffortProxy::new(HandFamily::Wuji, 1, 1, false);
        let mut out = [0.0];
        for _ in 0..5000 {
            e.step(&[0.1], &[0.0], 0.001, &mut out);
        }
        let before = e.joints[0].current_a;
        // (From below: the play operator holds the load less its band.)
        let expected = p.holding_share * (0.1 - p.play_nm) / kt;
        assert!((before - expected).abs() < 0.01, "{before} vs {expected}");
        // Step the load by 0.2 N·m: most of it is through at first, at the
        // pass share.
        let mut trace = Vec::new();
        for _ in 0..3000 {
            e.step(&[0.3], &[0.0], 0.001, &mut out);
            trace.push(e.joints[0].current_a);
        }
        let peak = trace.iter().cloned().fold(f64::MIN, f64::max);
        let step_a = (0.2 - p.play_nm) / kt;
        assert!(
            peak - before > 0.6 * p.pass_share * step_a,
            "peak {peak} A from {before} A (full step {step_a} A)"
        );
        // Three seconds later: the holding share of the new load.
        let settled = trace[trace.len() - 1];
        assert!(
            (settled - p.holding_share * (0.3 - p.play_nm) / kt).abs() < 0.01,
            "{settled}"
        );
        assert!(peak > 2.0 * settled - before, "{peak} {settled}");
    }

    /// The gain joint 0 draws with seed 1 (as `EffortProxy::new` draws it).
    fn held_gain() -> f64 {
        EffortProxy::new(HandFamily::Wuji, 1, 1, false).joints[0].gain
    }

    #[test]
    fn inspire_is_a_static_function_of_torque() {
        let mut e = EffortProxy::new(HandFamily::Inspire, 1, 1, false);
        let mut a = [0.0];
        let mut b = [0.0];
        e.step(&[0.2], &[0.0], 0.001, &mut a);
        for _ in 0..1000 {
            e.step(&[-0.1], &[0.0], 0.001, &mut b);
        }
        e.step(&[0.2], &[0.0], 0.001, &mut b);
        assert_eq!(a, b);
        assert!(a[0] > 250.0);
    }

    #[test]
    fn seeded_noise_repeats() {
        let run = |seed| {
            let mut e = EffortProxy::new(HandFamily::Wuji, 3, seed, true);
            let mut out = [0.0; 3];
            let mut acc = Vec::new();
            for k in 0..100 {
                let t = 0.01 * f64::from(k);
                e.step(&[t, -t, 0.1], &[0.5, 0.0, -0.5], 0.001, &mut out);
                acc.extend_from_slice(&out);
            }
            acc
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }
}
