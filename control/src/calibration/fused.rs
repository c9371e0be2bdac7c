//! The LSTM and MLP trainers written out by hand (feature `train`):
//! forward pass, backpropagation (through time, for the LSTM) and AdamW over
//! flat `f32` buffers, every product one strided gemm (nalgebra →
//! matrixmultiply), the LSTM's gates fused into one loop per step. Same
//! arithmetic, layout and tensor names as candle's networks in
//! [`super::train`] (LSTM gate order i, f, g, o; PyTorch's `weight_ih [4h,
//! n_in]`, `weight_hh [4h, h]`, two biases; `mlp.k.weight [out, in]`), which
//! stay the reference its tests compare against; the activations are the
//! runtime predictor's, so the network trained is the one that runs.
//!
//! Why: for the Table S3 shapes (h 64, two layers, 25 steps) candle spends a
//! step in ~16 small tensor ops per layer, each allocating, and trained ≈ 600–
//! 1000 windows/s on two cores — its LSTMs ended their time budget
//! under-fitted and lost to MLPs that had converged. Here a step of 256
//! windows takes ≈ 19 ms against candle's ≈ 400 ms (`cargo bench -p control
//! --features train --bench train`): the products are batched over every
//! step where the recurrence allows (input side, weight gradients) and,
//! once the buffers are sized, a step allocates only the small transposed
//! copies of its ≤ 5-wide operands. The MLPs train ≈ 3× faster
//! than through candle. The batch is split over the machine's cores (one
//! scoped thread per share, gradients summed): training is this module's one
//! job.

use nalgebra::{DMatrixView, DMatrixViewMut};
use retarget::rng::Rng;

/// Named weights: (name, shape, values) — the trainer's snapshot format.
pub(super) type Weights = Vec<(String, Vec<usize>, Vec<f32>)>;

/// C (m × n) = α · op(A) · op(B) + β · C, every matrix row-major; op(A) is
/// m × k (A stored k × m when `a_t`), op(B) k × n (stored n × k when `b_t`).
fn gemm(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: &[f32],
    a_t: bool,
    b: &[f32],
    b_t: bool,
    beta: f32,
    c: &mut [f32],
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        c[..m * n].iter_mut().for_each(|v| *v *= beta);
        return;
    }
    let (ars, acs) = if a_t { (1, m) } else { (k, 1) };
    let (brs, bcs) = if b_t { (1, k) } else { (n, 1) };
    // nalgebra hands products with every side above 5 to matrixmultiply;
    // its own loop for the others mis-steps strided views, so those (the
    // 3-feature input, the 1–2-output head) are done here.
    if m <= SMALL || n <= SMALL || k <= SMALL {
        small_gemm(m, n, k, alpha, a, a_t, b, b_t, beta, c);
        return;
    }
    let a = DMatrixView::from_slice_with_strides(&a[..m * k], m, k, ars, acs);
    let b = DMatrixView::from_slice_with_strides(&b[..k * n], k, n, brs, bcs);
    let mut c = DMatrixViewMut::from_slice_with_strides_mut(&mut c[..m * n], m, n, n, 1);
    c.gemm(alpha, &a, &b, beta);
}

/// [`gemm`] for a product with a side of at most [`SMALL`], with the
/// innermost loop over contiguous memory for the layouts the LSTM uses.
fn small_gemm(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: &[f32],
    a_t: bool,
    b: &[f32],
    b_t: bool,
    beta: f32,
    c: &mut [f32],
) {
    let c = &mut c[..m * n];
    if beta == 0.0 {
        c.fill(0.0);
    } else if beta != 1.0 {
        c.iter_mut().for_each(|v| *v *= beta);
    }
    let axpy = |row: &mut [f32], s: f32, src: &[f32]| {
        for (r, x) in row.iter_mut().zip(src) {
            *r += s * x;
        }
    };
    match (a_t, b_t) {
        (false, false) => {
            for (i, row) in c.chunks_exact_mut(n).enumerate() {
                for q in 0..k {
                    axpy(row, alpha * a[i * k + q], &b[q * n..(q + 1) * n]);
                }
            }
        }
        (true, false) => {
            // c[i, j] += Σ_q a[q, i] b[q, j]: accumulate cᵀ so that the
            // innermost loop runs along a's rows.
            let mut ct = vec![0f32; n * m];
            for q in 0..k {
                let a_row = &a[q * m..(q + 1) * m];
                for (j, ct_row) in ct.chunks_exact_mut(m).enumerate() {
                    axpy(ct_row, alpha * b[q * n + j], a_row);
                }
            }
            for (i, row) in c.chunks_exact_mut(n).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v += ct[j * m + i];
                }
            }
        }
        (false, true) if k <= SMALL => {
            // A short inner dimension (the 3 input features): op(B) is
            // small, lay it out row-major and take the axpy path.
            let mut bt = vec![0f32; k * n];
            for q in 0..k {
                for j in 0..n {
                    bt[q * n + j] = b[j * k + q];
                }
            }
            for (i, row) in c.chunks_exact_mut(n).enumerate() {
                for q in 0..k {
                    axpy(row, alpha * a[i * k + q], &bt[q * n..(q + 1) * n]);
                }
            }
        }
        (false, true) => {
            for (i, row) in c.chunks_exact_mut(n).enumerate() {
                let a_row = &a[i * k..(i + 1) * k];
                for (j, v) in row.iter_mut().enumerate() {
                    let dot: f32 = a_row
                        .iter()
                        .zip(&b[j * k..(j + 1) * k])
                        .map(|(x, y)| x * y)
                        .sum();
                    *v += alpha * dot;
                }
            }
        }
        (true, true) => {
            for (i, row) in c.chunks_exact_mut(n).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    let dot: f32 = (0..k).map(|q| a[q * m + i] * b[j * k + q]).sum();
                    *v += alpha * dot;
                }
            }
        }
    }
}

