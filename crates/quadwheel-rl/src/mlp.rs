//! Dense multi-layer perceptron (Linear + ELU) with hand-written forward/backward on the `gemm` crate,
//! flat parameter/gradient buffers, Adam (torch semantics) and global gradient-norm clipping.
//!
//! Layout conventions (all row-major `f32`):
//! - a batch of inputs is `[batch x in]`, outputs `[batch x out]`;
//! - layer `l` owns `W_l` stored `[in_l x out_l]` (so `Y = X W + b`) followed by `b_l` `[out_l]` in the flat
//!   parameter buffer; gradients use the same layout.
//!
//! The network math sits behind the [`MlpBackend`] trait so that another backend (e.g. a GPU one) can be added
//! without touching PPO. [`CpuMlp`] is the CPU implementation; every GEMM runs single-threaded
//! (`gemm::Parallelism::None`), parallelism comes from fixed chunks of the batch run as rayon tasks (and
//! from running independent networks side by side), which keeps results independent of the thread count.

use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// Exponential linear unit, `x > 0 ? x : exp(x) - 1` (alpha 1, as torch's default).
    #[default]
    Elu,
    /// Rectified linear unit.
    Relu,
    /// Hyperbolic tangent.
    Tanh,
}

/// Shape of an MLP: `sizes = [in, h1, ..., hn, out]`, hidden activation, linear output.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpSpec {
    /// Layer widths including input and output.
    pub sizes: Vec<usize>,
    /// Activation after every hidden layer (the output layer is linear).
    pub activation: Activation,
}

impl MlpSpec {
    /// `in -> hidden... -> out` with the given activation.
    pub fn new(input: usize, hidden: &[usize], output: usize, activation: Activation) -> Self {
        let mut sizes = Vec::with_capacity(hidden.len() + 2);
        sizes.push(input);
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        Self { sizes, activation }
    }
    /// Number of linear layers.
    pub fn num_layers(&self) -> usize {
        self.sizes.len().saturating_sub(1)
    }
    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }
    /// Output width.
    pub fn output_dim(&self) -> usize {
        *self.sizes.last().unwrap_or(&0)
    }
    /// Total number of parameters (weights and biases).
    pub fn num_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }
    /// `(weight_offset, bias_offset)` of layer `l` in the flat parameter buffer.
    pub fn layer_offsets(&self, l: usize) -> (usize, usize) {
        let mut off = 0;
        for w in self.sizes.windows(2).take(l) {
            off += w[0] * w[1] + w[1];
        }
        (off, off + self.sizes[l] * self.sizes[l + 1])
    }
}

/// The network math interface used by PPO. Implementations keep whatever intermediate state the backward pass
/// needs from the latest [`forward`](MlpBackend::forward).
pub trait MlpBackend: Send {
    /// Network shape.
    fn spec(&self) -> &MlpSpec;
    /// A boxed copy (parameters included).
    fn clone_box(&self) -> Box<dyn MlpBackend>;
    /// Performance hint: rows pushed through all layers at once (backends may ignore it).
    fn set_row_block(&mut self, _rows: usize) {}
    /// Performance hint: rows per parallel chunk of a batch (backends may ignore it).
    fn set_chunk_rows(&mut self, _rows: usize) {}
    /// Flat parameters (layout in the module docs).
    fn params(&self) -> &[f32];
    /// Mutable flat parameters.
    fn params_mut(&mut self) -> &mut [f32];
    /// Flat gradients of the latest [`backward`](MlpBackend::backward).
    fn grads(&self) -> &[f32];
    /// Mutable flat gradients (e.g. for clipping).
    fn grads_mut(&mut self) -> &mut [f32];
    /// Parameters and gradients at once (for the optimiser).
    fn params_and_grads(&mut self) -> (&mut [f32], &[f32]);
    /// Forward `input` `[batch x in]`; returns the output `[batch x out]`.
    fn forward(&mut self, input: &[f32], batch: usize) -> &[f32];
    /// Backward through the latest forward (same `input` and `batch`), given `grad_out = dL/dY`
    /// `[batch x out]`. Overwrites [`grads`](MlpBackend::grads). The input gradient is not computed.
    fn backward(&mut self, input: &[f32], grad_out: &[f32], batch: usize);
}

