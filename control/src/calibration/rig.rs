//! Running the calibration rig through the device traits: one fingertip at
//! a time tied to the load cell (`Tether`), its joint(s) excited, the other
//! fingers still; at the log rate (paper: 20 Hz) each sample records
//! (q, q̇, τ̃, load-cell F, τ = J_linᵀ F) with τ from the hand's own
//! kinematics at the measured q. The simulated rig and a real one differ
//! only in the devices and in `wait` (advance the simulation, or sleep).

use devices::{Arm, Hand, HandState, LoadCell, Tether};
use nalgebra::{Matrix3xX, Vector3};
use retarget::LinkPoses;

use super::excitation::Trial;
use super::{CalibrationError, RigSample};

/// The rig's devices.
pub struct RigDevices<'a> {
    pub hand: &'a mut dyn Hand,
    pub load_cell: &'a mut dyn LoadCell,
    pub arm: &'a mut dyn Arm,
    pub tether: &'a mut dyn Tether,
}

impl std::fmt::Debug for RigDevices<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigDevices")
            .field("hand", &self.hand.info().name)
            .field("load_cell", &self.load_cell.name())
            .finish()
    }
}

/// Rig settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RigConfig {
    /// Log (and command) rate, Hz.
    pub rate_hz: f64,
    /// Time to reach a pose before the string is attached (with
    /// `tie_at_open_pose` a loaded trial settles twice: at its most open
    /// pose, where the string is tied, then at its start pose), s.
    pub settle_s: f64,
    /// Tie the string with the finger at the most open pose its trial
    /// reaches, so that it pulls through the whole trial (tied at the start
    /// pose, a trial that opens the finger never loads it: 30 % of the Wuji
    /// rig's loaded trials). Off, the string is tied at the start pose.
    pub tie_at_open_pose: bool,
}

impl RigConfig {
    /// The rig as the shipped calibrations were made for a hand `family`:
    /// Inspire ties at the start pose — tied at the open pose its rig
    /// error fell (thumb 10.4 → 7.7 % RMS) but its grasps read worse
    /// (11.9 → 17.8 %, the thumb flexion 42 → 78 %); Wuji's grasps read
    /// better (56 → 34 % with the other session-7 changes).
    pub fn for_family(family: retarget::HandFamily) -> Self {
        Self {
            tie_at_open_pose: family != retarget::HandFamily::Inspire,
            ..Self::default()
        }
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            settle_s: 0.6,
            tie_at_open_pose: true,
        }
    }
}

/// Progress of a rig run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigProgress {
    pub trials_done: usize,
    pub trials: usize,
    /// Rig time spent so far and in all, s.
    pub rig_s: f64,
    pub total_rig_s: f64,
}