/// nalgebra's threshold for matrixmultiply.
const SMALL: usize = 5;

// The runtime predictor's activations: its rational tanh (≤ 1e-4 from
// libm's, vectorisable; libm's tanhf, through expm1f, was a quarter of a
// training step) and the sigmoid built on it — so the trained network is
// the one that runs.
use crate::predictor::{fast_sigmoid as sigmoid, fast_tanh as tanh};

/// Where one tensor sits in the flat parameter vector.
#[derive(Clone, Debug)]
struct Slot {
    name: String,
    shape: Vec<usize>,
    offset: usize,
    len: usize,
}

/// Shapes of one network: `layers` LSTM layers of `hidden` units over
/// `features` inputs per step, a linear head to `outputs`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Shape {
    pub features: usize,
    pub hidden: usize,
    pub layers: usize,
    pub outputs: usize,
}

/// Dense layers with a ReLU between them: `inputs` (a flat window) →
/// `widths`… → `outputs`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct MlpShape {
    pub inputs: usize,
    pub widths: Vec<usize>,
    pub outputs: usize,
}

impl MlpShape {
    /// Width after each layer, the input first.
    fn dims(&self) -> Vec<usize> {
        std::iter::once(self.inputs)
            .chain(self.widths.iter().copied())
            .chain(std::iter::once(self.outputs))
            .collect()
    }
}

/// What a [`FusedNet`] is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) enum Arch {
    Lstm(Shape),
    Mlp(MlpShape),
}

impl Arch {
    fn outputs(&self) -> usize {
        match self {
            Self::Lstm(s) => s.outputs,
            Self::Mlp(s) => s.outputs,
        }
    }

    /// Values per window for a history of `n` steps.
    fn window_width(&self, n: usize) -> usize {
        match self {
            Self::Lstm(s) => n * s.features,
            Self::Mlp(s) => s.inputs,
        }
    }
}

impl Shape {
    fn d_in(&self, layer: usize) -> usize {
        if layer == 0 {
            self.features
        } else {
            self.hidden
        }
    }
}

/// Activations of one forward pass over a batch (time-major: step, then
/// window, then unit), kept for the backward pass.
#[derive(Clone, Debug, Default)]
struct Work {
    batch: usize,
    steps: usize,
    /// Inputs, [n · B × f].
    x: Vec<f32>,
    /// Per layer: activated gates [n · B × 4h], cell c, tanh c and h [n · B × h].
    gates: Vec<Vec<f32>>,
    c: Vec<Vec<f32>>,
    tc: Vec<Vec<f32>>,
    h: Vec<Vec<f32>>,
    /// Head outputs for the supervised steps, [k · B × o].
    y: Vec<f32>,
    /// Backward scratch.
    d_gates: Vec<f32>,
    d_seq: Vec<f32>,
    dh_next: Vec<f32>,
    dc_next: Vec<f32>,
    /// MLP: the output of every layer (after its ReLU), [B × width], and
    /// two gradient buffers [B × widest].
    acts: Vec<Vec<f32>>,
    d_a: Vec<f32>,
    d_b: Vec<f32>,
    grads: Vec<f32>,
}

impl Work {
    fn resize(&mut self, arch: &Arch, batch: usize, steps: usize, n_params: usize) {
        if self.batch == batch && self.steps == steps && self.grads.len() == n_params {
            return;
        }
        match arch {
            Arch::Lstm(s) => self.resize_lstm(s, batch, steps, n_params),
            Arch::Mlp(s) => {
                let dims = s.dims();
                let widest = dims.iter().copied().max().unwrap_or(1);
                self.batch = batch;
                self.steps = steps;
                self.x = vec![0.0; batch * s.inputs];
                self.acts = dims[1..].iter().map(|&d| vec![0.0; batch * d]).collect();
                self.y = vec![0.0; batch * s.outputs];
                self.d_a = vec![0.0; batch * widest];
                self.d_b = vec![0.0; batch * widest];
                self.grads = vec![0.0; n_params];
            }
        }
    }

    fn resize_lstm(&mut self, s: &Shape, batch: usize, steps: usize, n_params: usize) {
        let rows = batch * steps;
        let h = s.hidden;
        self.batch = batch;
        self.steps = steps;
        self.x = vec![0.0; rows * s.features];
        self.gates = vec![vec![0.0; rows * 4 * h]; s.layers];
        self.c = vec![vec![0.0; rows * h]; s.layers];
        self.tc = vec![vec![0.0; rows * h]; s.layers];
        self.h = vec![vec![0.0; rows * h]; s.layers];
        self.y = vec![0.0; rows * s.outputs];
        self.d_gates = vec![0.0; rows * 4 * h];
        self.d_seq = vec![0.0; rows * h.max(s.features)];
        self.dh_next = vec![0.0; batch * h];
        self.dc_next = vec![0.0; batch * h];
        self.grads = vec![0.0; n_params];
    }
}

