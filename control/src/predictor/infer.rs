//! Inference: a pooled model batched over its joint sets ([`Group`]) and G_h
//! for one hand over the shared per-dof history ([`TorquePredictor`]), on
//! buffers sized when they are built.

use super::kernels::matmul_batch;
use super::model::{INPUT_CLIP, Network, TorqueModel};
use crate::error::{Error, Result};

pub use retarget::latent::fast_tanh;

#[inline]
pub fn fast_sigmoid(x: f32) -> f32 {
    0.5 + 0.5 * fast_tanh(0.5 * x)
}

/// Scratch buffers for one model evaluated on a batch of queries; all
/// batch-major (query b's slice is contiguous).
#[derive(Clone, Debug)]
struct Scratch {
    /// Normalised inputs: [batch][history][features].
    input: Vec<f32>,
    /// LSTM: per layer the stacked [x; h] input [batch][in + H]; MLP: the
    /// activations of each layer [batch][width], input first.
    stacked: Vec<Vec<f32>>,
    /// LSTM: per layer the gates [batch][4H] and the cell state [batch][H].
    gates: Vec<Vec<f32>>,
    cell: Vec<Vec<f32>>,
    /// [batch][outputs]
    output: Vec<f32>,
}

/// A pooled model and the joint sets it answers for.
#[derive(Clone, Debug)]
pub struct Group {
    pub name: String,
    pub model: TorqueModel,
    /// Each query: the dofs whose [q, q̇, τ̃] make its features, in order; its
    /// outputs are those dofs' torques.
    pub queries: Vec<Vec<usize>>,
    scratch: Scratch,
    batch: usize,
}

impl Group {
    pub fn new(name: &str, model: TorqueModel, queries: Vec<Vec<usize>>) -> Result<Self> {
        for q in &queries {
            if q.len() * 3 != model.features || q.len() != model.outputs {
                return Err(Error::Model {
                    file: name.to_owned(),
                    reason: format!(
                        "a query of {} joints needs a model with {} features and {} outputs; this one has {} and {}",
                        q.len(),
                        q.len() * 3,
                        q.len(),
                        model.features,
                        model.outputs
                    ),
                });
            }
        }
        let batch = queries.len();
        let n = model.history;
        let f = model.features;
        let (stacked, gates, cell) = match &model.network {
            Network::Lstm { layers, hidden, .. } => (
                layers
                    .iter()
                    .map(|l| vec![0.0; batch * (l.n_in + hidden)])
                    .collect(),
                layers
                    .iter()
                    .map(|_| vec![0.0; batch * 4 * hidden])
                    .collect(),
                layers.iter().map(|_| vec![0.0; batch * hidden]).collect(),
            ),
            Network::Mlp(layers) => (
                std::iter::once(vec![0.0; batch * n * f])
                    .chain(layers.iter().map(|d| vec![0.0; batch * d.n_out]))
                    .collect(),
                Vec::new(),
                Vec::new(),
            ),
        };
        let output = vec![0.0; batch * model.outputs];
        Ok(Self {
            name: name.to_owned(),
            scratch: Scratch {
                input: vec![0.0; batch * n * f],
                stacked,
                gates,
                cell,
                output,
            },
            model,
            queries,
            batch,
        })
    }