/// Runs `trials`; every sample goes to `sink`, progress after each trial.
pub fn run_rig(
    hand: &retarget::Hand,
    devices: RigDevices<'_>,
    trials: &[Trial],
    config: &RigConfig,
    wait: &mut dyn FnMut(f64),
    sink: &mut dyn FnMut(&RigSample) -> Result<(), CalibrationError>,
    progress: &mut dyn FnMut(RigProgress),
) -> Result<(), CalibrationError> {
    let info = devices.hand.info().clone();
    let n = info.dof_count();
    if n != hand.model.dof_count() {
        return Err(CalibrationError::Mismatch(format!(
            "the rig's hand {} has {n} joints, the model {} has {}",
            info.name,
            hand.model.name,
            hand.model.dof_count()
        )));
    }
    if !(config.rate_hz.is_finite() && config.rate_hz > 0.0) {
        return Err(CalibrationError::Config("rig rate must be positive".into()));
    }
    let dt = 1.0 / config.rate_hz;
    let total_rig_s = rig_seconds(trials, config);
    let mut rig_s = 0.0;
    let rest = hand.model.rest_configuration();
    let mut q_cmd = rest.clone();
    let mut state = HandState::zeros(n);
    let mut poses = LinkPoses::new(&hand.model);
    let mut jac = Matrix3xX::zeros(n);
    for (i, trial) in trials.iter().enumerate() {
        let finger = hand.finger(trial.finger).ok_or_else(|| {
            CalibrationError::Mismatch(format!(
                "hand {} has no {} finger",
                info.name,
                trial.finger.as_str()
            ))
        })?;
        // Start pose with the string off; then attach (or not).
        devices.tether.detach()?;
        q_cmd.copy_from_slice(&rest);
        trial.command(0.0, &info.lower_rad, &info.upper_rad, &mut q_cmd);
        devices.hand.send(&q_cmd)?;
        wait(config.settle_s);
        rig_s += config.settle_s;
        if trial.loaded && config.tie_at_open_pose {
            // The string is tied at the most open pose the trial reaches and
            // pulls against closing from there: every step of the trial then
            // loads it (tied at the start pose, a trial that opened the
            // finger never pulled it — 30 % of them on the Wuji rig).
            let mut open = q_cmd.clone();
            most_open_command(trial, finger, &info.lower_rad, &info.upper_rad, &mut open);
            devices.hand.send(&open)?;
            wait(config.settle_s);
            rig_s += config.settle_s;
            devices.tether.attach(trial.finger, &trial.tether)?;
            devices.hand.send(&q_cmd)?;
            wait(config.settle_s);
            rig_s += config.settle_s;
        } else if trial.loaded {
            devices.tether.attach(trial.finger, &trial.tether)?;
        }
        if trial.loaded {
            // Drop readings from before the string was attached.
            while devices.load_cell.poll()?.is_some() {}
        }
        let mut force_world = Vector3::zeros();
        let steps = (trial.duration_s * config.rate_hz).round() as usize;
        for k in 0..steps {
            let t = (k + 1) as f64 * dt;
            trial.command(t, &info.lower_rad, &info.upper_rad, &mut q_cmd);
            devices.hand.send(&q_cmd)?;
            wait(dt);
            devices.hand.read(&mut state)?;
            // No string, no load-cell reading (a real cell would read ~0).
            if trial.loaded
                && let Some(w) = devices.load_cell.poll()?
            {
                force_world = w.wrench.force_n;
            }
            let arm = devices.arm.read()?;
            let force_root = arm.ee_in_world.rotation.inverse() * force_world;
            let mut tau = vec![0.0; n];
            if trial.loaded {
                hand.model.forward(&state.q_rad, &mut poses)?;
                jac.fill(0.0);
                hand.model.point_jacobian(
                    &poses,
                    finger.tip_link,
                    &Vector3::from(finger.tip_in_link),
                    &mut jac,
                )?;
                for &d in &finger.dofs {
                    tau[d] = jac.column(d).dot(&force_root);
                }
            }
            sink(&RigSample {
                t_ns: state.t_ns,
                trial: trial.index as u32,
                finger: trial.finger,
                excited: trial.excited.iter().map(|e| e.0).collect(),
                primitive: trial.primitive(),
                loaded: trial.loaded,
                q_rad: state.q_rad.clone(),
                q_dot_rad_s: state.q_dot_rad_s.clone(),
                effort_proxy: state.effort_proxy.clone(),
                q_cmd_rad: q_cmd.clone(),
                force_in_root_n: if trial.loaded {
                    force_root
                } else {
                    Vector3::zeros()
                },
                tau_nm: tau,
                tether: trial.tether,
            })?;
        }
        rig_s += trial.duration_s;
        progress(RigProgress {
            trials_done: i + 1,
            trials: trials.len(),
            rig_s,
            total_rig_s,
        });
    }
    devices.tether.detach()?;
    Ok(())
}

/// Rig time `trials` take: each trial's duration and its settling (a loaded
/// trial tied at its open pose settles twice: there, then at its start), s.
pub fn rig_seconds(trials: &[Trial], config: &RigConfig) -> f64 {
    let settles = |t: &Trial| {
        if t.loaded && config.tie_at_open_pose {
            2.0
        } else {
            1.0
        }
    };
    trials
        .iter()
        .map(|t| t.duration_s + settles(t) * config.settle_s)
        .sum()
}