/// One step of one window's cell: activates the pre-activations `gates`
/// (i, f, g, o, each `h` wide) in place and writes c, tanh c and h. Plain
/// loops over equal-length slices, so that they vectorise.
fn cell_forward(
    gates: &mut [f32],
    c_prev: Option<&[f32]>,
    c: &mut [f32],
    tc: &mut [f32],
    h_out: &mut [f32],
) {
    let h = c.len();
    let (gi, rest) = gates.split_at_mut(h);
    let (gf, rest) = rest.split_at_mut(h);
    let (gg, go) = rest.split_at_mut(h);
    let (tc, h_out, go) = (&mut tc[..h], &mut h_out[..h], &mut go[..h]);
    for j in 0..h {
        gi[j] = sigmoid(gi[j]);
        gf[j] = sigmoid(gf[j]);
        gg[j] = tanh(gg[j]);
        go[j] = sigmoid(go[j]);
    }
    match c_prev {
        Some(cp) => {
            let cp = &cp[..h];
            for j in 0..h {
                c[j] = gf[j] * cp[j] + gi[j] * gg[j];
            }
        }
        None => {
            for j in 0..h {
                c[j] = gi[j] * gg[j];
            }
        }
    }
    for j in 0..h {
        tc[j] = tanh(c[j]);
        h_out[j] = go[j] * tc[j];
    }
}

/// The backward step of one window's cell: from the gradient reaching h
/// (`d_seq` from above plus `dh_next` through time) and c (`dc_next`),
/// the pre-activation gradients `d_gates`; `dc_next` becomes the gradient
/// passed to the step before.
fn cell_backward(
    gates: &[f32],
    c_prev: Option<&[f32]>,
    tc: &[f32],
    d_seq: &[f32],
    dh_next: &[f32],
    dc_next: &mut [f32],
    d_gates: &mut [f32],
) {
    let h = dc_next.len();
    let (gi, gf) = (&gates[..h], &gates[h..2 * h]);
    let (gg, go) = (&gates[2 * h..3 * h], &gates[3 * h..4 * h]);
    let (tc, d_seq, dh_next) = (&tc[..h], &d_seq[..h], &dh_next[..h]);
    let (di, rest) = d_gates.split_at_mut(h);
    let (df, rest) = rest.split_at_mut(h);
    let (dg, d_o) = rest.split_at_mut(h);
    let (df, dg, d_o) = (&mut df[..h], &mut dg[..h], &mut d_o[..h]);
    for j in 0..h {
        let dh = d_seq[j] + dh_next[j];
        let dc = dc_next[j] + dh * go[j] * (1.0 - tc[j] * tc[j]);
        di[j] = dc * gg[j] * gi[j] * (1.0 - gi[j]);
        dg[j] = dc * gi[j] * (1.0 - gg[j] * gg[j]);
        d_o[j] = dh * tc[j] * go[j] * (1.0 - go[j]);
        // × c_prev below.
        df[j] = dc * gf[j] * (1.0 - gf[j]);
        dc_next[j] = dc * gf[j];
    }
    match c_prev {
        Some(cp) => {
            let cp = &cp[..h];
            for j in 0..h {
                df[j] *= cp[j];
            }
        }
        None => df.fill(0.0),
    }
}

/// Forward pass of `m` windows of `x` ([m × n × f], window-major, as the
/// dataset lays them out) through the network `p`; fills `w` and returns
/// nothing — the head's outputs for steps `from..n` are in `w.y`
/// (time-major).
fn lstm_forward(
    s: &Shape,
    slots: &[Slot],
    p: &[f32],
    x: &[f32],
    m: usize,
    n: usize,
    from: usize,
    w: &mut Work,
) {
    let (f, h, o) = (s.features, s.hidden, s.outputs);
    for b in 0..m {
        for t in 0..n {
            let src = &x[(b * n + t) * f..(b * n + t + 1) * f];
            w.x[(t * m + b) * f..(t * m + b + 1) * f].copy_from_slice(src);
        }
    }
    let rows = n * m;
    for l in 0..s.layers {
        let d_in = s.d_in(l);
        let [w_ih, w_hh, b_ih, b_hh] = [0, 1, 2, 3].map(|k| {
            let sl = &slots[4 * l + k];
            &p[sl.offset..sl.offset + sl.len]
        });
        let (lower, upper) = w.h.split_at_mut(l);
        let input: &[f32] = if l == 0 {
            &w.x[..rows * f]
        } else {
            &lower[l - 1][..rows * h]
        };
        let hs = &mut upper[0];
        let gates = &mut w.gates[l];
        let (cs, tcs) = (&mut w.c[l], &mut w.tc[l]);
        for r in 0..rows {
            for (j, g) in gates[r * 4 * h..(r + 1) * 4 * h].iter_mut().enumerate() {
                *g = b_ih[j] + b_hh[j];
            }
        }
        gemm(
            rows,
            4 * h,
            d_in,
            1.0,
            input,
            false,
            w_ih,
            true,
            1.0,
            &mut gates[..rows * 4 * h],
        );
        for t in 0..n {
            let (h_prev, h_now) = hs.split_at_mut(t * m * h);
            let g = &mut gates[t * m * 4 * h..(t + 1) * m * 4 * h];
            if t > 0 {
                gemm(
                    m,
                    4 * h,
                    h,
                    1.0,
                    &h_prev[(t - 1) * m * h..],
                    false,
                    w_hh,
                    true,
                    1.0,
                    g,
                );
            }
            let (c_prev, c_now) = cs.split_at_mut(t * m * h);
            for b in 0..m {
                let u = b * h..(b + 1) * h;
                let cp = (t > 0).then(|| &c_prev[(t - 1) * m * h..][u.clone()]);
                cell_forward(
                    &mut g[b * 4 * h..(b + 1) * 4 * h],
                    cp,
                    &mut c_now[u.clone()],
                    &mut tcs[t * m * h..][u.clone()],
                    &mut h_now[u],
                );
            }
        }
    }
    let k = n - from;
    let top = &w.h[s.layers - 1][from * m * h..n * m * h];
    let (hw, hb) = (&slots[4 * s.layers], &slots[4 * s.layers + 1]);
    let y = &mut w.y[..k * m * o];
    for r in 0..k * m {
        y[r * o..(r + 1) * o].copy_from_slice(&p[hb.offset..hb.offset + o]);
    }
    gemm(
        k * m,
        o,
        h,
        1.0,
        top,
        false,
        &p[hw.offset..hw.offset + hw.len],
        true,
        1.0,
        y,
    );
}

