//! 2-D convolution as im2col + one matrix product, with the im2col's own
//! backward (col2im). candle 0.11's CPU conv computes input gradients with a
//! naive loop and fails on a stride-2 conv whose input has an odd height and
//! an even width (27 × 36 inside ResNet-18 at 216 × 288); this path has
//! neither problem: every gradient is a GEMM or the col2im scatter, for any
//! input size. Forward results equal candle's conv2d (checked in the tests).

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

type Result<T> = candle_core::Result<T>;

/// The geometry of one convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Geometry {
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Geometry {
    fn out(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }

    /// Patch length C·k·k.
    fn patch(&self) -> usize {
        self.c * self.k * self.k
    }

    /// Calls `f(column index, input index)` for every in-bounds tap of
    /// sample `n`'s columns (column layout `[L, C·k·k]`, input `[C, H, W]`).
    #[inline]
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize)) {
        let (ho, wo) = self.out();
        let (k, s, p) = (self.k, self.stride, self.pad);
        let patch = self.patch();
        for oy in 0..ho {
            for ox in 0..wo {
                let row = (oy * wo + ox) * patch;
                for c in 0..self.c {
                    for ky in 0..k {
                        let iy = (oy * s + ky) as isize - p as isize;
                        if iy < 0 || iy as usize >= self.h {
                            continue;
                        }
                        let base_in = (c * self.h + iy as usize) * self.w;
                        let base_col = row + (c * k + ky) * k;
                        for kx in 0..k {
                            let ix = (ox * s + kx) as isize - p as isize;
                            if ix >= 0 && (ix as usize) < self.w {
                                f(base_col + kx, base_in + ix as usize);
                            }
                        }
                    }
                }
            }
        }
    }
}

fn f32_slice<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let (a, b) = layout
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg(format!("{op}: input must be contiguous")))?;
    match storage {
        CpuStorage::F32(v) => Ok(&v[a..b]),
        _ => Err(candle_core::Error::Msg(format!("{op}: only f32"))),
    }
}

/// Runs `f(sample, its output chunk)` over the batch on up to two threads
/// (the machines this trains on have two cores; the GEMMs use them too).
fn per_sample(out: &mut [f32], per: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    let n = out.len() / per.max(1);
    if n < 2 || per * n < 1 << 16 {
        for (i, chunk) in out.chunks_mut(per).enumerate() {
            f(i, chunk);
        }
        return;
    }
    let half = n.div_ceil(2);
    let (a, b) = out.split_at_mut(half * per);
    std::thread::scope(|s| {
        s.spawn(|| {
            for (i, chunk) in a.chunks_mut(per).enumerate() {
                f(i, chunk);
            }
        });
        for (i, chunk) in b.chunks_mut(per).enumerate() {
            f(half + i, chunk);
        }
    });
}

/// `[N, C, H, W]` → `[N, L, C·k·k]` patches (zero outside the image).
struct Im2Col(Geometry);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = f32_slice(storage, layout, "im2col")?;
        let (ho, wo) = g.out();
        let per_out = ho * wo * g.patch();
        let per_in = g.c * g.h * g.w;
        let mut out = vec![0f32; g.n * per_out];
        per_sample(&mut out, per_out, |i, cols| {
            let xi = &x[i * per_in..(i + 1) * per_in];
            g.for_each_tap(|c, x_at| cols[c] = xi[x_at]);
        });
        Ok((CpuStorage::F32(out), Shape::from((g.n, ho * wo, g.patch()))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            grad_res.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?,
        ))
    }
}

/// The adjoint of [`Im2Col`]: patches summed back into `[N, C, H, W]`.
struct Col2Im(Geometry);

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols = f32_slice(storage, layout, "col2im")?;
        let (ho, wo) = g.out();
        let per_col = ho * wo * g.patch();
        let per_in = g.c * g.h * g.w;
        let mut out = vec![0f32; g.n * per_in];
        per_sample(&mut out, per_in, |i, dx| {
            let ci = &cols[i * per_col..(i + 1) * per_col];
            g.for_each_tap(|c, x_at| dx[x_at] += ci[c]);
        });
        Ok((CpuStorage::F32(out), Shape::from((g.n, g.c, g.h, g.w))))
    }
}

/// `x` `[N, C, H, W]` convolved with `weight` `[O, C, k, k]` (no bias).
pub fn conv2d(x: &Tensor, weight: &Tensor, stride: usize, pad: usize) -> Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    let (o, c_w, k, k2) = weight.dims4()?;
    if c_w != c || k != k2 {
        candle_core::bail!(
            "conv2d: weight {:?} for input {:?}",
            weight.dims(),
            x.dims()
        );
    }
    let g = Geometry {
        n,
        c,
        h,
        w,
        k,
        stride,
        pad,
    };
    let (ho, wo) = g.out();
    if k == 1 && pad == 0 && stride == 1 {
        // A 1×1 conv is a product over channels, no patches needed.
        let y = weight
            .reshape((o, c))?
            .broadcast_matmul(&x.reshape((n, c, h * w))?)?;
        return y.reshape((n, o, h, w));
    }
    let cols = x.contiguous()?.apply_op1(Im2Col(g))?; // [N, L, P]
    let wt = weight.reshape((o, g.patch()))?.t()?; // [P, O]
    let y = cols.reshape((n * ho * wo, g.patch()))?.matmul(&wt)?; // [N·L, O]
    y.reshape((n, ho * wo, o))?
        .transpose(1, 2)?
        .contiguous()?
        .reshape((n, o, ho, wo))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    #[test]
    fn forward_and_gradients_match_candle_conv() {
        let dev = Device::Cpu;
        // Shapes candle's backward handles (same parity on both axes).
        for (h, w, k, s, p) in [
            (9, 7, 3, 2, 1),
            (8, 8, 7, 2, 3),
            (6, 6, 3, 1, 1),
            (8, 10, 1, 2, 0),
        ] {
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap()).unwrap();
            let wt =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (4, 3, k, k), &dev).unwrap()).unwrap();
            let ours = conv2d(x.as_tensor(), wt.as_tensor(), s, p).unwrap();
            let theirs = x.as_tensor().conv2d(wt.as_tensor(), p, s, 1, 1).unwrap();
            assert!(max_diff(&ours, &theirs) < 1e-4, "{h}×{w} k{k} s{s}");
            let up = Tensor::randn(0f32, 1.0, ours.dims(), &dev).unwrap();
            let g1 = (ours * &up).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (theirs * &up)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [&x, &wt] {
                let d = max_diff(
                    g1.get(v.as_tensor()).unwrap(),
                    g2.get(v.as_tensor()).unwrap(),
                );
                assert!(d < 1e-3, "gradient differs by {d} at {h}×{w} k{k} s{s}");
            }
        }
    }

    #[test]
    fn an_odd_height_even_width_stride_2_conv_trains() {
        // candle's own conv2d backward fails on this shape.
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, 2, 27, 36), &dev).unwrap()).unwrap();
        let wt = Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, 2, 3, 3), &dev).unwrap()).unwrap();
        let y = conv2d(x.as_tensor(), wt.as_tensor(), 2, 1).unwrap();
        assert_eq!(y.dims4().unwrap(), (1, 3, 14, 18));
        let g = y.sum_all().unwrap().backward().unwrap();
        assert_eq!(g.get(x.as_tensor()).unwrap().dims(), &[1, 2, 27, 36]);
    }
}
