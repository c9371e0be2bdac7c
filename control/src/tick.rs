//! One contact + control tick: G_h → τ → (f, γ) → compliant controller.
//!
//! Plain inputs in (q, q̇, τ̃, q_ref, Δt), plain outputs out (the command and
//! everything the recorder stores). Buffers are sized in [`ContactTick::new`];
//! [`ContactTick::step`] allocates nothing and never blocks. A non-finite
//! input holds the last safe command and reports the fault; every command is
//! clamped into the hand's joint limits.

use nalgebra::{Matrix3xX, Vector3};
use retarget::{FingerName, Hand, LinkPoses};

use crate::compliant::CompliantController;
use crate::contact::{
    Descriptors, FingerJacobian, MAX_FINGER_JOINTS, TipForce, descriptors, fingertip_force,
};
use crate::error::{Error, Result};
use crate::params::ControlParams;
use crate::predictor::{Group, ModelKind, ModelWriter, TorqueModel, TorquePredictor, motor_groups};

/// Which inputs were bad.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InputFault {
    pub q: bool,
    pub q_dot: bool,
    pub effort_proxy: bool,
    pub q_ref: bool,
}

impl InputFault {
    pub fn any(&self) -> bool {
        self.q || self.q_dot || self.effort_proxy || self.q_ref
    }
}

/// Per-finger contact state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FingerState {
    pub name: Option<FingerName>,
    pub tip: TipForce,
    pub descriptors: Descriptors,
    /// The fingertip's contact point at the measured pose (forward
    /// kinematics), hand-root frame, m.
    pub tip_in_root_m: Vector3<f64>,
}

/// Everything one tick produces (all per independent dof unless noted).
#[derive(Clone, Debug)]
pub struct TickOutput {
    pub tau_nm: Vec<f64>,
    pub tau_des_nm: Vec<f64>,
    pub q_ref_rad: Vec<f64>,
    pub q_cmd_rad: Vec<f64>,
    pub retreat_rad: Vec<f64>,
    pub integrator: Vec<f64>,
    pub fingers: Vec<FingerState>,
    pub fault: InputFault,
}

struct FingerGeometry {
    name: FingerName,
    dofs: [usize; MAX_FINGER_JOINTS],
    n: usize,
    tip_link: usize,
    tip_in_link: Vector3<f64>,
    /// Index (within the finger) of its abduction dof.
    lateral: Option<usize>,
}

/// The composed tick for one hand.
pub struct ContactTick {
    hand: Hand,
    params: ControlParams,
    predictor: TorquePredictor,
    controller: CompliantController,
    poses: LinkPoses,
    jac: Matrix3xX<f64>,
    fingers: Vec<FingerGeometry>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    last_safe: Vec<f64>,
    /// Per dof: |τ̂| below this reads as no load (the calibration's
    /// no-contact deadband; 0 = none).
    deadband_nm: Vec<f64>,
    out: TickOutput,
    tau_finger: [f64; MAX_FINGER_JOINTS],
}

impl std::fmt::Debug for ContactTick {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContactTick")
            .field("hand", &self.hand.model.name)
            .finish()
    }
}