/// Backward pass after [`forward`], with the loss gradient for the head's
/// outputs `d_y` ([k · B × o], time-major); accumulates into `w.grads`.
fn lstm_backward(
    s: &Shape,
    slots: &[Slot],
    p: &[f32],
    m: usize,
    n: usize,
    from: usize,
    d_y: &[f32],
    w: &mut Work,
) {
    let (f, h, o) = (s.features, s.hidden, s.outputs);
    let k = n - from;
    let rows = n * m;
    let (hw, hb) = (&slots[4 * s.layers], &slots[4 * s.layers + 1]);
    let top = &w.h[s.layers - 1][from * m * h..n * m * h];
    gemm(
        o,
        h,
        k * m,
        1.0,
        d_y,
        true,
        top,
        false,
        1.0,
        &mut w.grads[hw.offset..hw.offset + hw.len],
    );
    for r in 0..k * m {
        for j in 0..o {
            w.grads[hb.offset + j] += d_y[r * o + j];
        }
    }
    // The gradient reaching the top layer's outputs: from the head only.
    w.d_seq[..from * m * h].fill(0.0);
    gemm(
        k * m,
        h,
        o,
        1.0,
        d_y,
        false,
        &p[hw.offset..hw.offset + hw.len],
        false,
        0.0,
        &mut w.d_seq[from * m * h..rows * h],
    );
    for l in (0..s.layers).rev() {
        let d_in = s.d_in(l);
        let sl: [&Slot; 4] = [0, 1, 2, 3].map(|q| &slots[4 * l + q]);
        let w_ih = &p[sl[0].offset..sl[0].offset + sl[0].len];
        let w_hh = &p[sl[1].offset..sl[1].offset + sl[1].len];
        let (gates, cs, tcs) = (&w.gates[l], &w.c[l], &w.tc[l]);
        w.dh_next.fill(0.0);
        w.dc_next.fill(0.0);
        for t in (0..n).rev() {
            let dg = &mut w.d_gates[t * m * 4 * h..(t + 1) * m * 4 * h];
            let ds = &w.d_seq[t * m * h..(t + 1) * m * h];
            for b in 0..m {
                let u = b * h..(b + 1) * h;
                let cp = (t > 0).then(|| &cs[(t - 1) * m * h..][u.clone()]);
                cell_backward(
                    &gates[(t * m + b) * 4 * h..(t * m + b + 1) * 4 * h],
                    cp,
                    &tcs[t * m * h..][u.clone()],
                    &ds[u.clone()],
                    &w.dh_next[u.clone()],
                    &mut w.dc_next[u],
                    &mut dg[b * 4 * h..(b + 1) * 4 * h],
                );
            }
            if t > 0 {
                gemm(
                    m,
                    h,
                    4 * h,
                    1.0,
                    dg,
                    false,
                    w_hh,
                    false,
                    0.0,
                    &mut w.dh_next,
                );
            }
        }
        // Weight gradients over every step at once.
        let hs = &w.h[l];
        if n > 1 {
            gemm(
                4 * h,
                h,
                (n - 1) * m,
                1.0,
                &w.d_gates[m * 4 * h..rows * 4 * h],
                true,
                hs,
                false,
                1.0,
                &mut w.grads[sl[1].offset..sl[1].offset + sl[1].len],
            );
        }
        let input: &[f32] = if l == 0 {
            &w.x[..rows * f]
        } else {
            &w.h[l - 1][..rows * h]
        };
        gemm(
            4 * h,
            d_in,
            rows,
            1.0,
            &w.d_gates[..rows * 4 * h],
            true,
            input,
            false,
            1.0,
            &mut w.grads[sl[0].offset..sl[0].offset + sl[0].len],
        );
        for r in 0..rows {
            for j in 0..4 * h {
                let d = w.d_gates[r * 4 * h + j];
                w.grads[sl[2].offset + j] += d;
                w.grads[sl[3].offset + j] += d;
            }
        }
        if l > 0 {
            gemm(
                rows,
                h,
                4 * h,
                1.0,
                &w.d_gates[..rows * 4 * h],
                false,
                w_ih,
                false,
                0.0,
                &mut w.d_seq[..rows * h],
            );
        }
    }
}