/// Safe wrapper over `gemm::gemm` for contiguous row-major matrices:
/// `dst[m x n] = op(lhs)[m x k] * op(rhs)[k x n]`, where `op` is an optional transpose of the stored matrix
/// (`lhs_t`: lhs is stored `[k x m]`; `rhs_t`: rhs is stored `[n x k]`).
///
/// # Panics
/// If any slice is shorter than its dimensions require.
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    m: usize,
    n: usize,
    k: usize,
    lhs_t: bool,
    rhs_t: bool,
) {
    matmul_acc(dst, lhs, rhs, m, n, k, lhs_t, rhs_t, false)
}

/// As [`matmul`], but `dst += op(lhs) op(rhs)` when `accumulate`.
///
/// # Panics
/// If any slice is shorter than its dimensions require.
#[allow(unsafe_code)]
#[allow(clippy::too_many_arguments)]
pub fn matmul_acc(
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    m: usize,
    n: usize,
    k: usize,
    lhs_t: bool,
    rhs_t: bool,
    accumulate: bool,
) {
    assert!(dst.len() >= m * n, "matmul: dst too short");
    assert!(lhs.len() >= m * k, "matmul: lhs too short");
    assert!(rhs.len() >= k * n, "matmul: rhs too short");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    let (lhs_cs, lhs_rs) = if lhs_t {
        (m as isize, 1)
    } else {
        (1, k as isize)
    };
    let (rhs_cs, rhs_rs) = if rhs_t {
        (k as isize, 1)
    } else {
        (1, n as isize)
    };
    // SAFETY: the asserts above guarantee every element addressed by (m, n, k) and the strides lies inside the
    // slices (dst: i*n + j < m*n; lhs: i*k + p or p*m + i < m*k; rhs: p*n + j or j*k + p < k*n); dst is
    // borrowed mutably so it cannot alias lhs/rhs; an initialised slice is valid for read_dst.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Vectorisable `exp(x)` for `x <= 0` (inputs are clamped to `[-87, 0]`); relative error ~2e-7.
#[inline(always)]
pub fn fast_exp_neg(x: f32) -> f32 {
    let x = x.clamp(-87.0, 0.0);
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: round-to-nearest trick
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = x - n * LN2_HI - n * LN2_LO;
    // exp(r) for |r| <= ln2/2, degree-6 Taylor/minimax-like polynomial.
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (0.166_666_67
                    + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    // t's mantissa holds 2^22 + n: build 2^n from it with integer ops only (vectorises; no float->int cast).
    let bits = t.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23;
    p * f32::from_bits(bits)
}

#[inline(always)]
fn act_fwd(a: Activation, z: f32) -> f32 {
    match a {
        Activation::Elu => {
            let e = fast_exp_neg(z) - 1.0;
            if z > 0.0 {
                z
            } else {
                e
            }
        }
        Activation::Relu => z.max(0.0),
        Activation::Tanh => z.tanh(),
    }
}

/// Derivative expressed through the activation's output `y`.
#[inline(always)]
fn act_grad_from_output(a: Activation, y: f32) -> f32 {
    match a {
        // y = exp(z) - 1 for z <= 0, so exp(z) = y + 1.
        Activation::Elu => {
            if y > 0.0 {
                1.0
            } else {
                y + 1.0
            }
        }
        Activation::Relu => {
            if y > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        Activation::Tanh => 1.0 - y * y,
    }
}

/// `exp(min(z, 0)) - 1` selected against `z` (ELU) on SIMD registers; same algorithm as [`fast_exp_neg`].
#[inline(always)]
fn elu_simd<S: pulp::Simd>(s: S, z: S::f32s) -> S::f32s {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const MAGIC: f32 = 12_582_912.0;
    let x = s.min_f32s(s.max_f32s(z, s.splat_f32s(-87.0)), s.splat_f32s(0.0));
    let t = s.mul_add_f32s(x, s.splat_f32s(LOG2E), s.splat_f32s(MAGIC));
    let n = s.sub_f32s(t, s.splat_f32s(MAGIC));
    let r = s.mul_add_f32s(n, s.splat_f32s(-LN2_HI), x);
    let r = s.mul_add_f32s(n, s.splat_f32s(-LN2_LO), r);
    let mut p = s.splat_f32s(0.001_388_889);
    for c in [0.008_333_334f32, 0.041_666_668, 0.166_666_67, 0.5, 1.0, 1.0] {
        p = s.mul_add_f32s(p, r, s.splat_f32s(c));
    }
    let bits = s.wrapping_dyn_shl_u32s(
        s.sub_u32s(s.transmute_u32s_f32s(t), s.splat_u32s(0x4B40_0000 - 127)),
        s.splat_u32s(23),
    );
    let em1 = s.sub_f32s(
        s.mul_f32s(p, s.transmute_f32s_u32s(bits)),
        s.splat_f32s(1.0),
    );
    s.select_f32s(s.greater_than_f32s(z, s.splat_f32s(0.0)), z, em1)
}

struct BiasElu<'a> {
    y: &'a mut [f32],
    b: &'a [f32],
}

impl pulp::WithSimd for BiasElu<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, s: S) {
        let n = self.b.len();
        let (bh, bt) = S::as_simd_f32s(self.b);
        for row in self.y.chunks_exact_mut(n) {
            let (yh, yt) = S::as_mut_simd_f32s(row);
            for (y, &b) in yh.iter_mut().zip(bh) {
                *y = elu_simd(s, s.add_f32s(*y, b));
            }
            for (y, &b) in yt.iter_mut().zip(bt) {
                *y = act_fwd(Activation::Elu, *y + b);
            }
        }
    }
}