    /// Runs the network on the inputs already in `scratch.input`, on the
    /// AVX2+FMA build when the CPU has it (detected at run time).
    fn run(&mut self) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                #[allow(unsafe_code)]
                // SAFETY: `run_fma` only needs AVX2 and FMA, just detected on
                // this CPU; its body is safe Rust.
                unsafe {
                    self.run_fma()
                };
                return;
            }
        }
        self.run_impl::<false>();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn run_fma(&mut self) {
        self.run_impl::<true>();
    }

    #[inline(always)]
    fn run_impl<const FMA: bool>(&mut self) {
        let n = self.model.history;
        let f = self.model.features;
        let batch = self.batch;
        let outputs = self.model.outputs;
        let s = &mut self.scratch;
        match &self.model.network {
            Network::Mlp(layers) => {
                s.stacked[0].copy_from_slice(&s.input);
                for (k, d) in layers.iter().enumerate() {
                    let (head, tail) = s.stacked.split_at_mut(k + 1);
                    let x = &head[k];
                    let y = &mut tail[0];
                    matmul_batch::<FMA>(&d.wt, d.n_out, d.n_in, x, batch, y);
                    let last = k + 1 == layers.len();
                    for b in 0..batch {
                        for r in 0..d.n_out {
                            let v = y[b * d.n_out + r] + d.b[r];
                            y[b * d.n_out + r] = if last { v } else { v.max(0.0) };
                        }
                    }
                }
                if let Some(last) = s.stacked.last() {
                    s.output.copy_from_slice(last);
                }
            }
            Network::Lstm {
                layers,
                head,
                hidden,
            } => {
                let h = *hidden;
                for st in &mut s.stacked {
                    st.fill(0.0);
                }
                for c in &mut s.cell {
                    c.fill(0.0);
                }
                for t in 0..n {
                    for (l, layer) in layers.iter().enumerate() {
                        let k = layer.n_in + h;
                        // The input half of the stacked [x; h] vectors.
                        if l == 0 {
                            for b in 0..batch {
                                let src = &s.input[(b * n + t) * f..(b * n + t + 1) * f];
                                s.stacked[0][b * k..b * k + f].copy_from_slice(src);
                            }
                        } else {
                            let (prev, cur) = s.stacked.split_at_mut(l);
                            let pk = layers[l - 1].n_in + h;
                            let pn = layers[l - 1].n_in;
                            for b in 0..batch {
                                let src = &prev[l - 1][b * pk + pn..(b + 1) * pk];
                                cur[0][b * k..b * k + h].copy_from_slice(src);
                            }
                        }
                        let g = &mut s.gates[l];
                        matmul_batch::<FMA>(&layer.wt, 4 * h, k, &s.stacked[l], batch, g);
                        let cell = &mut s.cell[l];
                        let st = &mut s.stacked[l];
                        for b in 0..batch {
                            // The new h is the recurrent half of this layer's
                            // stacked input at the next step.
                            lstm_cell(
                                &g[b * 4 * h..(b + 1) * 4 * h],
                                &layer.b,
                                &mut cell[b * h..(b + 1) * h],
                                &mut st[b * k + layer.n_in..(b + 1) * k],
                            );
                        }
                    }
                }
                let last = layers.len() - 1;
                let k = layers[last].n_in + h;
                let n_in = layers[last].n_in;
                for b in 0..batch {
                    let hb = &s.stacked[last][b * k + n_in..(b + 1) * k];
                    for o in 0..outputs {
                        let mut acc = head.b[o];
                        for (i, hv) in hb.iter().enumerate() {
                            acc += head.wt[i * outputs + o] * hv;
                        }
                        s.output[b * outputs + o] = acc;
                    }
                }
            }
        }
    }
}

/// One LSTM cell update for one query: `gates` (W·[x; h], without bias) and
/// `bias` are [i f g o] × H, `cell` and `h_out` H long. Every slice is cut
/// to its exact length first so the loop has no bounds checks and
/// vectorises.
#[inline(always)]
fn lstm_cell(gates: &[f32], bias: &[f32], cell: &mut [f32], h_out: &mut [f32]) {
    let h = cell.len();
    let (gi, gf, gg, go) = (
        &gates[..h],
        &gates[h..2 * h],
        &gates[2 * h..3 * h],
        &gates[3 * h..4 * h],
    );
    let (bi, bf, bg, bo) = (
        &bias[..h],
        &bias[h..2 * h],
        &bias[2 * h..3 * h],
        &bias[3 * h..4 * h],
    );
    let h_out = &mut h_out[..h];
    for i in 0..h {
        let ig = fast_sigmoid(gi[i] + bi[i]);
        let fg = fast_sigmoid(gf[i] + bf[i]);
        let cand = fast_tanh(gg[i] + bg[i]);
        let og = fast_sigmoid(go[i] + bo[i]);
        let c = fg * cell[i] + ig * cand;
        cell[i] = c;
        h_out[i] = og * fast_tanh(c);
    }
}

/// Per-dof history of [q, q̇, τ̃], newest last, fixed capacity.
#[derive(Clone, Debug)]
struct History {
    capacity: usize,
    /// [capacity][n_dofs][3], ring.
    data: Vec<f64>,
    head: usize,
    len: usize,
    n_dofs: usize,
}