/// Forward pass of `m` flat windows `x` ([m × inputs]) through the MLP;
/// the outputs are in `w.y` ([m × o]).
fn mlp_forward(s: &MlpShape, slots: &[Slot], p: &[f32], x: &[f32], m: usize, w: &mut Work) {
    let dims = s.dims();
    let layers = dims.len() - 1;
    w.x[..m * s.inputs].copy_from_slice(&x[..m * s.inputs]);
    for k in 0..layers {
        let (d_in, d_out) = (dims[k], dims[k + 1]);
        let (wt, bias) = (&slots[2 * k], &slots[2 * k + 1]);
        let (before, after) = w.acts.split_at_mut(k);
        let input: &[f32] = if k == 0 {
            &w.x[..m * d_in]
        } else {
            &before[k - 1][..m * d_in]
        };
        let out = &mut after[0][..m * d_out];
        for row in out.chunks_exact_mut(d_out) {
            row.copy_from_slice(&p[bias.offset..bias.offset + d_out]);
        }
        gemm(
            m,
            d_out,
            d_in,
            1.0,
            input,
            false,
            &p[wt.offset..wt.offset + wt.len],
            true,
            1.0,
            out,
        );
        if k + 1 < layers {
            out.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    let o = s.outputs;
    w.y[..m * o].copy_from_slice(&w.acts[layers - 1][..m * o]);
}

/// Backward pass after [`mlp_forward`] with the loss gradient `d_y`
/// ([m × o]); accumulates into `w.grads`.
fn mlp_backward(s: &MlpShape, slots: &[Slot], p: &[f32], m: usize, d_y: &[f32], w: &mut Work) {
    let dims = s.dims();
    let layers = dims.len() - 1;
    w.d_a[..m * s.outputs].copy_from_slice(&d_y[..m * s.outputs]);
    for k in (0..layers).rev() {
        let (d_in, d_out) = (dims[k], dims[k + 1]);
        let (wt, bias) = (&slots[2 * k], &slots[2 * k + 1]);
        let input: &[f32] = if k == 0 {
            &w.x[..m * d_in]
        } else {
            &w.acts[k - 1][..m * d_in]
        };
        let grad_out = &w.d_a[..m * d_out];
        gemm(
            d_out,
            d_in,
            m,
            1.0,
            grad_out,
            true,
            input,
            false,
            1.0,
            &mut w.grads[wt.offset..wt.offset + wt.len],
        );
        for row in grad_out.chunks_exact(d_out) {
            for (g, d) in w.grads[bias.offset..bias.offset + d_out]
                .iter_mut()
                .zip(row)
            {
                *g += d;
            }
        }
        if k > 0 {
            let grad_in = &mut w.d_b[..m * d_in];
            gemm(
                m,
                d_in,
                d_out,
                1.0,
                grad_out,
                false,
                &p[wt.offset..wt.offset + wt.len],
                false,
                0.0,
                grad_in,
            );
            // Through the ReLU: its output is the layer below's activation.
            for (g, a) in grad_in.iter_mut().zip(input) {
                if *a <= 0.0 {
                    *g = 0.0;
                }
            }
            std::mem::swap(&mut w.d_a, &mut w.d_b);
        }
    }
}

/// Forward pass of `m` windows (`n` steps; outputs after steps `from..n`,
/// the MLP only the last) into `w.y`, time-major.
fn forward(
    arch: &Arch,
    slots: &[Slot],
    p: &[f32],
    x: &[f32],
    m: usize,
    n: usize,
    from: usize,
    w: &mut Work,
) {
    match arch {
        Arch::Lstm(s) => lstm_forward(s, slots, p, x, m, n, from, w),
        Arch::Mlp(s) => mlp_forward(s, slots, p, x, m, w),
    }
}

/// Backward pass after [`forward`].
fn backward(
    arch: &Arch,
    slots: &[Slot],
    p: &[f32],
    m: usize,
    n: usize,
    from: usize,
    d_y: &[f32],
    w: &mut Work,
) {
    match arch {
        Arch::Lstm(s) => lstm_backward(s, slots, p, m, n, from, d_y, w),
        Arch::Mlp(s) => mlp_backward(s, slots, p, m, d_y, w),
    }
}

/// A regressor (LSTM or MLP) with its AdamW state.
#[derive(Clone, Debug)]
pub(super) struct FusedNet {
    arch: Arch,
    slots: Vec<Slot>,
    params: Vec<f32>,
    adam_m: Vec<f32>,
    adam_v: Vec<f32>,
    adam_t: i32,
    /// One workspace per thread.
    work: Vec<Work>,
    threads: usize,
}

/// AdamW constants (candle's defaults, as the candle trainer used).
const BETA1: f32 = 0.9;
const BETA2: f32 = 0.999;
const EPS: f32 = 1e-8;

impl FusedNet {
    /// A network initialised as the candle trainer initialises one: LSTM
    /// weights normal of scale 1/√h with forget-gate bias 1; MLP weights He
    /// normal (scale √(2 / fan-in)), biases 0.
    pub fn new(arch: Arch, rng: &mut Rng) -> Self {
        let mut slots = Vec::new();
        let mut offset = 0;
        let mut push = |name: String, dims: Vec<usize>| {
            let len = dims.iter().product();
            slots.push(Slot {
                name,
                shape: dims,
                offset,
                len,
            });
            offset += len;
        };
        match &arch {
            Arch::Lstm(shape) => {
                let h = shape.hidden;
                for l in 0..shape.layers {
                    push(format!("lstm.{l}.weight_ih"), vec![4 * h, shape.d_in(l)]);
                    push(format!("lstm.{l}.weight_hh"), vec![4 * h, h]);
                    push(format!("lstm.{l}.bias_ih"), vec![4 * h]);
                    push(format!("lstm.{l}.bias_hh"), vec![4 * h]);
                }
                push("head.weight".into(), vec![shape.outputs, h]);
                push("head.bias".into(), vec![shape.outputs]);
            }
            Arch::Mlp(shape) => {
                let dims = shape.dims();
                for k in 0..dims.len() - 1 {
                    push(format!("mlp.{k}.weight"), vec![dims[k + 1], dims[k]]);
                    push(format!("mlp.{k}.bias"), vec![dims[k + 1]]);
                }
            }
        }
        let total = offset;
        let mut params = vec![0f32; total];
        // Drawn in slot order, as the candle trainer draws its variables.
        for sl in &slots {
            let dst = &mut params[sl.offset..sl.offset + sl.len];
            let scale = match &arch {
                Arch::Lstm(shape) => 1.0 / (shape.hidden as f64).sqrt(),
                Arch::Mlp(_) => (2.0 / sl.shape.get(1).copied().unwrap_or(1) as f64).sqrt(),
            };
            if sl.name.ends_with("weight")
                || sl.name.ends_with("weight_ih")
                || sl.name.ends_with("weight_hh")
            {
                dst.iter_mut()
                    .for_each(|v| *v = (rng.normal() * scale) as f32);
            } else if let (Arch::Lstm(shape), true) = (&arch, sl.name.ends_with("bias_ih")) {
                dst[shape.hidden..2 * shape.hidden].fill(1.0);
            }
        }
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 8);
        Self {
            arch,
            slots,
            params,
            adam_m: vec![0.0; total],
            adam_v: vec![0.0; total],
            adam_t: 0,
            work: Vec::new(),
            threads,
        }
    }

    pub fn params(&self) -> usize {
        self.params.len()
    }

    /// The first step with an output: `from` for the LSTM, the last step
    /// for the MLP (it has one output per window).
    fn first_output(&self, n: usize, from: usize) -> usize {
        match self.arch {
            Arch::Lstm(_) => from,
            Arch::Mlp(_) => n - 1,
        }
    }

    /// Splits batches over at most this many threads (1: none).
    #[cfg(test)]
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    pub fn snapshot(&self) -> Weights {
        self.slots
            .iter()
            .map(|sl| {
                (
                    sl.name.clone(),
                    sl.shape.clone(),
                    self.params[sl.offset..sl.offset + sl.len].to_vec(),
                )
            })
            .collect()
    }

    pub fn restore(&mut self, weights: &Weights) {
        for (sl, (_, _, w)) in self.slots.iter().zip(weights) {
            self.params[sl.offset..sl.offset + sl.len].copy_from_slice(w);
        }
    }

    /// Shares of a batch of `m` windows, one per thread, ≥ 32 windows each.
    fn shares(&self, m: usize) -> Vec<(usize, usize)> {
        let parts = self.threads.min(m.div_ceil(32)).max(1);
        let per = m.div_ceil(parts);
        (0..parts)
            .map(|i| (i * per, ((i + 1) * per).min(m)))
            .filter(|(a, b)| b > a)
            .collect()
    }

    fn ensure_work(&mut self, shares: &[(usize, usize)], n: usize) {
        let np = self.params.len();
        if self.work.len() < shares.len() {
            self.work.resize_with(shares.len(), Work::default);
        }
        for (w, &(a, b)) in self.work.iter_mut().zip(shares) {
            w.resize(&self.arch, b - a, n, np);
        }
    }

    /// Head outputs for steps `from..n` of `m` normalised windows `x`
    /// ([m × n × f]), window-major: [m × (n − from) × o].
    pub fn predict(&mut self, x: &[f32], m: usize, n: usize, from: usize) -> Vec<f32> {
        let from = self.first_output(n, from);
        let (f, o) = (self.arch.window_width(n), self.arch.outputs());
        let k = n - from;
        let mut out = vec![0f32; m * k * o];
        let batch = 512;
        let mut start = 0;
        while start < m {
            let len = batch.min(m - start);
            let shares = self.shares(len);
            self.ensure_work(&shares, n);
            let (s, slots, p) = (&self.arch, &self.slots, &self.params);
            std::thread::scope(|scope| {
                for (w, &(a, b)) in self.work.iter_mut().zip(&shares) {
                    let xs = &x[(start + a) * f..(start + b) * f];
                    scope.spawn(move || forward(s, slots, p, xs, b - a, n, from, w));
                }
            });
            for (w, &(a, b)) in self.work.iter().zip(&shares) {
                let mm = b - a;
                for t in 0..k {
                    for r in 0..mm {
                        let dst = ((start + a + r) * k + t) * o;
                        out[dst..dst + o]
                            .copy_from_slice(&w.y[(t * mm + r) * o..(t * mm + r + 1) * o]);
                    }
                }
            }
            start += len;
        }
        out
    }

    /// One AdamW step on the mean squared error of the head's outputs after
    /// steps `from..n` against `y` ([m × (n − from) × o], window-major);
    /// returns that loss.
    pub fn train_step(
        &mut self,
        x: &[f32],
        y: &[f32],
        m: usize,
        n: usize,
        from: usize,
        learning_rate: f64,
        weight_decay: f64,
    ) -> f64 {
        debug_assert!(
            matches!(self.arch, Arch::Lstm(_)) || from + 1 == n,
            "an MLP has one output per window"
        );
        if m == 0 {
            return f64::NAN;
        }
        let from = self.first_output(n, from);
        let (f, o) = (self.arch.window_width(n), self.arch.outputs());
        let k = n - from;
        let shares = self.shares(m);
        self.ensure_work(&shares, n);
        let scale = 2.0 / (m * k * o) as f32;
        let (s, slots, p) = (&self.arch, &self.slots, &self.params);
        let losses: Vec<f64> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .work
                .iter_mut()
                .zip(&shares)
                .map(|(w, &(a, b))| {
                    let xs = &x[a * f..b * f];
                    let ys = &y[a * k * o..b * k * o];
                    scope.spawn(move || {
                        squared_error_gradient(s, slots, p, xs, ys, b - a, n, from, scale, w)
                    })
                })
                .collect();
            // A share that panicked must not leave half a gradient behind.
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        let loss = losses.iter().sum::<f64>() / (m * k * o) as f64;
        // Sum the shares' gradients into the first, then AdamW.
        let (first, rest) = self.work.split_at_mut(1);
        for w in rest.iter().take(shares.len().saturating_sub(1)) {
            for (g, r) in first[0].grads.iter_mut().zip(&w.grads) {
                *g += r;
            }
        }
        self.adam_t += 1;
        let lr = learning_rate as f32;
        // As candle computes it: at lr ≤ 2e-3 and decay 1e-5 the factor
        // rounds to 1.0 in f32 (in both trainers) — in effect no decay.
        let decay = 1.0 - lr * weight_decay as f32;
        let c1 = 1.0 - BETA1.powi(self.adam_t);
        let c2 = 1.0 - BETA2.powi(self.adam_t);
        for (((p, &g), m1), v1) in self
            .params
            .iter_mut()
            .zip(&first[0].grads)
            .zip(&mut self.adam_m)
            .zip(&mut self.adam_v)
        {
            *m1 = BETA1 * *m1 + (1.0 - BETA1) * g;
            *v1 = BETA2 * *v1 + (1.0 - BETA2) * g * g;
            *p *= decay;
            *p -= lr * (*m1 / c1) / ((*v1 / c2).sqrt() + EPS);
        }
        loss
    }

    /// The loss of one batch and its gradient, without a step (tests).
    #[cfg(test)]
    fn gradient(
        &mut self,
        x: &[f32],
        y: &[f32],
        m: usize,
        n: usize,
        from: usize,
    ) -> (f64, Vec<f32>) {
        let (f, o) = (self.arch.window_width(n), self.arch.outputs());
        let k = n - from;
        self.ensure_work(&[(0, m)], n);
        let w = &mut self.work[0];
        let scale = 2.0 / (m * k * o) as f32;
        let sum = squared_error_gradient(
            &self.arch,
            &self.slots,
            &self.params,
            &x[..m * f],
            &y[..m * k * o],
            m,
            n,
            from,
            scale,
            w,
        );
        (sum / (m * k * o) as f64, w.grads.clone())
    }
}

/// Forward and backward pass of `m` windows against `y` ([m × k × o],
/// window-major): the gradient of `scale` × the summed squared error lands
/// in `w.grads` (overwritten); returns the summed squared error.
fn squared_error_gradient(
    arch: &Arch,
    slots: &[Slot],
    p: &[f32],
    x: &[f32],
    y: &[f32],
    m: usize,
    n: usize,
    from: usize,
    scale: f32,
    w: &mut Work,
) -> f64 {
    let o = arch.outputs();
    let k = n - from;
    forward(arch, slots, p, x, m, n, from, w);
    // d loss / d y, time-major, into the head buffer.
    let mut loss = 0f64;
    for t in 0..k {
        for r in 0..m {
            for j in 0..o {
                let e = w.y[(t * m + r) * o + j] - y[(r * k + t) * o + j];
                loss += f64::from(e * e);
                w.y[(t * m + r) * o + j] = scale * e;
            }
        }
    }
    w.grads.fill(0.0);
    let d_y = std::mem::take(&mut w.y);
    backward(arch, slots, p, m, n, from, &d_y[..k * m * o], w);
    w.y = d_y;
    loss
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(
        rng: &mut Rng,
        m: usize,
        n: usize,
        f: usize,
        k: usize,
        o: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let x = (0..m * n * f).map(|_| rng.normal() as f32).collect();
        let y = (0..m * k * o).map(|_| rng.normal() as f32).collect();
        (x, y)
    }

    /// Every layout of the product, small sides and large, against the
    /// definition.
    #[test]
    fn gemm_is_the_product_in_every_layout() {
        let mut rng = Rng::new(8);
        for (m, n, k) in [(7, 9, 3), (3, 8, 40), (12, 2, 9), (33, 17, 21), (4, 4, 4)] {
            for (a_t, b_t) in [(false, false), (true, false), (false, true), (true, true)] {
                let a: Vec<f32> = (0..m * k).map(|_| rng.normal() as f32).collect();
                let b: Vec<f32> = (0..k * n).map(|_| rng.normal() as f32).collect();
                let c0: Vec<f32> = (0..m * n).map(|_| rng.normal() as f32).collect();
                let mut c = c0.clone();
                gemm(m, n, k, 0.5, &a, a_t, &b, b_t, 2.0, &mut c);
                for i in 0..m {
                    for j in 0..n {
                        let dot: f32 = (0..k)
                            .map(|q| {
                                let av = if a_t { a[q * m + i] } else { a[i * k + q] };
                                let bv = if b_t { b[j * k + q] } else { b[q * n + j] };
                                av * bv
                            })
                            .sum();
                        let want = 0.5 * dot + 2.0 * c0[i * n + j];
                        let got = c[i * n + j];
                        assert!(
                            (got - want).abs() < 1e-4 * (1.0 + want.abs()),
                            "{m}×{n}×{k} a_t {a_t} b_t {b_t} at ({i}, {j}): {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    /// Backpropagation through time agrees with central differences of the
    /// loss, for every kind of tensor (both layers, both biases, the head).
    #[test]
    fn gradients_match_finite_differences() {
        let shape = Shape {
            features: 3,
            hidden: 6,
            layers: 2,
            outputs: 2,
        };
        let mut rng = Rng::new(3);
        let mut net = FusedNet::new(Arch::Lstm(shape), &mut rng);
        let (m, n, from) = (7, 5, 2);
        let (x, y) = data(&mut rng, m, n, 3, n - from, 2);
        let (_, grad) = net.gradient(&x, &y, m, n, from);
        let loss_at = |net: &mut FusedNet| net.gradient(&x, &y, m, n, from).0;
        let mut checked = 0;
        for sl in net.slots.clone() {
            for idx in [0, sl.len / 2, sl.len - 1] {
                let i = sl.offset + idx;
                let eps = 1e-2f32;
                let p0 = net.params[i];
                net.params[i] = p0 + eps;
                let up = loss_at(&mut net);
                net.params[i] = p0 - eps;
                let down = loss_at(&mut net);
                net.params[i] = p0;
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let analytic = f64::from(grad[i]);
                let tol = 2e-3 + 0.03 * numeric.abs().max(analytic.abs());
                assert!(
                    (numeric - analytic).abs() < tol,
                    "{}[{idx}]: analytic {analytic:.6}, numeric {numeric:.6}",
                    sl.name
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 3 * net.slots.len());
    }

    /// The MLP's backward pass too (a pre-activation within a step of a
    /// ReLU's kink would spoil a difference; none does for this seed).
    #[test]
    fn mlp_gradients_match_finite_differences() {
        let arch = Arch::Mlp(MlpShape {
            inputs: 12,
            widths: vec![9, 7],
            outputs: 2,
        });
        let mut rng = Rng::new(6);
        let mut net = FusedNet::new(arch, &mut rng);
        let (m, n) = (11, 4);
        let (x, y) = data(&mut rng, m, n, 3, 1, 2);
        let (_, grad) = net.gradient(&x, &y, m, n, n - 1);
        let (mut checked, mut missed) = (0, Vec::new());
        for sl in net.slots.clone() {
            for idx in [0, sl.len / 3, sl.len / 2, sl.len - 1] {
                let i = sl.offset + idx;
                let eps = 1e-3f32;
                let p0 = net.params[i];
                net.params[i] = p0 + eps;
                let up = net.gradient(&x, &y, m, n, n - 1).0;
                net.params[i] = p0 - eps;
                let down = net.gradient(&x, &y, m, n, n - 1).0;
                net.params[i] = p0;
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let analytic = f64::from(grad[i]);
                if (numeric - analytic).abs() > 2e-3 + 0.03 * numeric.abs().max(analytic.abs()) {
                    missed.push(format!("{}[{idx}]: {analytic:.5} vs {numeric:.5}", sl.name));
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 4 * net.slots.len());
        assert!(missed.is_empty(), "{missed:?}");
    }

    /// Splitting a batch over threads changes neither the outputs nor the
    /// step.
    #[test]
    fn threads_do_not_change_the_arithmetic() {
        let shape = Shape {
            features: 3,
            hidden: 8,
            layers: 2,
            outputs: 1,
        };
        let mut rng = Rng::new(4);
        let mut one = FusedNet::new(Arch::Lstm(shape), &mut rng);
        one.set_threads(1);
        let mut two = one.clone();
        two.set_threads(2);
        let (m, n, from) = (96, 6, 3);
        let (x, y) = data(&mut rng, m, n, 3, n - from, 1);
        assert_eq!(two.shares(m).len(), 2);
        let la = one.train_step(&x, &y, m, n, from, 1e-2, 1e-5);
        let lb = two.train_step(&x, &y, m, n, from, 1e-2, 1e-5);
        assert!((la - lb).abs() < 1e-6 * la.abs().max(1.0), "{la} vs {lb}");
        for (a, b) in one.params.iter().zip(&two.params) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let pa = one.predict(&x, m, n, n - 1);
        let pb = two.predict(&x, m, n, n - 1);
        for (a, b) in pa.iter().zip(&pb) {
            assert!((a - b).abs() < 1e-5);
        }
    }
}