fn bias_act_rows(y: &mut [f32], b: &[f32], act: Option<Activation>) {
    let n = b.len();
    if act == Some(Activation::Elu) {
        pulp::Arch::new().dispatch(BiasElu { y, b });
        return;
    }
    match act {
        None => {
            for row in y.chunks_exact_mut(n) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v += bb;
                }
            }
        }
        Some(Activation::Elu) => {
            for row in y.chunks_exact_mut(n) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v = act_fwd(Activation::Elu, *v + bb);
                }
            }
        }
        Some(a) => {
            for row in y.chunks_exact_mut(n) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v = act_fwd(a, *v + bb);
                }
            }
        }
    }
}

/// `d *= act'(y)` row by row, and `db (+)= column sums of the result`.
fn mul_act_grad_colsum(d: &mut [f32], y: &[f32], a: Activation, db: &mut [f32], accumulate: bool) {
    let n = db.len();
    if !accumulate {
        db.fill(0.0);
    }
    match a {
        Activation::Elu => {
            for (dr, yr) in d.chunks_exact_mut(n).zip(y.chunks_exact(n)) {
                for ((g, &yy), b) in dr.iter_mut().zip(yr).zip(db.iter_mut()) {
                    *g *= act_grad_from_output(Activation::Elu, yy);
                    *b += *g;
                }
            }
        }
        _ => {
            for (dr, yr) in d.chunks_exact_mut(n).zip(y.chunks_exact(n)) {
                for ((g, &yy), b) in dr.iter_mut().zip(yr).zip(db.iter_mut()) {
                    *g *= act_grad_from_output(a, yy);
                    *b += *g;
                }
            }
        }
    }
}

fn col_sum_acc(dst: &mut [f32], m: &[f32], accumulate: bool) {
    let n = dst.len();
    if !accumulate {
        dst.fill(0.0);
    }
    for row in m.chunks_exact(n) {
        for (d, &v) in dst.iter_mut().zip(row) {
            *d += v;
        }
    }
}