impl History {
    fn new(capacity: usize, n_dofs: usize) -> Self {
        Self {
            capacity,
            data: vec![0.0; capacity * n_dofs * 3],
            head: 0,
            len: 0,
            n_dofs,
        }
    }

    fn push(&mut self, q: &[f64], qd: &[f64], proxy: &[f64]) {
        let base = self.head * self.n_dofs * 3;
        for d in 0..self.n_dofs {
            self.data[base + 3 * d] = q[d];
            self.data[base + 3 * d + 1] = qd[d];
            self.data[base + 3 * d + 2] = proxy[d];
        }
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Sample `age` steps back (0 = newest), feature `k` of `dof`; before
    /// the buffer is full the oldest sample repeats.
    fn get(&self, age: usize, dof: usize, k: usize) -> f64 {
        let age = age.min(self.len.saturating_sub(1));
        let slot = (self.head + self.capacity - 1 - age) % self.capacity;
        self.data[slot * self.n_dofs * 3 + 3 * dof + k]
    }

    /// Sample `age` (fractional) steps back, linearly interpolated between
    /// the two neighbouring samples.
    fn get_interp(&self, age: f64, dof: usize, k: usize) -> f64 {
        let lo = age.floor();
        let frac = age - lo;
        let lo = lo as usize;
        let a = self.get(lo, dof, k);
        if frac <= 0.0 {
            a
        } else {
            a + (self.get(lo + 1, dof, k) - a) * frac
        }
    }
}

/// G_h for one hand: its groups and the shared history.
#[derive(Clone, Debug)]
pub struct TorquePredictor {
    pub groups: Vec<Group>,
    history: History,
    n_dofs: usize,
    /// Control ticks per model step: the model reads its history at the
    /// rate it was calibrated at, `stride` control samples apart
    /// (interpolated when the ratio is not whole).
    stride: f64,
}

impl TorquePredictor {
    pub fn new(groups: Vec<Group>, n_dofs: usize) -> Result<Self> {
        let capacity = groups.iter().map(|g| g.model.history).max().unwrap_or(1);
        for g in &groups {
            if let Some(&d) = g.queries.iter().flatten().find(|&&d| d >= n_dofs) {
                return Err(Error::Dimension {
                    what: "predictor dof index bound",
                    expected: n_dofs,
                    got: d,
                });
            }
        }
        Ok(Self {
            history: History::new(capacity, n_dofs),
            groups,
            n_dofs,
            stride: 1.0,
        })
    }

    /// Runs a model calibrated at `model_rate_hz` in a loop at
    /// `control_rate_hz`: the history is kept at the control rate and each
    /// model step reads the sample `control/model` ticks further back
    /// (linear interpolation between ticks), so the network sees the time
    /// spacing it was trained on. A loop slower than the calibration cannot
    /// supply that history and is refused. Clears the history.
    pub fn set_sample_rates(&mut self, control_rate_hz: f64, model_rate_hz: f64) -> Result<()> {
        let stride = control_rate_hz / model_rate_hz;
        if !(control_rate_hz.is_finite() && model_rate_hz.is_finite() && model_rate_hz > 0.0)
            || stride < 1.0 - 1e-9
        {
            return Err(Error::SampleRate {
                control_hz: control_rate_hz,
                model_hz: model_rate_hz,
            });
        }
        let stride = stride.max(1.0);
        let steps = self
            .groups
            .iter()
            .map(|g| g.model.history)
            .max()
            .unwrap_or(1);
        let capacity = ((steps - 1) as f64 * stride).ceil() as usize + 2;
        self.history = History::new(capacity, self.n_dofs);
        self.stride = stride;
        Ok(())
    }

    /// Control ticks per model step (1 when the rates match).
    pub fn stride(&self) -> f64 {
        self.stride
    }

    /// Appends one sample of joint position (rad), velocity (rad/s) and the
    /// raw effort proxy.
    pub fn push(&mut self, q: &[f64], qd: &[f64], proxy: &[f64]) -> Result<()> {
        for (what, v) in [("q", q), ("q_dot", qd), ("effort proxy", proxy)] {
            if v.len() != self.n_dofs {
                return Err(Error::Dimension {
                    what,
                    expected: self.n_dofs,
                    got: v.len(),
                });
            }
        }
        self.history.push(q, qd, proxy);
        Ok(())
    }

