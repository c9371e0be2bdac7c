//! The matrix kernels G_h's networks run on: a portable batched product
//! that vectorises, and on x86-64 an AVX2+FMA register-blocked micro-kernel
//! ([`fma_kernel`]) the predictor dispatches to at run time.

/// y[b] = W x[b] for every batch entry. `wt` is Wᵀ, i.e. W column-major:
/// [cols × rows], column c of W contiguous; x and y batch-major with
/// strides `cols` and `rows`. Written as axpy sweeps (y_b += Σ W_c x_b[c],
/// eight columns per sweep so y stays in registers) so the inner loop runs
/// along contiguous rows and vectorises. `FMA` selects fused multiply-adds
/// (only inside the AVX2+FMA build, where they are single instructions).
#[inline(always)]
pub(crate) fn matmul_batch<const FMA: bool>(
    wt: &[f32],
    rows: usize,
    cols: usize,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if FMA && rows.is_multiple_of(16) {
        // Only reached from `run_fma`, i.e. with AVX2 and FMA detected.
        #[allow(unsafe_code)]
        // SAFETY: callers with FMA = true run inside `run_fma`, which is
        // entered only after AVX2 and FMA were detected on this CPU.
        unsafe {
            fma_kernel::matmul(wt, rows, cols, x, batch, y)
        };
        return;
    }
    #[inline(always)]
    fn madd<const FMA: bool>(w: f32, x: f32, acc: f32) -> f32 {
        if FMA { w.mul_add(x, acc) } else { acc + w * x }
    }
    // Columns outermost: each block of eight weight columns is read once per
    // call (from L2 for the 128 KB LSTM layers) and applied to every batch
    // entry while it is in L1; the batch's y rows stay in L1 throughout.
    y[..batch * rows].fill(0.0);
    let mut c = 0;
    while c + 8 <= cols {
        let w = |k: usize| &wt[(c + k) * rows..(c + k + 1) * rows];
        let (w0, w1, w2, w3, w4, w5, w6, w7) = (w(0), w(1), w(2), w(3), w(4), w(5), w(6), w(7));
        for b in 0..batch {
            let a = &x[b * cols + c..b * cols + c + 8];
            let yb = &mut y[b * rows..(b + 1) * rows];
            // Four independent chains of two, summed as a tree: the
            // multiply-add latency, not the loads, bounds a single chain.
            for (r, yv) in yb.iter_mut().enumerate() {
                let s0 = madd::<FMA>(w1[r], a[1], w0[r] * a[0]);
                let s1 = madd::<FMA>(w3[r], a[3], w2[r] * a[2]);
                let s2 = madd::<FMA>(w5[r], a[5], w4[r] * a[4]);
                let s3 = madd::<FMA>(w7[r], a[7], w6[r] * a[6]);
                *yv += (s0 + s1) + (s2 + s3);
            }
        }
        c += 8;
    }
    while c < cols {
        let wc = &wt[c * rows..(c + 1) * rows];
        for b in 0..batch {
            let a = x[b * cols + c];
            for (yv, wv) in y[b * rows..(b + 1) * rows].iter_mut().zip(wc) {
                *yv = madd::<FMA>(*wv, a, *yv);
            }
        }
        c += 1;
    }
}

/// A register-blocked AVX2+FMA micro-kernel: 16 rows × up to six batch
/// entries of y held in registers over the whole inner dimension (twelve
/// accumulators, two weight registers, one broadcast: 15 of the 16), so the
/// weights are streamed once per six queries. The block width is a const
/// parameter so the accumulators stay in registers.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
pub(super) mod fma_kernel {
    use std::arch::x86_64::{
        __m256, _mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_setzero_ps,
        _mm256_storeu_ps,
    };

    /// The most batch entries one block holds in registers.
    const MAX_BLOCK: usize = 6;