/// Sum of squares, vectorisable (16 independent accumulators).
pub fn sum_sq(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let chunks = x.chunks_exact(16);
    let rem = chunks.remainder();
    for c in chunks {
        for i in 0..16 {
            acc[i] += c[i] * c[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for &v in rem {
        s += v * v;
    }
    s
}

/// CPU MLP on `gemm`. Buffers grow to the largest batch seen and are then reused (no allocation per call
/// beyond a few pointers).
///
/// A batch is cut into chunks of `chunk_rows` rows that run as rayon tasks (each chunk pushes its rows
/// through all layers in blocks of `row_block`), so a network uses every thread of the pool it runs in,
/// and two networks run side by side (PPO's actor and critic under `rayon::join`) share the threads by
/// work stealing instead of each holding one. The chunks are fixed by the batch size alone: forward
/// outputs are the same to the bit for any chunking, and the weight gradients (each chunk's partial sum,
/// then added in chunk order) are the same for any thread count.
#[derive(Debug, Clone)]
pub struct CpuMlp {
    spec: MlpSpec,
    params: Vec<f32>,
    grads: Vec<f32>,
    /// Working buffers of each chunk.
    chunks: Vec<Chunk>,
    /// Gradient partial sums of chunks 1.. (chunk 0 sums into `grads`).
    partial_grads: Vec<Vec<f32>>,
    /// The output `[cap x out]`, gathered from the chunks.
    out: Vec<f32>,
    cap: usize,
    row_block: usize,
    chunk_rows: usize,
}

/// One chunk's buffers.
#[derive(Debug, Clone, Default)]
struct Chunk {
    /// Post-activation output of every layer for the chunk's rows, `[rows x out_l]`.
    acts: Vec<Vec<f32>>,
    buf_a: Vec<f32>,
    buf_b: Vec<f32>,
}

/// Default number of batch rows processed through all layers at once (keeps activations in L2 cache).
pub const DEFAULT_ROW_BLOCK: usize = 256;
/// Default rows per parallel chunk of a batch: a 1,024-env rollout step is one chunk per network (actor
/// and critic run side by side), a PPO minibatch of 6,144 rows (12,288 with symmetry augmentation) 6 (12).
/// `bench ppo`'s `chunking` (2 threads): 1.10-1.15x (6,144 rows) and 1.11-1.12x (12,288) the
/// step of one chunk per network; 2,048 rows gave 1.04x and 1.11-1.12x.
pub const DEFAULT_CHUNK_ROWS: usize = 1024;
/// Parameters per task of the chunk-gradient reduction.
const REDUCE_BLOCK: usize = 16 * 1024;

impl CpuMlp {
    /// New network with torch's default `nn.Linear` initialisation: weights and biases
    /// `U(-1/sqrt(in), 1/sqrt(in))`.
    pub fn new<R: Rng>(spec: MlpSpec, rng: &mut R) -> Self {
        let mut params = vec![0.0; spec.num_params()];
        for l in 0..spec.num_layers() {
            let (wo, bo) = spec.layer_offsets(l);
            let (fan_in, out) = (spec.sizes[l], spec.sizes[l + 1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            for p in &mut params[wo..bo + out] {
                *p = rng.gen_range(-bound..bound);
            }
        }
        Self::from_params(spec, params)
    }

    /// Network with the given flat parameters.
    ///
    /// # Panics
    /// If `params.len() != spec.num_params()`.
    pub fn from_params(spec: MlpSpec, params: Vec<f32>) -> Self {
        assert_eq!(params.len(), spec.num_params(), "parameter count");
        let n = spec.num_params();
        Self {
            spec,
            params,
            grads: vec![0.0; n],
            chunks: Vec::new(),
            partial_grads: Vec::new(),
            out: Vec::new(),
            cap: 0,
            row_block: DEFAULT_ROW_BLOCK,
            chunk_rows: DEFAULT_CHUNK_ROWS,
        }
    }

    /// Make sure the buffers hold `batch` rows (allocates only when growing).
    pub fn reserve(&mut self, batch: usize) {
        if batch <= self.cap {
            return;
        }
        let nc = batch.div_ceil(self.chunk_rows);
        let chunk_cap = self.chunk_rows.min(batch);
        let widest = self.spec.sizes[1..].iter().copied().max().unwrap_or(0);
        let scratch = chunk_cap.min(self.row_block) * widest;
        self.chunks.resize_with(nc, Chunk::default);
        for c in &mut self.chunks {
            c.acts.resize_with(self.spec.num_layers(), Vec::new);
            for (l, a) in c.acts.iter_mut().enumerate() {
                a.resize(chunk_cap * self.spec.sizes[l + 1], 0.0);
            }
            c.buf_a.resize(scratch, 0.0);
            c.buf_b.resize(scratch, 0.0);
        }
        let n = self.spec.num_params();
        self.partial_grads.resize_with(nc - 1, || vec![0.0; n]);
        self.out.resize(batch * self.spec.output_dim(), 0.0);
        self.cap = batch;
    }
}

impl Chunk {
    /// Forward `rows` rows of `input` through all layers, `rb` rows at a time.
    fn forward(&mut self, spec: &MlpSpec, params: &[f32], input: &[f32], rows: usize, rb: usize) {
        let nl = spec.num_layers();
        let mut r0 = 0;
        while r0 < rows {
            let n = rb.min(rows - r0);
            for l in 0..nl {
                let (fi, fo) = (spec.sizes[l], spec.sizes[l + 1]);
                let (wo, bo) = spec.layer_offsets(l);
                let (prev, rest) = self.acts.split_at_mut(l);
                let x: &[f32] = if l == 0 {
                    &input[r0 * fi..(r0 + n) * fi]
                } else {
                    &prev[l - 1][r0 * fi..(r0 + n) * fi]
                };
                let y = &mut rest[0][r0 * fo..(r0 + n) * fo];
                matmul(y, x, &params[wo..bo], n, fo, fi, false, false);
                let act = if l + 1 < nl {
                    Some(spec.activation)
                } else {
                    None
                };
                bias_act_rows(y, &params[bo..bo + fo], act);
            }
            r0 += n;
        }
    }

    /// Backward through the latest [`Chunk::forward`] of the same rows; writes the chunk's gradient
    /// (summed over its rows) into `grads`.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &mut self,
        spec: &MlpSpec,
        params: &[f32],
        input: &[f32],
        grad_out: &[f32],
        rows: usize,
        rb: usize,
        grads: &mut [f32],
    ) {
        let nl = spec.num_layers();
        let Self { acts, buf_a, buf_b } = self;
        let mut r0 = 0;
        while r0 < rows {
            let n = rb.min(rows - r0);
            let acc = r0 > 0;
            // `cur` holds dL/dZ of layer l for this row block; grad_out itself for the (linear) last layer.
            let mut use_a = true;
            for l in (0..nl).rev() {
                let (fi, fo) = (spec.sizes[l], spec.sizes[l + 1]);
                let (wo, bo) = spec.layer_offsets(l);
                let (cur, next): (&[f32], &mut [f32]) = if l + 1 == nl {
                    (&grad_out[r0 * fo..(r0 + n) * fo], &mut buf_a[..])
                } else if use_a {
                    (&buf_a[..n * fo], &mut buf_b[..])
                } else {
                    (&buf_b[..n * fo], &mut buf_a[..])
                };
                let x: &[f32] = if l == 0 {
                    &input[r0 * fi..(r0 + n) * fi]
                } else {
                    &acts[l - 1][r0 * fi..(r0 + n) * fi]
                };
                {
                    let (gw, gb) = grads[wo..bo + fo].split_at_mut(fi * fo);
                    // dW (+)= X^T dZ; the bias gradient of hidden layers was summed in the activation pass.
                    matmul_acc(gw, x, cur, fi, fo, n, true, false, acc);
                    if l + 1 == nl {
                        col_sum_acc(gb, cur, acc);
                    }
                }
                if l > 0 {
                    // dX = dZ W^T, then through the activation of layer l-1, summing its bias gradient.
                    let dx = &mut next[..n * fi];
                    matmul(dx, cur, &params[wo..bo], n, fi, fo, false, true);
                    let (_, pbo) = spec.layer_offsets(l - 1);
                    mul_act_grad_colsum(
                        dx,
                        &acts[l - 1][r0 * fi..(r0 + n) * fi],
                        spec.activation,
                        &mut grads[pbo..pbo + fi],
                        acc,
                    );
                    if l + 1 != nl {
                        use_a = !use_a;
                    }
                }
            }
            r0 += n;
        }
    }
}

impl MlpBackend for CpuMlp {
    fn spec(&self) -> &MlpSpec {
        &self.spec
    }
    fn clone_box(&self) -> Box<dyn MlpBackend> {
        Box::new(self.clone())
    }
    /// Rows pushed through all layers before the next block (results depend on it only through the
    /// floating-point summation order of the weight gradients).
    fn set_row_block(&mut self, rows: usize) {
        self.row_block = rows.max(1);
        self.chunks.clear();
        self.cap = 0;
    }
    /// Rows per parallel chunk (see the type's docs). Results depend on it only through the
    /// floating-point summation order of the weight gradients.
    fn set_chunk_rows(&mut self, rows: usize) {
        self.chunk_rows = rows.max(1);
        self.chunks.clear();
        self.partial_grads.clear();
        self.cap = 0;
    }
    fn params(&self) -> &[f32] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }
    fn grads(&self) -> &[f32] {
        &self.grads
    }
    fn grads_mut(&mut self) -> &mut [f32] {
        &mut self.grads
    }
    fn params_and_grads(&mut self) -> (&mut [f32], &[f32]) {
        (&mut self.params, &self.grads)
    }

    fn forward(&mut self, input: &[f32], batch: usize) -> &[f32] {
        assert!(
            input.len() >= batch * self.spec.sizes[0],
            "forward: input too short"
        );
        let out_dim = self.spec.output_dim();
        if batch == 0 {
            return &self.out[..0];
        }
        self.reserve(batch);
        let (spec, params, rb, cr) = (&self.spec, &self.params, self.row_block, self.chunk_rows);
        let (fi, nl) = (spec.sizes[0], spec.num_layers());
        let nc = batch.div_ceil(cr);
        self.chunks[..nc]
            .par_iter_mut()
            .zip(self.out[..batch * out_dim].par_chunks_mut(cr * out_dim))
            .enumerate()
            .for_each(|(c, (chunk, out))| {
                let r0 = c * cr;
                let rows = cr.min(batch - r0);
                chunk.forward(spec, params, &input[r0 * fi..(r0 + rows) * fi], rows, rb);
                out.copy_from_slice(&chunk.acts[nl - 1][..rows * out_dim]);
            });
        &self.out[..batch * out_dim]
    }

    fn backward(&mut self, input: &[f32], grad_out: &[f32], batch: usize) {
        let nl = self.spec.num_layers();
        assert!(batch <= self.cap, "backward: call forward first");
        assert!(
            grad_out.len() >= batch * self.spec.sizes[nl],
            "backward: grad_out too short"
        );
        assert!(
            input.len() >= batch * self.spec.sizes[0],
            "backward: input too short"
        );
        if batch == 0 {
            self.grads.fill(0.0);
            return;
        }
        let Self {
            spec,
            params,
            grads,
            chunks,
            partial_grads,
            row_block,
            chunk_rows,
            ..
        } = self;
        let (rb, cr) = (*row_block, *chunk_rows);
        let (fi, fo) = (spec.sizes[0], spec.sizes[nl]);
        let nc = batch.div_ceil(cr);
        let partial = &mut partial_grads[..nc - 1];
        let targets: Vec<&mut [f32]> = std::iter::once(&mut grads[..])
            .chain(partial.iter_mut().map(|g| &mut g[..]))
            .collect();
        let (spec, params) = (&*spec, &*params);
        chunks[..nc]
            .par_iter_mut()
            .zip(targets)
            .enumerate()
            .for_each(|(c, (chunk, g))| {
                let r0 = c * cr;
                let rows = cr.min(batch - r0);
                chunk.backward(
                    spec,
                    params,
                    &input[r0 * fi..(r0 + rows) * fi],
                    &grad_out[r0 * fo..(r0 + rows) * fo],
                    rows,
                    rb,
                    g,
                );
            });
        if nc > 1 {
            // grads = chunk 0 + chunk 1 + ... in chunk order, whatever the threads.
            let partial = &*partial;
            grads
                .par_chunks_mut(REDUCE_BLOCK)
                .enumerate()
                .for_each(|(i, dst)| {
                    let range = i * REDUCE_BLOCK..i * REDUCE_BLOCK + dst.len();
                    for g in partial {
                        for (d, &s) in dst.iter_mut().zip(&g[range.clone()]) {
                            *d += s;
                        }
                    }
                });
        }
    }
}

/// Adam optimiser with torch semantics (`torch.optim.Adam`, no weight decay, no amsgrad).
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// First-moment estimate.
    pub m: Vec<f32>,
    /// Second-moment estimate.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
    /// beta1 (0.9).
    pub beta1: f32,
    /// beta2 (0.999).
    pub beta2: f32,
    /// eps (1e-8, as torch).
    pub eps: f32,
}

impl Adam {
    /// Zeroed state for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    /// Advance the step counter (once per optimiser step, before [`update`](Adam::update) of the groups).
    pub fn begin_step(&mut self) {
        self.t += 1;
    }

    /// Update the parameter slice `params` whose state starts at `offset`, using `grad * grad_scale`.
    pub fn update(
        &mut self,
        offset: usize,
        params: &mut [f32],
        grads: &[f32],
        lr: f32,
        grad_scale: f32,
    ) {
        let n = params.len();
        let (t, b1, b2, eps) = (self.t, self.beta1, self.beta2, self.eps);
        adam_update(
            &mut self.m[offset..offset + n],
            &mut self.v[offset..offset + n],
            t,
            b1,
            b2,
            eps,
            params,
            grads,
            lr,
            grad_scale,
        );
    }

    /// Number of parameters tracked.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// True when there is no state.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }
}

/// One torch-Adam step on a slice (`m`, `v`: its moment slices; `t`: the step count after incrementing).
#[allow(clippy::too_many_arguments)]
pub fn adam_update(
    m: &mut [f32],
    v: &mut [f32],
    t: u64,
    b1: f32,
    b2: f32,
    eps: f32,
    params: &mut [f32],
    grads: &[f32],
    lr: f32,
    grad_scale: f32,
) {
    let t = t.max(1).min(i32::MAX as u64) as i32;
    let bc1 = 1.0 - b1.powi(t);
    let bc2_sqrt = (1.0 - b2.powi(t)).sqrt();
    let step = lr / bc1;
    for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
        let g = g * grad_scale;
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        let denom = v.sqrt() / bc2_sqrt + eps;
        *p -= step * *m / denom;
    }
}

/// Torch's `clip_grad_norm_` factor: given the global gradient norm, the scale `min(1, max_norm/(norm+1e-6))`.
pub fn clip_scale(total_norm: f32, max_norm: f32) -> f32 {
    (max_norm / (total_norm + 1e-6)).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn loss(out: &[f32], w: &[f32]) -> f64 {
        out.iter().zip(w).map(|(&o, &w)| o as f64 * w as f64).sum()
    }

    fn fd_check(spec: MlpSpec, batch: usize) -> f64 {
        fd_check_h(spec, batch, 1e-2)
    }

    fn fd_check_h(spec: MlpSpec, batch: usize, h: f32) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut net = CpuMlp::new(spec.clone(), &mut rng);
        let x: Vec<f32> = (0..batch * spec.input_dim())
            .map(|_| rng.gen_range(-2.0..2.0))
            .collect();
        let w: Vec<f32> = (0..batch * spec.output_dim())
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        net.forward(&x, batch);
        net.backward(&x, &w, batch);
        let g = net.grads().to_vec();
        let mut max_rel: f64 = 0.0;
        for (i, &gi) in g.iter().enumerate() {
            let p0 = net.params()[i];
            net.params_mut()[i] = p0 + h;
            let lp = loss(net.forward(&x, batch), &w);
            net.params_mut()[i] = p0 - h;
            let lm = loss(net.forward(&x, batch), &w);
            net.params_mut()[i] = p0;
            let fd = (lp - lm) / (2.0 * h as f64);
            let err = (fd - gi as f64).abs() / (fd.abs().max(gi.abs() as f64).max(1e-1));
            max_rel = max_rel.max(err);
        }
        max_rel
    }

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst: f32 = 0.0;
        for i in 0..20000 {
            let x = -(i as f32) * 0.004;
            let e = fast_exp_neg(x);
            worst = worst.max((e - x.exp()).abs() / x.exp());
        }
        assert!(worst < 1e-6, "fast exp rel err {worst}");
    }

    #[test]
    fn simd_elu_pass_matches_exact_elu() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (rows, n) = (5, 40); // 2 SIMD vectors of 16 lanes + an 8-wide scalar tail per row
        let b: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let z: Vec<f32> = (0..rows * n).map(|_| rng.gen_range(-12.0..4.0)).collect();
        let mut y = z.clone();
        bias_act_rows(&mut y, &b, Some(Activation::Elu));
        let mut worst: f64 = 0.0;
        for i in 0..rows * n {
            let zz = (z[i] + b[i % n]) as f64;
            let want = if zz > 0.0 { zz } else { zz.exp_m1() };
            worst = worst.max((y[i] as f64 - want).abs());
        }
        assert!(worst < 1e-6, "ELU abs err {worst}");
    }

    #[test]
    fn linear_layer_gradients_match_finite_differences() {
        let e = fd_check(MlpSpec::new(5, &[], 3, Activation::Elu), 7);
        assert!(e < 1e-2, "linear rel err {e}");
    }

    #[test]
    fn elu_layer_gradients_match_finite_differences() {
        let e = fd_check(MlpSpec::new(4, &[6], 2, Activation::Elu), 5);
        assert!(e < 1e-2, "elu rel err {e}");
    }

    #[test]
    fn tanh_and_relu_gradients_match_finite_differences() {
        let e = fd_check(MlpSpec::new(4, &[6], 2, Activation::Tanh), 5);
        assert!(e < 1e-2, "tanh rel err {e}");
        let e = fd_check_h(MlpSpec::new(4, &[6], 2, Activation::Relu), 5, 1e-3);
        assert!(e < 2e-2, "relu rel err {e}");
    }

    #[test]
    fn deep_net_gradients_match_finite_differences() {
        let e = fd_check(MlpSpec::new(6, &[37, 7, 5], 3, Activation::Elu), 11);
        assert!(e < 1e-2, "deep rel err {e}");
    }

    #[test]
    fn row_blocked_pass_equals_whole_batch() {
        let spec = MlpSpec::new(6, &[9, 7], 3, Activation::Elu);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut a = CpuMlp::new(spec.clone(), &mut rng);
        let mut b = a.clone();
        b.set_row_block(4);
        let batch = 11;
        let x: Vec<f32> = (0..batch * 6).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let w: Vec<f32> = (0..batch * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let ya = a.forward(&x, batch).to_vec();
        let yb = b.forward(&x, batch).to_vec();
        a.backward(&x, &w, batch);
        b.backward(&x, &w, batch);
        let dy = ya
            .iter()
            .zip(&yb)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        let dg = a
            .grads()
            .iter()
            .zip(b.grads())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(
            dy < 1e-6 && dg < 1e-5,
            "blocked differs: out {dy}, grads {dg}"
        );
    }

    #[test]
    fn chunked_pass_equals_one_chunk_for_any_thread_count() {
        let spec = MlpSpec::new(6, &[9, 7], 3, Activation::Elu);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut one = CpuMlp::new(spec.clone(), &mut rng);
        one.set_chunk_rows(usize::MAX);
        one.set_row_block(2);
        let mut chunked = one.clone();
        chunked.set_chunk_rows(3); // 11 rows: chunks of 3, 3, 3, 2
        let batch = 11;
        let x: Vec<f32> = (0..batch * 6).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let w: Vec<f32> = (0..batch * 3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let y1 = one.forward(&x, batch).to_vec();
        one.backward(&x, &w, batch);
        let mut by_threads = Vec::new();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut net = chunked.clone();
            let (y, g) = pool.install(|| {
                let y = net.forward(&x, batch).to_vec();
                net.backward(&x, &w, batch);
                (y, net.grads().to_vec())
            });
            // Forward rows are computed alone: the same to the bit whatever the chunks.
            assert_eq!(y, y1, "{threads} threads");
            by_threads.push(g);
        }
        assert!(
            by_threads.windows(2).all(|p| p[0] == p[1]),
            "gradients depend on the thread count"
        );
        let dg = by_threads[0]
            .iter()
            .zip(one.grads())
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(dg < 1e-5, "chunked gradients differ by {dg}");
        // A smaller batch after a larger one reuses the buffers and gives the one-chunk result too.
        let y_small = chunked.forward(&x[..4 * 6], 4).to_vec();
        assert_eq!(y_small, y1[..4 * 3]);
    }

    #[test]
    fn matmul_transposes_agree_with_naive() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (m, n, k) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let mut c = vec![0.0; m * n];
        matmul(&mut c, &a, &b, m, n, k, false, false);
        let mut at = vec![0.0; m * k];
        for i in 0..m {
            for p in 0..k {
                at[p * m + i] = a[i * k + p];
            }
        }
        let mut bt = vec![0.0; k * n];
        for p in 0..k {
            for j in 0..n {
                bt[j * k + p] = b[p * n + j];
            }
        }
        let mut c2 = vec![0.0; m * n];
        matmul(&mut c2, &at, &bt, m, n, k, true, true);
        let mut worst: f32 = 0.0;
        for i in 0..m {
            for j in 0..n {
                let s: f32 = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
                worst = worst
                    .max((s - c[i * n + j]).abs())
                    .max((s - c2[i * n + j]).abs());
            }
        }
        assert!(worst < 1e-5, "matmul err {worst}");
    }

    #[test]
    fn adam_matches_torch_first_steps() {
        // torch.optim.Adam(lr=0.1) on p=1.0 with grads 0.5 then -0.25:
        // step 1: p = 1 - 0.1 * 1 = 0.9 (m_hat/sqrt(v_hat) = sign(g)); step 2 computed by hand below.
        let mut adam = Adam::new(1);
        let mut p = [1.0f32];
        adam.begin_step();
        adam.update(0, &mut p, &[0.5], 0.1, 1.0);
        assert!((p[0] - 0.9).abs() < 1e-6, "step1 {}", p[0]);
        adam.begin_step();
        adam.update(0, &mut p, &[-0.25], 0.1, 1.0);
        let m = 0.9f64 * 0.05 + 0.1 * -0.25;
        let v = 0.999f64 * 0.00025 + 0.001 * 0.0625;
        let expect = 0.9 - 0.1 / (1.0 - 0.81) * m / ((v / (1.0 - 0.998001)).sqrt() + 1e-8);
        assert!(
            (p[0] as f64 - expect).abs() < 1e-5,
            "step2 {} vs {expect}",
            p[0]
        );
    }

    #[test]
    fn clip_scale_matches_torch() {
        assert_eq!(clip_scale(0.5, 1.0), 1.0);
        assert!((clip_scale(4.0, 1.0) - 0.25).abs() < 1e-6);
    }
}