    /// Predicted joint torque (N·m) for every dof a group covers; others 0.
    pub fn predict(&mut self, tau_nm: &mut [f64]) {
        tau_nm.fill(0.0);
        for g in &mut self.groups {
            let n = g.model.history;
            let f = g.model.features;
            for (b, query) in g.queries.iter().enumerate() {
                for t in 0..n {
                    let age = (n - 1 - t) as f64 * self.stride;
                    for (qi, &dof) in query.iter().enumerate() {
                        for k in 0..3 {
                            let i = 3 * qi + k;
                            let raw = self.history.get_interp(age, dof, k) as f32;
                            g.scratch.input[(b * n + t) * f + i] = ((raw - g.model.in_mean[i])
                                / g.model.in_std[i])
                                .clamp(-INPUT_CLIP, INPUT_CLIP);
                        }
                    }
                }
            }
            g.run();
            for (b, query) in g.queries.iter().enumerate() {
                for (o, &dof) in query.iter().enumerate() {
                    let y = g.scratch.output[b * g.model.outputs + o] * g.model.out_std[o]
                        + g.model.out_mean[o];
                    tau_nm[dof] = if y.is_finite() { f64::from(y) } else { 0.0 };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::{synthetic_lstm, synthetic_mlp};

    /// At a control rate k times the calibration's, the model reads every
    /// k-th sample: the same history, the same torque as at the model's rate;
    /// at a fractional ratio it reads the interpolated signal; a slower loop
    /// is refused.
    #[test]
    fn history_is_read_at_the_calibrated_rate() {
        let mut rng = retarget::rng::Rng::new(5);
        let bytes = synthetic_lstm(&mut rng, 6, 3, 1, 8, 2).expect("lstm");
        let model = TorqueModel::from_safetensors(&bytes, "m").expect("model");
        let make = || {
            TorquePredictor::new(
                vec![Group::new("g", model.clone(), vec![vec![0]]).expect("group")],
                1,
            )
            .expect("predictor")
        };
        let signal = |t: f64| [0.5 * (3.0 * t).sin(), 1.5 * (3.0 * t).cos(), 0.3 + 0.2 * t];
        let mut at_model = make();
        let mut tau_model = [0.0];
        for i in 0..=40 {
            let x = signal(i as f64 / 20.0);
            at_model.push(&[x[0]], &[x[1]], &[x[2]]).expect("push");
        }
        at_model.predict(&mut tau_model);
        for (rate, tolerance) in [(100.0, 1e-9f64), (50.0, 2e-3)] {
            let mut fast = make();
            fast.set_sample_rates(rate, 20.0).expect("rates");
            let steps = (40.0 * rate / 20.0) as usize;
            for i in 0..=steps {
                let x = signal(i as f64 / rate);
                fast.push(&[x[0]], &[x[1]], &[x[2]]).expect("push");
            }
            let mut tau = [0.0];
            fast.predict(&mut tau);
            assert!(
                (tau[0] - tau_model[0]).abs() <= tolerance.max(1e-6),
                "{rate} Hz: {} vs {}",
                tau[0],
                tau_model[0]
            );
        }
        let e = make().set_sample_rates(10.0, 20.0).expect_err("slower");
        assert!(e.to_string().contains("calibrated at 20 Hz"), "{e}");
    }

    /// The portable kernel (used on CPUs without AVX2/FMA) and the
    /// dispatched one agree.
    #[test]
    fn portable_and_dispatched_kernels_agree() {
        let mut rng = retarget::rng::Rng::new(11);
        for (bytes, queries) in [
            (
                synthetic_lstm(&mut rng, 25, 3, 1, 64, 2).expect("lstm"),
                (0..10).map(|d| vec![d]).collect::<Vec<_>>(),
            ),
            (
                synthetic_mlp(&mut rng, 7, 6, 2, &[256, 128, 64]).expect("mlp"),
                vec![vec![0, 1], vec![2, 3], vec![4, 5]],
            ),
        ] {
            let model = TorqueModel::from_safetensors(&bytes, "m").expect("model");
            let mut g = Group::new("g", model, queries).expect("group");
            for v in g.scratch.input.iter_mut() {
                *v = rng.normal() as f32;
            }
            g.run();
            let fast = g.scratch.output.clone();
            g.run_impl::<false>();
            for (a, b) in fast.iter().zip(&g.scratch.output) {
                assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
    }
}