impl ContactTick {
    pub fn new(hand: Hand, params: ControlParams, predictor: TorquePredictor) -> Result<Self> {
        let m = &hand.model;
        let n = m.dof_count();
        let mut poses = LinkPoses::new(m);
        let rest = m.rest_configuration();
        m.forward(&rest, &mut poses)?;
        let palm_normal = hand.wrist_from_root.rotation.transpose() * Vector3::x();
        let mut fingers = Vec::new();
        for f in &hand.fingers {
            if f.dofs.len() > MAX_FINGER_JOINTS {
                return Err(Error::Dimension {
                    what: "finger joints",
                    expected: MAX_FINGER_JOINTS,
                    got: f.dofs.len(),
                });
            }
            let mut dofs = [0; MAX_FINGER_JOINTS];
            dofs[..f.dofs.len()].copy_from_slice(&f.dofs);
            // The abduction joint: axis along the palm normal at rest.
            let lateral = f.dofs.iter().position(|&d| {
                let j = &m.joints[m.dofs[d].joint];
                let axis = poses.root_from_link[j.child_link].rotation * j.axis;
                axis.dot(&palm_normal).abs() > 0.7
            });
            fingers.push(FingerGeometry {
                name: f.name,
                dofs,
                n: f.dofs.len(),
                tip_link: f.tip_link,
                tip_in_link: Vector3::from(f.tip_in_link),
                lateral: if f.name == FingerName::Thumb {
                    None
                } else {
                    lateral
                },
            });
        }
        let out = TickOutput {
            tau_nm: vec![0.0; n],
            tau_des_nm: vec![0.0; n],
            q_ref_rad: rest.clone(),
            q_cmd_rad: rest.clone(),
            retreat_rad: vec![0.0; n],
            integrator: vec![0.0; n],
            fingers: fingers
                .iter()
                .map(|f| FingerState {
                    name: Some(f.name),
                    ..Default::default()
                })
                .collect(),
            fault: InputFault::default(),
        };
        let mut controller = CompliantController::new(n, params.compliant);
        for g in &fingers {
            if let Some(l) = g.lateral {
                controller.set_lateral(g.dofs[l], true);
            }
        }
        Ok(Self {
            lower: m.dof_lower().collect(),
            upper: m.dof_upper().collect(),
            jac: Matrix3xX::zeros(n),
            controller,
            poses,
            fingers,
            last_safe: rest,
            deadband_nm: vec![0.0; n],
            out,
            predictor,
            params,
            hand,
            tau_finger: [0.0; MAX_FINGER_JOINTS],
        })
    }

    pub fn hand(&self) -> &Hand {
        &self.hand
    }

    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    /// Changes the compliance gains and force target live (validated).
    pub fn set_compliant(&mut self, p: crate::params::CompliantParams) -> Result<()> {
        p.validate("live settings")?;
        self.params.compliant = p;
        self.controller.set_params(p);
        Ok(())
    }

    /// Sets the no-contact deadband per dof (N·m; see
    /// `calibration::deadband`): the tip forces and descriptors are computed
    /// from |τ̂| reduced by it (a soft threshold), so a free finger reads no
    /// force and a load reads its excess. The controller and `tau_nm` keep
    /// the raw estimate (the controller regulates it against τ_des, which a
    /// free finger's noise stays under).
    pub fn set_no_load_deadband(&mut self, deadband_nm: &[f64]) -> Result<()> {
        self.check_dims(&[("no-load deadband", deadband_nm)])?;
        if let Some(&bad) = deadband_nm.iter().find(|d| !(d.is_finite() && **d >= 0.0)) {
            return Err(Error::Parse {
                file: "no-load deadband".into(),
                reason: format!("{bad} N·m is not a non-negative torque"),
            });
        }
        self.deadband_nm.copy_from_slice(deadband_nm);
        Ok(())
    }

    /// Whether `dof` is a finger's abduction joint (it retreats away from
    /// its load, either way).
    pub fn is_lateral(&self, dof: usize) -> bool {
        self.controller.is_lateral(dof)
    }

    pub fn no_load_deadband(&self) -> &[f64] {
        &self.deadband_nm
    }

    /// Clears the controller's integrators and lateral retreat directions
    /// (an e-stop, a reset, a new episode: a retreat wound up before must
    /// not carry over).
    pub fn reset(&mut self) {
        self.controller.reset();
    }

    pub fn output(&self) -> &TickOutput {
        &self.out
    }

    /// One tick. Returns the command to send (inside the joint limits).
    pub fn step(
        &mut self,
        q: &[f64],
        q_dot: &[f64],
        effort_proxy: &[f64],
        q_ref: &[f64],
        dt_s: f64,
    ) -> Result<&[f64]> {
        self.check_dims(&[
            ("q", q),
            ("q_dot", q_dot),
            ("effort proxy", effort_proxy),
            ("q_ref", q_ref),
        ])?;
        let fault = InputFault {
            q: !finite(q),
            q_dot: !finite(q_dot),
            effort_proxy: !finite(effort_proxy),
            q_ref: !finite(q_ref),
        };
        if self.hold_on_fault(fault, dt_s) {
            return Ok(&self.out.q_cmd_rad);
        }
        // G_h: history → τ.
        self.predictor.push(q, q_dot, effort_proxy)?;
        self.predictor.predict(&mut self.out.tau_nm);
        Ok(self.control(q, q_ref, dt_s))
    }