/// Samples of a trial's command that `most_open_command` looks at.
const OPEN_POSE_SAMPLES: usize = 200;

/// `q_cmd` (the trial's start command) with each excited flexion joint at
/// the most open (lowest) angle the trial commands; abduction keeps its
/// start angle (opening is a flexion matter).
fn most_open_command(
    trial: &Trial,
    finger: &retarget::Finger,
    lower: &[f64],
    upper: &[f64],
    q_cmd: &mut [f64],
) {
    let abduction = finger.abduction_dof();
    let mut at = q_cmd.to_vec();
    for k in 0..=OPEN_POSE_SAMPLES {
        let t_s = trial.duration_s * k as f64 / OPEN_POSE_SAMPLES as f64;
        trial.command(t_s, lower, upper, &mut at);
        for (d, _, _) in &trial.excited {
            if Some(*d) != abduction {
                q_cmd[*d] = q_cmd[*d].min(at[*d]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{PlanConfig, plan};
    use devices::sim::{Sim, SimWorld, WorldConfig};

    #[test]
    fn simulated_rig_labels_match_the_true_torque_and_load_only_the_tethered_finger() {
        let hand = retarget::bundled::find("wuji")
            .and_then(|b| b.load().ok())
            .expect("wuji");
        let world = SimWorld::new(
            hand.clone(),
            WorldConfig {
                noise: false,
                ..Default::default()
            },
        )
        .expect("world");
        let sim = Sim::new(world, None, None);
        let mut trials = plan(&hand, &PlanConfig::quick(2));
        trials.retain(|t| t.loaded);
        trials.truncate(6);
        let (mut h, mut lc, mut arm, mut teth) =
            (sim.hand(), sim.load_cell(), sim.arm(), sim.tether(0.12));
        let mut samples = Vec::new();
        let mut truth = Vec::new();
        let mut last = RigProgress {
            trials_done: 0,
            trials: 0,
            rig_s: 0.0,
            total_rig_s: 0.0,
        };
        run_rig(
            &hand,
            RigDevices {
                hand: &mut h,
                load_cell: &mut lc,
                arm: &mut arm,
                tether: &mut teth,
            },
            &trials,
            &RigConfig::default(),
            &mut |dt| sim.advance(dt),
            &mut |s| {
                samples.push(s.clone());
                truth.push(sim.with_world(|w| w.true_torque_nm().to_vec()));
                Ok(())
            },
            &mut |p| last = p,
        )
        .expect("rig");
        assert_eq!(last.trials_done, 6);
        assert_eq!(samples.len(), 6 * 200);
        let mut loaded = 0;
        for (s, t) in samples.iter().zip(&truth) {
            // Each sample says how its trial tied the string.
            let trial = trials
                .iter()
                .find(|t| t.index as u32 == s.trial)
                .expect("trial");
            assert_eq!(s.tether, trial.tether);
            let f = hand.finger(s.finger).expect("finger");
            for d in 0..t.len() {
                if f.dofs.contains(&d) {
                    // Load cell at 1 kHz vs the world's torque now: equal
                    // up to one physics step of change.
                    assert!(
                        (s.tau_nm[d] - t[d]).abs() < 0.02 + 0.1 * t[d].abs(),
                        "dof {d}: {} vs {}",
                        s.tau_nm[d],
                        t[d]
                    );
                } else {
                    assert_eq!(s.tau_nm[d], 0.0);
                }
            }
            if s.force_in_root_n.norm() > 0.5 {
                loaded += 1;
            }
        }
        assert!(
            loaded > samples.len() / 10,
            "only {loaded} samples pull the string"
        );
        // Tied at its most open pose, every loaded trial pulls the string
        // (a stutter whose levels stay near the open pose only a little:
        // 0.5 N).
        for t in &trials {
            let pulled = samples
                .iter()
                .filter(|s| s.trial == t.index as u32)
                .map(|s| s.force_in_root_n.norm())
                .fold(0.0, f64::max);
            assert!(
                pulled > 0.25,
                "trial {} ({:?}) never pulled: {pulled} N",
                t.index,
                t.primitive()
            );
        }
    }
}