    /// y[b] = W x[b]; `wt` column-major [cols × rows], rows a multiple of 16.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn matmul(
        wt: &[f32],
        rows: usize,
        cols: usize,
        x: &[f32],
        batch: usize,
        y: &mut [f32],
    ) {
        assert!(
            rows.is_multiple_of(16)
                && wt.len() >= rows * cols
                && x.len() >= batch * cols
                && y.len() >= batch * rows
        );
        let mut b0 = 0;
        while b0 < batch {
            // Even blocks: 10 queries run as 5 + 5, not 6 + 4.
            let left = batch - b0;
            let blocks = left.div_ceil(MAX_BLOCK);
            let nb = left.div_ceil(blocks);
            let mut r0 = 0;
            while r0 < rows {
                // SAFETY: AVX2 and FMA as for this function; the bounds are
                // asserted above.
                unsafe {
                    match nb {
                        1 => block::<1>(wt, rows, cols, x, b0, r0, y),
                        2 => block::<2>(wt, rows, cols, x, b0, r0, y),
                        3 => block::<3>(wt, rows, cols, x, b0, r0, y),
                        4 => block::<4>(wt, rows, cols, x, b0, r0, y),
                        5 => block::<5>(wt, rows, cols, x, b0, r0, y),
                        _ => block::<6>(wt, rows, cols, x, b0, r0, y),
                    }
                }
                r0 += 16;
            }
            b0 += nb;
        }
    }

    /// Rows r0..r0 + 16 of y for batch entries b0..b0 + NB.
    ///
    /// # Safety
    /// AVX2 and FMA; r0 + 16 ≤ rows, (b0 + NB)·cols ≤ x.len(),
    /// (b0 + NB)·rows ≤ y.len(), rows·cols ≤ wt.len().
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn block<const NB: usize>(
        wt: &[f32],
        rows: usize,
        cols: usize,
        x: &[f32],
        b0: usize,
        r0: usize,
        y: &mut [f32],
    ) {
        let mut acc: [[__m256; 2]; NB] = [[_mm256_setzero_ps(); 2]; NB];
        let xs: [&[f32]; NB] = std::array::from_fn(|j| &x[(b0 + j) * cols..(b0 + j + 1) * cols]);
        for c in 0..cols {
            let base = c * rows + r0;
            // SAFETY: base + 16 ≤ cols·rows ≤ wt.len() (the caller's bounds).
            let (w0, w1) = unsafe {
                (
                    _mm256_loadu_ps(wt.as_ptr().add(base)),
                    _mm256_loadu_ps(wt.as_ptr().add(base + 8)),
                )
            };
            for j in 0..NB {
                let xv = _mm256_broadcast_ss(&xs[j][c]);
                acc[j][0] = _mm256_fmadd_ps(w0, xv, acc[j][0]);
                acc[j][1] = _mm256_fmadd_ps(w1, xv, acc[j][1]);
            }
        }
        for (j, a) in acc.iter().enumerate() {
            let out = &mut y[(b0 + j) * rows + r0..(b0 + j) * rows + r0 + 16];
            // SAFETY: `out` is exactly 16 floats long.
            unsafe {
                _mm256_storeu_ps(out.as_mut_ptr(), a[0]);
                _mm256_storeu_ps(out.as_mut_ptr().add(8), a[1]);
            }
        }
    }
}

/// Row-major [rows × cols] → column-major (the transpose, row-major).
pub(crate) fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2+FMA kernel gives the portable product for every batch size
    /// its blocking splits differently (1–6 in one block, 7–13 in two or
    /// three even blocks).
    #[test]
    fn the_fma_kernel_matches_the_portable_one_for_every_block_width() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"))
            {
                return;
            }
            let mut rng = retarget::rng::Rng::new(5);
            let (rows, cols) = (48, 19);
            let wt: Vec<f32> = (0..rows * cols).map(|_| rng.normal() as f32).collect();
            for batch in 1..=13 {
                let x: Vec<f32> = (0..batch * cols).map(|_| rng.normal() as f32).collect();
                let mut portable = vec![0.0; batch * rows];
                let mut fused = vec![f32::NAN; batch * rows];
                matmul_batch::<false>(&wt, rows, cols, &x, batch, &mut portable);
                #[allow(unsafe_code)]
                // SAFETY: AVX2 and FMA were detected above.
                unsafe {
                    fma_kernel::matmul(&wt, rows, cols, &x, batch, &mut fused)
                };
                for (i, (p, f)) in portable.iter().zip(&fused).enumerate() {
                    assert!(
                        (p - f).abs() <= 1e-4 * (1.0 + p.abs()),
                        "batch {batch}, {i}: {p} vs {f}"
                    );
                }
            }
        }
    }
}