    /// One tick with the joint torque given (an ideal torque sensor, or the
    /// simulator's ground truth) instead of G_h's estimate from the effort
    /// proxy: everything downstream of τ is the same as [`Self::step`].
    pub fn step_with_torque(
        &mut self,
        q: &[f64],
        tau_nm: &[f64],
        q_ref: &[f64],
        dt_s: f64,
    ) -> Result<&[f64]> {
        self.check_dims(&[("q", q), ("tau", tau_nm), ("q_ref", q_ref)])?;
        let fault = InputFault {
            q: !finite(q),
            q_dot: false,
            effort_proxy: !finite(tau_nm),
            q_ref: !finite(q_ref),
        };
        if self.hold_on_fault(fault, dt_s) {
            return Ok(&self.out.q_cmd_rad);
        }
        self.out.tau_nm.copy_from_slice(tau_nm);
        Ok(self.control(q, q_ref, dt_s))
    }

    fn check_dims(&self, inputs: &[(&'static str, &[f64])]) -> Result<()> {
        let n = self.lower.len();
        for &(what, v) in inputs {
            if v.len() != n {
                return Err(Error::Dimension {
                    what,
                    expected: n,
                    got: v.len(),
                });
            }
        }
        Ok(())
    }

    /// Records the input faults; on a fault or a bad Δt the command is the
    /// last safe one and the tick must stop there (returns true).
    fn hold_on_fault(&mut self, fault: InputFault, dt_s: f64) -> bool {
        self.out.fault = fault;
        if fault.any() || !(dt_s.is_finite() && dt_s > 0.0) {
            self.out.q_cmd_rad.copy_from_slice(&self.last_safe);
            return true;
        }
        false
    }

    /// From τ (already in `out.tau_nm`): tip forces, descriptors, τ_des and
    /// the compliant command.
    fn control(&mut self, q: &[f64], q_ref: &[f64], dt_s: f64) -> &[f64] {
        let n = self.lower.len();
        // Geometry at the measured pose.
        let m = &self.hand.model;
        m.forward_unchecked(q, &mut self.poses);
        let f_d = self.params.compliant.force_target_n;
        for (fi, g) in self.fingers.iter().enumerate() {
            let tip = self.poses.point_in_root(g.tip_link, &g.tip_in_link);
            m.point_jacobian_root(&self.poses, g.tip_link, &tip, &mut self.jac);
            let mut jf = FingerJacobian::zeros();
            let mut closing = Vector3::zeros();
            for i in 0..g.n {
                let col = self.jac.column(g.dofs[i]).into_owned();
                jf.set_column(i, &col);
                if Some(i) != g.lateral {
                    closing += col;
                }
                // What the finger senses: |τ̂| less the no-contact
                // deadband (a free finger reads no force). The controller
                // regulates the raw estimate against τ_des, unbiased.
                let t = self.out.tau_nm[g.dofs[i]];
                self.tau_finger[i] = t.signum() * (t.abs() - self.deadband_nm[g.dofs[i]]).max(0.0);
            }
            let tau = &self.tau_finger[..g.n];
            let state = &mut self.out.fingers[fi];
            state.tip = fingertip_force(&jf, g.n, tau);
            state.tip_in_root_m = tip;
            state.descriptors = descriptors(tau, g.lateral);
            // τ_des = |J_linᵀ f_d| with f_d along the tip's closing direction
            // for the flexion joints. The closing direction is nearly
            // orthogonal to a lateral joint's motion (its τ_des would be ≈ 0,
            // so any sideways torque would make it retreat), so its target is
            // f_d along its own motion: |J_col| f_d, a sideways tip force of
            // f_d.
            let dir = if closing.norm() > 1e-9 {
                closing.normalize()
            } else {
                Vector3::zeros()
            };
            for i in 0..g.n {
                let col = jf.column(i);
                self.out.tau_des_nm[g.dofs[i]] = if Some(i) == g.lateral {
                    col.norm() * f_d
                } else {
                    (col.dot(&dir) * f_d).abs()
                };
            }
        }
        self.out.q_ref_rad.copy_from_slice(q_ref);
        self.controller.step(
            q_ref,
            &self.out.tau_nm,
            &self.out.tau_des_nm,
            dt_s,
            &mut self.out.q_cmd_rad,
            &mut self.out.retreat_rad,
        );
        for j in 0..n {
            self.out.q_cmd_rad[j] = self.out.q_cmd_rad[j].clamp(self.lower[j], self.upper[j]);
        }
        self.out
            .integrator
            .copy_from_slice(self.controller.integrator());
        self.last_safe.copy_from_slice(&self.out.q_cmd_rad);
        &self.out.q_cmd_rad
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Seeded random weights in the shipped layout (Table S3 shapes): for tests
/// and benchmarks until calibration ships trained models. Not a predictor of
/// anything.
pub fn synthetic_predictor(hand: &Hand, seed: u64) -> Result<TorquePredictor> {
    let mut rng = retarget::rng::Rng::new(seed);
    let mut groups = Vec::new();
    for (name, queries) in motor_groups(hand) {
        if queries.is_empty() {
            continue;
        }
        let joints = queries[0].len();
        let features = 3 * joints;
        let bytes = if hand.family == retarget::HandFamily::Inspire {
            let widths: &[usize] = if joints == 1 {
                &[64, 32]
            } else {
                &[256, 128, 64]
            };
            synthetic_mlp(&mut rng, 7, features, joints, widths)?
        } else {
            synthetic_lstm(&mut rng, 25, features, joints, 64, 2)?
        };
        let model = TorqueModel::from_safetensors(&bytes, name)?;
        groups.push(Group::new(name, model, queries)?);
    }
    TorquePredictor::new(groups, hand.model.dof_count())
}

fn random(rng: &mut retarget::rng::Rng, n: usize, scale: f64) -> Vec<f32> {
    (0..n).map(|_| (rng.normal() * scale) as f32).collect()
}

fn norm_tensors(
    w: ModelWriter,
    rng: &mut retarget::rng::Rng,
    features: usize,
    outputs: usize,
) -> ModelWriter {
    w.tensor("norm.in_mean", &[features], &random(rng, features, 0.1))
        .tensor("norm.in_std", &[features], &vec![1.0; features])
        .tensor("norm.out_mean", &[outputs], &vec![0.0; outputs])
        .tensor("norm.out_std", &[outputs], &vec![0.1; outputs])
}

pub fn synthetic_mlp(
    rng: &mut retarget::rng::Rng,
    history: usize,
    features: usize,
    outputs: usize,
    widths: &[usize],
) -> Result<Vec<u8>> {
    let mut w = norm_tensors(
        ModelWriter::new(ModelKind::Mlp, history, features, outputs),
        rng,
        features,
        outputs,
    );
    let mut n_in = history * features;
    for (k, &n_out) in widths.iter().chain(std::iter::once(&outputs)).enumerate() {
        let s = (1.0 / n_in as f64).sqrt();
        w = w
            .tensor(
                &format!("mlp.{k}.weight"),
                &[n_out, n_in],
                &random(rng, n_out * n_in, s),
            )
            .tensor(&format!("mlp.{k}.bias"), &[n_out], &random(rng, n_out, 0.1));
        n_in = n_out;
    }
    w.to_bytes()
}

pub fn synthetic_lstm(
    rng: &mut retarget::rng::Rng,
    history: usize,
    features: usize,
    outputs: usize,
    hidden: usize,
    layers: usize,
) -> Result<Vec<u8>> {
    let mut w = norm_tensors(
        ModelWriter::new(ModelKind::Lstm, history, features, outputs),
        rng,
        features,
        outputs,
    )
    .meta("hidden", hidden)
    .meta("layers", layers);
    let s = (1.0 / hidden as f64).sqrt();
    for l in 0..layers {
        let n_in = if l == 0 { features } else { hidden };
        w = w
            .tensor(
                &format!("lstm.{l}.weight_ih"),
                &[4 * hidden, n_in],
                &random(rng, 4 * hidden * n_in, s),
            )
            .tensor(
                &format!("lstm.{l}.weight_hh"),
                &[4 * hidden, hidden],
                &random(rng, 4 * hidden * hidden, s),
            )
            .tensor(
                &format!("lstm.{l}.bias_ih"),
                &[4 * hidden],
                &random(rng, 4 * hidden, 0.1),
            )
            .tensor(
                &format!("lstm.{l}.bias_hh"),
                &[4 * hidden],
                &random(rng, 4 * hidden, 0.1),
            );
    }
    w.tensor(
        "head.weight",
        &[outputs, hidden],
        &random(rng, outputs * hidden, s),
    )
    .tensor("head.bias", &[outputs], &random(rng, outputs, 0.1))
    .to_bytes()
}
