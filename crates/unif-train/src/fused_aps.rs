//! Adjacent Part Seaming (paper Eq. 5–7) as one fused op with a
//! hand-written backward: world points → every part's canonical points x̄
//! and their Jacobian ∂x̄/∂x, on the CPU (burn-flex). The composite of burn
//! ops in [`crate::net`] (`UnifNet::canonical`) is its reference; it builds
//! about sixty `[P, G, B]` tensors a frame and keeps them for the backward,
//! this op keeps nothing but its inputs and recomputes in the backward.
//!
//! Per part n and point x (world, metres): `p = R_nᵀ (x − t_n)` (part
//! frame); per APS group g with chord point q, chord axes a_s and a_n,
//! centre c, unit axis a and angle θ:
//! `w = σ(α_o ρ_n + β_o − α_w ρ_s − β_w)`, `ρ_s = (p − q)·a_s`,
//! `ρ_n = (p − q)·a_n`, ψ = wθ, `u = Rot(−ψ about a)(p − c)`;
//! `x̄ = p + Σ_g (u_g − (p − c_g))`. The Jacobian column for world
//! direction k is `R_nᵀ e_k` plus each group's rotated-minus-unrotated
//! column and, with [`WeightGradient::Include`](unif_core::WeightGradient),
//! the `∂u/∂w · ∂w/∂p` term. Learnable: (α_w, β_w, α_o, β_o) per part and
//! group, the pair parameters picked for that group.
//!
//! Layouts (row-major f32):
//! - points `[B, 3]` world, metres;
//! - pose `[P, 12]`: the part frame's rotation `R` (3 × 3, row-major, columns
//!   the part axes in world) then its origin `t` (world, metres);
//! - groups `[P, G, 16]`: q (3), a_s (3), a_n (3), c (3), axis (3), θ (1),
//!   all part-local; padding groups have θ = 0 (and then no effect);
//! - params `[P, G, 4]`: α_w, β_w, α_o, β_o;
//! - output `[P, B, 12]`: x̄ (3), then for k = 0, 1, 2 the column ∂x̄/∂x_k (3).
//!
//! Work goes out in tasks of (part, 2048 points); a task runs
//! its points 8 at a time in structure-of-arrays lanes (`mod lanes`,
//! compiled for AVX2 where the fused kernel's run-time detection chose a
//! SIMD path), bit for bit the per-point code, which runs the rest and is
//! the lanes' reference.

// The lanes' AVX2 build is a `#[target_feature]` function called after
// run-time detection; each call says why it is sound.
#![allow(unsafe_code)]

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{Tensor, TensorData};

use crate::fused::host_floats;
use glam::Vec3;
use rayon::prelude::*;

/// Floats per group in the `groups` input.
pub const GROUP_FLOATS: usize = 16;
/// Floats per part in the `pose` input.
pub const POSE_FLOATS: usize = 12;
/// Floats per part and point in the output: x̄ and three Jacobian columns.
pub const OUT_FLOATS: usize = 12;
/// Points of one part given to one task (about 1–3 ms of work).
const CHUNK_POINTS: usize = 2048;
use lanes::LANES;

/// One part's frame: `p = R_nᵀ (x − t)`.
#[derive(Debug, Clone, Copy)]
struct PartPose {
    /// Rows of R (row k = R_nᵀ e_k, the Jacobian column of p for world
    /// direction k).
    rows: [Vec3; 3],
    t: Vec3,
}

impl PartPose {
    fn from(s: &[f32]) -> PartPose {
        PartPose {
            rows: [
                Vec3::new(s[0], s[1], s[2]),
                Vec3::new(s[3], s[4], s[5]),
                Vec3::new(s[6], s[7], s[8]),
            ],
            t: Vec3::new(s[9], s[10], s[11]),
        }
    }
    /// p_i = Σ_j R_ji d_j.
    fn local(&self, x: Vec3) -> Vec3 {
        let d = x - self.t;
        self.rows[0] * d.x + self.rows[1] * d.y + self.rows[2] * d.z
    }
}

/// One APS group's constants (part-local) and parameters.
#[derive(Debug, Clone, Copy)]
struct Group {
    q: Vec3,
    a_s: Vec3,
    a_n: Vec3,
    c: Vec3,
    axis: Vec3,
    angle: f32,
    /// α_w, β_w, α_o, β_o.
    params: [f32; 4],
}

impl Group {
    fn from(s: &[f32], params: &[f32]) -> Group {
        let v = |i: usize| Vec3::new(s[i], s[i + 1], s[i + 2]);
        Group {
            q: v(0),
            a_s: v(3),
            a_n: v(6),
            c: v(9),
            axis: v(12),
            angle: s[15],
            params: [params[0], params[1], params[2], params[3]],
        }
    }
}

/// What a group computes at one point, shared by forward and backward.
struct GroupEval {
    rho_s: f32,
    rho_n: f32,
    w: f32,
    cs: f32,
    sn: f32,
    v: Vec3,
    u: Vec3,
}

/// Rot(−ψ about a) v = v cosψ − sinψ (a × v) + (1 − cosψ)(a·v) a.
fn rotate(a: Vec3, cs: f32, sn: f32, v: Vec3) -> Vec3 {
    v * cs - a.cross(v) * sn + a * ((1.0 - cs) * a.dot(v))
}

/// ∂/∂ψ of [`rotate`]: −sinψ v − cosψ (a × v) + sinψ (a·v) a.
fn rotate_dpsi(a: Vec3, cs: f32, sn: f32, v: Vec3) -> Vec3 {
    -v * sn - a.cross(v) * cs + a * (sn * a.dot(v))
}

/// A vector that every point of a part rotates about the same axis (a
/// Jacobian column R_nᵀ e_k): a × v and a·v once, so that [`Fixed::rotate`]
/// and [`Fixed::rotate_dpsi`] give [`rotate`] and [`rotate_dpsi`] bit for bit.
#[derive(Debug, Clone, Copy)]
struct Fixed {
    v: Vec3,
    axv: Vec3,
    adv: f32,
}

impl Fixed {
    fn new(a: Vec3, v: Vec3) -> Fixed {
        Fixed {
            v,
            axv: a.cross(v),
            adv: a.dot(v),
        }
    }
    fn rotate(&self, a: Vec3, cs: f32, sn: f32) -> Vec3 {
        self.v * cs - self.axv * sn + a * ((1.0 - cs) * self.adv)
    }
    fn rotate_dpsi(&self, a: Vec3, cs: f32, sn: f32) -> Vec3 {
        -self.v * sn - self.axv * cs + a * (sn * self.adv)
    }
}

impl Group {
    fn eval(&self, p: Vec3) -> GroupEval {
        let [aw, bw, ao, bo] = self.params;
        let pq = p - self.q;
        let rho_s = pq.dot(self.a_s);
        let rho_n = pq.dot(self.a_n);
        let w = unif_core::aps::sigmoid(ao * rho_n + bo - aw * rho_s - bw);
        let psi = w * self.angle;
        let (sn, cs) = psi.sin_cos();
        let v = p - self.c;
        let u = rotate(self.axis, cs, sn, v);
        GroupEval {
            rho_s,
            rho_n,
            w,
            cs,
            sn,
            v,
            u,
        }
    }
    /// ∂w/∂p = w(1 − w)(α_o a_n − α_w a_s), without the w(1 − w).
    fn dwdp(&self) -> Vec3 {
        self.a_n * self.params[2] - self.a_s * self.params[0]
    }
}

fn check_lengths(
    points: &[f32],
    pose: &[f32],
    groups: &[f32],
    params: &[f32],
    parts: usize,
    g: usize,
) -> usize {
    assert_eq!(points.len() % 3, 0, "fused APS: points must be [B, 3]");
    assert_eq!(
        pose.len(),
        parts * POSE_FLOATS,
        "fused APS: pose must be [P, 12]"
    );
    assert_eq!(
        groups.len(),
        parts * g * GROUP_FLOATS,
        "fused APS: groups must be [P, G, 16]"
    );
    assert_eq!(
        params.len(),
        parts * g * 4,
        "fused APS: params must be [P, G, 4]"
    );
    points.len() / 3
}

fn point(points: &[f32], b: usize) -> Vec3 {
    Vec3::new(points[3 * b], points[3 * b + 1], points[3 * b + 2])
}

/// Part n's groups that rotate, with their index in `0..g`: θ = 0 (padding,
/// or a straight joint) rotates nothing and gets no gradient, so skipping
/// it is exact.
fn part_groups(groups: &[f32], params: &[f32], n: usize, g: usize) -> Vec<(usize, Group)> {
    (0..g)
        .map(|k| {
            let i = n * g + k;
            let gr = Group::from(
                &groups[i * GROUP_FLOATS..(i + 1) * GROUP_FLOATS],
                &params[i * 4..i * 4 + 4],
            );
            (k, gr)
        })
        .filter(|(_, gr)| gr.angle != 0.0)
        .collect()
}

/// Forward: `[P, B, 12]` (x̄, then ∂x̄/∂x_k for k = 0, 1, 2) of the layouts in
/// the module documentation; `weight_gradient` adds the ∂w/∂p term.
pub fn forward(
    points: &[f32],
    pose: &[f32],
    groups: &[f32],
    params: &[f32],
    parts: usize,
    g: usize,
    weight_gradient: bool,
) -> Vec<f32> {
    let inputs = Inputs {
        points,
        pose,
        groups,
        params,
        parts,
        g,
        weight_gradient,
    };
    forward_with(&inputs, Mode::best())
}

/// The op's inputs ([`forward`]'s arguments).
#[derive(Debug, Clone, Copy)]
struct Inputs<'a> {
    points: &'a [f32],
    pose: &'a [f32],
    groups: &'a [f32],
    params: &'a [f32],
    parts: usize,
    g: usize,
    weight_gradient: bool,
}

/// One part's constants for its tasks.
struct Part {
    pp: PartPose,
    /// The rotating groups, with their index in `0..g`.
    gs: Vec<(usize, Group)>,
    /// Every rotating group's fixed Jacobian columns.
    fixed: Vec<[Fixed; 3]>,
}

impl Inputs<'_> {
    /// Checks the layouts; the number of points.
    fn check(&self) -> usize {
        check_lengths(
            self.points,
            self.pose,
            self.groups,
            self.params,
            self.parts,
            self.g,
        )
    }
    /// Part n's frame, rotating groups and their fixed columns.
    fn part(&self, n: usize) -> Part {
        let pp = PartPose::from(&self.pose[n * POSE_FLOATS..(n + 1) * POSE_FLOATS]);
        let gs = part_groups(self.groups, self.params, n, self.g);
        let fixed = gs
            .iter()
            .map(|(_, gr)| pp.rows.map(|d3| Fixed::new(gr.axis, d3)))
            .collect();
        Part { pp, gs, fixed }
    }
    /// The task of `part`'s points from `start`.
    fn chunk<'a>(&'a self, part: &'a Part, start: usize) -> Chunk<'a> {
        Chunk {
            pp: &part.pp,
            gs: &part.gs,
            fixed: &part.fixed,
            points: self.points,
            start,
            weight_gradient: self.weight_gradient,
        }
    }
}

/// [`forward`] in a given [`Mode`].
fn forward_with(inputs: &Inputs<'_>, mode: Mode) -> Vec<f32> {
    let (b, parts) = (inputs.check(), inputs.parts);
    let mut out = vec![0.0f32; parts * b * OUT_FLOATS];
    if b == 0 {
        return out;
    }
    // Tasks of (part, chunk of points): parts rotate different numbers of
    // groups, so whole parts would leave a thread idle at the end.
    crate::fused::part_tasks(&mut out, b, CHUNK_POINTS, OUT_FLOATS)
        .into_par_iter()
        .with_max_len(1)
        .for_each(|(n, start, o)| {
            let part = inputs.part(n);
            let chunk = inputs.chunk(&part, start);
            match mode {
                // SAFETY: `Mode::best` picks this only where the CPU has
                // AVX2 and FMA (the kernel's run-time detection).
                #[cfg(target_arch = "x86_64")]
                Mode::LanesAvx2 => unsafe { forward_chunk_avx2(&chunk, o) },
                _ => forward_chunk(&chunk, o, mode != Mode::Points),
            }
        });
    out
}

/// One task's part, constants and points.
struct Chunk<'a> {
    pp: &'a PartPose,
    gs: &'a [(usize, Group)],
    fixed: &'a [[Fixed; 3]],
    points: &'a [f32],
    /// Index of the task's first point.
    start: usize,
    weight_gradient: bool,
}

/// A task's output rows `o`: [`LANES`] points at a time (`lanes`), the rest
/// point by point.
#[inline(always)]
fn forward_chunk(c: &Chunk<'_>, o: &mut [f32], lanes: bool) {
    let mut i = 0;
    let n_rows = o.len() / OUT_FLOATS;
    while lanes && i + LANES <= n_rows {
        let x = lanes::V::load(c.points, c.start + i, 3, 0);
        let rows = &mut o[i * OUT_FLOATS..(i + LANES) * OUT_FLOATS];
        lanes::forward_rows(c.pp, c.gs, c.fixed, x, c.weight_gradient, rows);
        i += LANES;
    }
    for (j, row) in o[i * OUT_FLOATS..].chunks_exact_mut(OUT_FLOATS).enumerate() {
        let p = c.pp.local(point(c.points, c.start + i + j));
        forward_point(c.pp, c.gs, c.fixed, p, c.weight_gradient, row);
    }
}

/// [`forward_chunk`] in lanes, compiled for AVX2 (8 lanes in one register).
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_chunk_avx2(c: &Chunk<'_>, o: &mut [f32]) {
    forward_chunk(c, o, true)
}

/// How the op runs its points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// One at a time: the reference.
    Points,
    /// [`LANES`] at a time, for the baseline instruction set.
    Lanes,
    /// [`LANES`] at a time, compiled for AVX2 (x86-64 only).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    LanesAvx2,
}

impl Mode {
    /// Lanes, compiled for AVX2 where the fused kernel's run-time detection
    /// (or `--simd`) chose a SIMD path.
    fn best() -> Mode {
        match crate::fused_kernel::simd_path() {
            crate::fused_kernel::SimdPath::Portable => Mode::Lanes,
            _ if cfg!(target_arch = "x86_64") => Mode::LanesAvx2,
            _ => Mode::Lanes,
        }
    }
}

/// One point's output row from its part-frame position `p`.
fn forward_point(
    pp: &PartPose,
    gs: &[(usize, Group)],
    fixed: &[[Fixed; 3]],
    p: Vec3,
    weight_gradient: bool,
    row: &mut [f32],
) {
    let mut xbar = p;
    let mut cols = pp.rows;
    for ((_, gr), fx) in gs.iter().zip(fixed) {
        let e = gr.eval(p);
        xbar += e.u - e.v;
        let wg = weight_gradient.then(|| {
            let dudw = gr.axis.cross(e.u) * -gr.angle;
            (gr.dwdp() * (e.w * (1.0 - e.w)), dudw)
        });
        for ((col, d3), f) in cols.iter_mut().zip(pp.rows).zip(fx) {
            *col += f.rotate(gr.axis, e.cs, e.sn) - d3;
            if let Some((dw, dudw)) = wg {
                *col += dudw * dw.dot(d3);
            }
        }
    }
    row[..3].copy_from_slice(&xbar.to_array());
    for (k, col) in cols.iter().enumerate() {
        row[3 + 3 * k..6 + 3 * k].copy_from_slice(&col.to_array());
    }
}

/// Backward: the gradient `[P, G, 4]` of a scalar loss with respect to
/// params, given its gradient `[P, B, 12]` with respect to [`forward`]'s
/// output. Recomputes the forward per point; sums over points in f64.
pub fn backward(
    points: &[f32],
    pose: &[f32],
    groups: &[f32],
    params: &[f32],
    parts: usize,
    g: usize,
    weight_gradient: bool,
    grad_out: &[f32],
) -> Vec<f32> {
    let inputs = Inputs {
        points,
        pose,
        groups,
        params,
        parts,
        g,
        weight_gradient,
    };
    backward_with(&inputs, grad_out, Mode::best())
}

/// [`backward`] in a given [`Mode`].
fn backward_with(inputs: &Inputs<'_>, grad_out: &[f32], mode: Mode) -> Vec<f32> {
    let (b, parts, g) = (inputs.check(), inputs.parts, inputs.g);
    assert_eq!(
        grad_out.len(),
        parts * b * OUT_FLOATS,
        "fused APS: grad_out must be [P, B, 12]"
    );
    // Tasks of (part, chunk of points), each summing its own gradients in
    // f64; a part's are then added in chunk order (no dependence on threads).
    let chunks = b.div_ceil(CHUNK_POINTS);
    let sums: Vec<Vec<[f64; 4]>> = (0..parts * chunks)
        .into_par_iter()
        .with_max_len(1)
        .map(|task| {
            let (n, c) = (task / chunks, task % chunks);
            let part = inputs.part(n);
            let rows = c * CHUNK_POINTS..b.min((c + 1) * CHUNK_POINTS);
            let go = &grad_out[(n * b + rows.start) * OUT_FLOATS..(n * b + rows.end) * OUT_FLOATS];
            match mode {
                // SAFETY: as in `forward_with`.
                #[cfg(target_arch = "x86_64")]
                Mode::LanesAvx2 => unsafe { chunk_sums_avx2(&inputs.chunk(&part, rows.start), go) },
                _ => chunk_sums(&inputs.chunk(&part, rows.start), go, mode != Mode::Points),
            }
        })
        .collect();
    let mut grads = vec![0.0f32; parts * g * 4];
    for (n, gp) in grads.chunks_exact_mut(g * 4).enumerate() {
        let gs = part_groups(inputs.groups, inputs.params, n, g);
        let mut acc = vec![[0.0f64; 4]; gs.len()];
        for chunk in &sums[n * chunks..(n + 1) * chunks] {
            for (a, s) in acc.iter_mut().zip(chunk) {
                for (a, s) in a.iter_mut().zip(s) {
                    *a += s;
                }
            }
        }
        for ((k, _), sums) in gs.iter().zip(acc) {
            for (d, s) in gp[4 * k..4 * k + 4].iter_mut().zip(sums) {
                *d = s as f32;
            }
        }
    }
    grads
}

/// [`chunk_sums`] in lanes, compiled for AVX2.
///
/// # Safety
/// The CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_sums_avx2(c: &Chunk<'_>, go: &[f32]) -> Vec<[f64; 4]> {
    chunk_sums(c, go, true)
}

/// The gradients of (α_w, β_w, α_o, β_o), summed in f64, of one part's
/// rotating groups `gs` over the points from `start` whose output gradients
/// are `go`: [`LANES`] points at a time (`lanes`), the rest point by point.
#[inline(always)]
fn chunk_sums(c: &Chunk<'_>, go: &[f32], lanes: bool) -> Vec<[f64; 4]> {
    let Chunk {
        pp,
        gs,
        fixed,
        points,
        start,
        weight_gradient,
    } = *c;
    // a_n·d3_k and a_s·d3_k per group: ∂(dwdp·d3_k)/∂α_o and −∂/∂α_w.
    let dots: Vec<([f32; 3], [f32; 3])> = gs
        .iter()
        .map(|(_, gr)| {
            (
                std::array::from_fn(|c| gr.a_n.dot(pp.rows[c])),
                std::array::from_fn(|c| gr.a_s.dot(pp.rows[c])),
            )
        })
        .collect();
    let mut acc = vec![[0.0f64; 4]; gs.len()];
    let n_rows = go.len() / OUT_FLOATS;
    let mut done = 0;
    while lanes && done + LANES <= n_rows {
        let p = lanes::local(pp, lanes::V::load(points, start + done, 3, 0));
        let xbar_bar = lanes::V::load(go, done, OUT_FLOATS, 0);
        let col_bar: [lanes::V; 3] =
            std::array::from_fn(|c| lanes::V::load(go, done, OUT_FLOATS, 3 + 3 * c));
        for ((((_, gr), d), fx), sums) in gs.iter().zip(&dots).zip(fixed).zip(acc.iter_mut()) {
            let [t0, t1, t2] =
                lanes::group_terms(gr, fx, d, &pp.rows, p, xbar_bar, &col_bar, weight_gradient);
            for i in 0..LANES {
                add_terms(sums, [t0.0[i], t1.0[i], t2.0[i]]);
            }
        }
        done += LANES;
    }
    for (r, up) in go.chunks_exact(OUT_FLOATS).enumerate().skip(done) {
        let xbar_bar = Vec3::new(up[0], up[1], up[2]);
        let col_bar: [Vec3; 3] =
            std::array::from_fn(|c| Vec3::new(up[3 + 3 * c], up[4 + 3 * c], up[5 + 3 * c]));
        let p = pp.local(point(points, start + r));
        for ((((_, gr), d), fx), sums) in gs.iter().zip(&dots).zip(fixed).zip(acc.iter_mut()) {
            let terms = group_terms(gr, fx, d, &pp.rows, p, xbar_bar, &col_bar, weight_gradient);
            add_terms(sums, terms);
        }
    }
    acc
}

/// What one group adds at one point to [`chunk_sums`]' sums, before
/// [`add_terms`]: (g_aw − g_logit ρ_s, g_logit, g_ao + g_logit ρ_n), from
/// the point's part-frame position `p` and its output gradients.
#[inline(always)]
fn group_terms(
    gr: &Group,
    fx: &[Fixed; 3],
    (an_d, as_d): &([f32; 3], [f32; 3]),
    rows: &[Vec3; 3],
    p: Vec3,
    xbar_bar: Vec3,
    col_bar: &[Vec3; 3],
    weight_gradient: bool,
) -> [f32; 3] {
    let a = gr.axis;
    let theta = gr.angle;
    let e = gr.eval(p);
    let ww = e.w * (1.0 - e.w);
    // ∂L/∂ψ: through x̄ (u) and through each rotated column.
    let u_psi = rotate_dpsi(a, e.cs, e.sn, e.v);
    let mut g_psi = xbar_bar.dot(u_psi);
    for (cb, f) in col_bar.iter().zip(fx) {
        g_psi += cb.dot(f.rotate_dpsi(a, e.cs, e.sn));
    }
    let mut g_w_direct = 0.0f32;
    let (mut g_ao, mut g_aw) = (0.0f32, 0.0f32);
    if weight_gradient {
        // Column term dudw · dw_k, dudw = −θ (a × u), dw_k = w(1−w) s_k.
        let dwdp = gr.dwdp();
        let dudw = a.cross(e.u) * -theta;
        let dudw_psi = a.cross(u_psi) * -theta;
        for (c, (cb, d3)) in col_bar.iter().zip(rows).enumerate() {
            let s_k = dwdp.dot(*d3);
            let cb_dudw = cb.dot(dudw);
            g_psi += ww * s_k * cb.dot(dudw_psi);
            g_w_direct += cb_dudw * (1.0 - 2.0 * e.w) * s_k;
            let g_s = cb_dudw * ww;
            g_ao += g_s * an_d[c];
            g_aw -= g_s * as_d[c];
        }
    }
    // logit = α_o ρ_n + β_o − α_w ρ_s − β_w.
    let g_logit = (theta * g_psi + g_w_direct) * ww;
    [g_aw - g_logit * e.rho_s, g_logit, g_ao + g_logit * e.rho_n]
}

/// Adds one point's [`group_terms`] to a group's f64 sums of the gradients
/// of (α_w, β_w, α_o, β_o) (β_w's is −g_logit, β_o's g_logit).
#[inline(always)]
fn add_terms(sums: &mut [f64; 4], [aw, logit, ao]: [f32; 3]) {
    sums[0] += f64::from(aw);
    sums[1] -= f64::from(logit);
    sums[2] += f64::from(ao);
    sums[3] += f64::from(logit);
}

/// APS canonicalisation with its Jacobian, on the CPU backend only (the
/// Cube backends use the composite in [`crate::net`]).
#[backend_extension(Flex, Autodiff)]
pub trait FusedApsBackend: Backend {
    /// points `[B, 3]`, pose `[P, 12]`, groups `[P, G, 16]`, params
    /// `[P, G, 4]` → `[P, B, 12]` (module documentation).
    fn fused_aps(
        points: FloatTensor<Self>,
        pose: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        params: FloatTensor<Self>,
        weight_gradient: bool,
    ) -> FloatTensor<Self>;

    /// Gradient `[P, G, 4]` with respect to params, given the loss gradient
    /// `[P, B, 12]` with respect to the output.
    fn fused_aps_backward(
        points: FloatTensor<Self>,
        pose: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        params: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        weight_gradient: bool,
    ) -> FloatTensor<Self>;
}

impl FusedApsBackend for Flex {
    fn fused_aps(
        points: FloatTensor<Self>,
        pose: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        params: FloatTensor<Self>,
        weight_gradient: bool,
    ) -> FloatTensor<Self> {
        let device = points.device();
        let [p, g, _]: [usize; 3] = groups.shape().dims();
        let b = points.shape().dims::<2>()[0];
        let t0 = std::time::Instant::now();
        let out = forward(
            &host_floats(&points),
            &host_floats(&pose),
            &host_floats(&groups),
            &host_floats(&params),
            p,
            g,
            weight_gradient,
        );
        tracing::debug!(
            points = b,
            seconds = t0.elapsed().as_secs_f64(),
            "fused APS forward"
        );
        Self::float_from_data(TensorData::new(out, [p, b, OUT_FLOATS]), &device)
    }

    fn fused_aps_backward(
        points: FloatTensor<Self>,
        pose: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        params: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        weight_gradient: bool,
    ) -> FloatTensor<Self> {
        let device = points.device();
        let [p, g, _]: [usize; 3] = groups.shape().dims();
        let t0 = std::time::Instant::now();
        let grads = backward(
            &host_floats(&points),
            &host_floats(&pose),
            &host_floats(&groups),
            &host_floats(&params),
            p,
            g,
            weight_gradient,
            &host_floats(&grad_out),
        );
        tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "fused APS backward");
        Self::float_from_data(TensorData::new(grads, [p, g, 4]), &device)
    }
}

#[derive(Debug)]
struct FusedApsGrad;

#[derive(Debug, Clone)]
struct ApsState<B: Backend> {
    points: FloatTensor<B>,
    pose: FloatTensor<B>,
    groups: FloatTensor<B>,
    params: FloatTensor<B>,
    weight_gradient: bool,
}

impl<B: Backend + FusedApsBackend> Backward<B, 1> for FusedApsGrad {
    type State = ApsState<B>;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_out = grads.consume::<B>(&ops.node);
        let s = ops.state;
        let g = B::fused_aps_backward(
            s.points,
            s.pose,
            s.groups,
            s.params,
            grad_out,
            s.weight_gradient,
        );
        let [parent] = ops.parents;
        if let Some(node) = parent {
            grads.register::<B>(node.id, g);
        }
    }
}

impl<B: Backend + FusedApsBackend, C: CheckpointStrategy> FusedApsBackend for Autodiff<B, C> {
    fn fused_aps(
        points: FloatTensor<Self>,
        pose: FloatTensor<Self>,
        groups: FloatTensor<Self>,
        params: FloatTensor<Self>,
        weight_gradient: bool,
    ) -> FloatTensor<Self> {
        // Points and frame constants are data: only params are tracked.
        let points = points.into_primitive();
        let pose = pose.into_primitive();
        let groups = groups.into_primitive();
        match FusedApsGrad
            .prepare::<C>([params.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let params = params.into_primitive();
                let out = B::fused_aps(
                    points.clone(),
                    pose.clone(),
                    groups.clone(),
                    params.clone(),
                    weight_gradient,
                );
                prep.finish(
                    ApsState {
                        points,
                        pose,
                        groups,
                        params,
                        weight_gradient,
                    },
                    out,
                )
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_aps(
                points,
                pose,
                groups,
                params.into_primitive(),
                weight_gradient,
            )),
        }
    }

    fn fused_aps_backward(
        _points: FloatTensor<Self>,
        _pose: FloatTensor<Self>,
        _groups: FloatTensor<Self>,
        _params: FloatTensor<Self>,
        _grad_out: FloatTensor<Self>,
        _weight_gradient: bool,
    ) -> FloatTensor<Self> {
        unreachable!(
            "the fused APS backward runs on the inner backend; it is not differentiated again"
        )
    }
}

/// High-level call: points `[B, 3]`, pose `[P, 12]`, groups `[P, G, 16]`,
/// params `[P, G, 4]` → `[P, B, 12]`. CPU (burn-flex) tensors only; points,
/// pose and groups are treated as constants.
pub fn fused_aps(
    points: Tensor<2>,
    pose: Tensor<2>,
    groups: Tensor<3>,
    params: Tensor<3>,
    weight_gradient: bool,
) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as FusedApsBackend>::fused_aps(
        points.into_dispatch(),
        pose.into_dispatch(),
        groups.into_dispatch(),
        params.into_dispatch(),
        weight_gradient,
    ))
}

/// The op's arithmetic on [`LANES`] points at a time, in structure-of-arrays
/// form so that the compiler vectorises it: every operation of the
/// per-point code ([`Group::eval`], [`rotate`], [`Fixed`], the loops of
/// [`forward`] and [`chunk_sums`]) in the same order, so the results are
/// the per-point code's bit for bit (tested); the sigmoid and sin/cos are
/// the same scalar calls, lane by lane.
mod lanes {
    use super::{Fixed, Group, OUT_FLOATS, PartPose};
    use glam::Vec3;
    use std::ops::{Add, Mul, Neg, Sub};

    /// Points taken together.
    pub(super) const LANES: usize = 8;

    #[derive(Debug, Clone, Copy)]
    pub(super) struct L(pub(super) [f32; LANES]);

    impl L {
        #[inline(always)]
        pub(super) fn splat(v: f32) -> L {
            L([v; LANES])
        }
        #[inline(always)]
        fn map(self, f: impl Fn(f32) -> f32) -> L {
            L(self.0.map(f))
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $op:tt) => {
            impl $tr for L {
                type Output = L;
                #[inline(always)]
                fn $f(self, o: L) -> L {
                    L(std::array::from_fn(|i| self.0[i] $op o.0[i]))
                }
            }
            impl $tr<f32> for L {
                type Output = L;
                #[inline(always)]
                fn $f(self, o: f32) -> L {
                    L(std::array::from_fn(|i| self.0[i] $op o))
                }
            }
        };
    }
    binop!(Add, add, +);
    binop!(Sub, sub, -);
    binop!(Mul, mul, *);

    impl Neg for L {
        type Output = L;
        #[inline(always)]
        fn neg(self) -> L {
            self.map(|v| -v)
        }
    }

    /// [`LANES`] points' Vec3s.
    #[derive(Debug, Clone, Copy)]
    pub(super) struct V {
        x: L,
        y: L,
        z: L,
    }

    impl V {
        #[inline(always)]
        fn splat(v: Vec3) -> V {
            V {
                x: L::splat(v.x),
                y: L::splat(v.y),
                z: L::splat(v.z),
            }
        }
        /// Floats `off..off + 3` of `LANES` consecutive rows of `stride`
        /// floats from row `at`.
        #[inline(always)]
        pub(super) fn load(s: &[f32], at: usize, stride: usize, off: usize) -> V {
            let c = |k: usize| L(std::array::from_fn(|i| s[(at + i) * stride + off + k]));
            V {
                x: c(0),
                y: c(1),
                z: c(2),
            }
        }
        #[inline(always)]
        fn store(self, s: &mut [f32], stride: usize, k: usize) {
            for i in 0..LANES {
                s[i * stride + k] = self.x.0[i];
                s[i * stride + k + 1] = self.y.0[i];
                s[i * stride + k + 2] = self.z.0[i];
            }
        }
        #[inline(always)]
        fn zip(self, o: V, f: impl Fn(L, L) -> L) -> V {
            V {
                x: f(self.x, o.x),
                y: f(self.y, o.y),
                z: f(self.z, o.z),
            }
        }
        #[inline(always)]
        fn add(self, o: V) -> V {
            self.zip(o, |a, b| a + b)
        }
        #[inline(always)]
        fn sub(self, o: V) -> V {
            self.zip(o, |a, b| a - b)
        }
        #[inline(always)]
        fn sub_c(self, c: Vec3) -> V {
            self.sub(V::splat(c))
        }
        #[inline(always)]
        fn scale(self, s: L) -> V {
            self.zip(self, |a, _| a * s)
        }
        #[inline(always)]
        fn scale_c(self, s: f32) -> V {
            self.scale(L::splat(s))
        }
        #[inline(always)]
        fn neg(self) -> V {
            self.zip(self, |a, _| -a)
        }
        /// glam's `Vec3::dot` order: (x x′ + y y′) + z z′.
        #[inline(always)]
        fn dot(self, o: V) -> L {
            self.x * o.x + self.y * o.y + self.z * o.z
        }
        #[inline(always)]
        fn dot_c(self, o: Vec3) -> L {
            self.x * o.x + self.y * o.y + self.z * o.z
        }
        /// `c * s` for a constant c (glam's `Vec3 * f32`, lane by lane).
        #[inline(always)]
        fn c_scale(c: Vec3, s: L) -> V {
            V {
                x: s * c.x,
                y: s * c.y,
                z: s * c.z,
            }
        }
        /// glam's `a.cross(v)` for a constant a.
        #[inline(always)]
        fn c_cross(a: Vec3, v: V) -> V {
            V {
                x: v.z * a.y - v.y * a.z,
                y: v.x * a.z - v.z * a.x,
                z: v.y * a.x - v.x * a.y,
            }
        }
    }

    /// [`PartPose::local`] of `LANES` world points.
    #[inline(always)]
    pub(super) fn local(pp: &PartPose, x: V) -> V {
        let d = x.sub_c(pp.t);
        let [r0, r1, r2] = pp.rows;
        V::c_scale(r0, d.x)
            .add(V::c_scale(r1, d.y))
            .add(V::c_scale(r2, d.z))
    }

    /// [`super::GroupEval`] of `LANES` points.
    pub(super) struct Eval {
        pub(super) rho_s: L,
        pub(super) rho_n: L,
        pub(super) w: L,
        pub(super) cs: L,
        pub(super) sn: L,
        pub(super) v: V,
        pub(super) u: V,
    }

    /// [`Group::eval`] of `LANES` points.
    #[inline(always)]
    pub(super) fn eval(gr: &Group, p: V) -> Eval {
        let [aw, bw, ao, bo] = gr.params;
        let pq = p.sub_c(gr.q);
        let rho_s = pq.dot_c(gr.a_s);
        let rho_n = pq.dot_c(gr.a_n);
        let w = (rho_n * ao + bo - rho_s * aw - bw).map(unif_core::aps::sigmoid);
        let psi = w * gr.angle;
        let (mut sn, mut cs) = (L::splat(0.0), L::splat(0.0));
        for i in 0..LANES {
            (sn.0[i], cs.0[i]) = psi.0[i].sin_cos();
        }
        let v = p.sub_c(gr.c);
        let u = rotate(gr.axis, cs, sn, v);
        Eval {
            rho_s,
            rho_n,
            w,
            cs,
            sn,
            v,
            u,
        }
    }

    /// [`super::rotate`] of `LANES` vectors.
    #[inline(always)]
    fn rotate(a: Vec3, cs: L, sn: L, v: V) -> V {
        let axv = V::c_cross(a, v);
        let adv = v.dot_c(a);
        v.scale(cs)
            .sub(axv.scale(sn))
            .add(V::c_scale(a, (L::splat(1.0) - cs) * adv))
    }

    /// [`super::rotate_dpsi`] of `LANES` vectors.
    #[inline(always)]
    fn rotate_dpsi(a: Vec3, cs: L, sn: L, v: V) -> V {
        let axv = V::c_cross(a, v);
        let adv = v.dot_c(a);
        v.neg()
            .scale(sn)
            .sub(axv.scale(cs))
            .add(V::c_scale(a, sn * adv))
    }

    /// [`Fixed::rotate`] at `LANES` angles.
    #[inline(always)]
    fn fixed_rotate(f: &Fixed, a: Vec3, cs: L, sn: L) -> V {
        V::c_scale(f.v, cs)
            .sub(V::c_scale(f.axv, sn))
            .add(V::c_scale(a, (L::splat(1.0) - cs) * f.adv))
    }

    /// [`Fixed::rotate_dpsi`] at `LANES` angles.
    #[inline(always)]
    fn fixed_rotate_dpsi(f: &Fixed, a: Vec3, cs: L, sn: L) -> V {
        V::c_scale(-f.v, sn)
            .sub(V::c_scale(f.axv, cs))
            .add(V::c_scale(a, sn * f.adv))
    }

    /// The forward's rows of `LANES` points from world points `x`.
    #[inline(always)]
    pub(super) fn forward_rows(
        pp: &PartPose,
        gs: &[(usize, Group)],
        fixed: &[[Fixed; 3]],
        x: V,
        weight_gradient: bool,
        rows: &mut [f32],
    ) {
        let p = local(pp, x);
        let mut xbar = p;
        let mut cols = pp.rows.map(V::splat);
        for ((_, gr), fx) in gs.iter().zip(fixed) {
            let e = eval(gr, p);
            xbar = xbar.add(e.u.sub(e.v));
            let wg = weight_gradient.then(|| {
                let dudw = V::c_cross(gr.axis, e.u).scale_c(-gr.angle);
                let ww = e.w * (L::splat(1.0) - e.w);
                (V::c_scale(gr.dwdp(), ww), dudw)
            });
            for ((col, d3), f) in cols.iter_mut().zip(pp.rows).zip(fx) {
                *col = col.add(fixed_rotate(f, gr.axis, e.cs, e.sn).sub_c(d3));
                if let Some((dw, dudw)) = wg {
                    *col = col.add(dudw.scale(dw.dot_c(d3)));
                }
            }
        }
        xbar.store(rows, OUT_FLOATS, 0);
        for (k, col) in cols.iter().enumerate() {
            col.store(rows, OUT_FLOATS, 3 + 3 * k);
        }
    }

    /// [`super::group_terms`] at `LANES` points.
    #[inline(always)]
    pub(super) fn group_terms(
        gr: &Group,
        fx: &[Fixed; 3],
        (an_d, as_d): &([f32; 3], [f32; 3]),
        rows: &[Vec3; 3],
        p: V,
        xbar_bar: V,
        col_bar: &[V; 3],
        weight_gradient: bool,
    ) -> [L; 3] {
        let a = gr.axis;
        let theta = gr.angle;
        let e = eval(gr, p);
        let ww = e.w * (L::splat(1.0) - e.w);
        let u_psi = rotate_dpsi(a, e.cs, e.sn, e.v);
        let mut g_psi = xbar_bar.dot(u_psi);
        for (cb, f) in col_bar.iter().zip(fx) {
            g_psi = g_psi + cb.dot(fixed_rotate_dpsi(f, a, e.cs, e.sn));
        }
        let mut g_w_direct = L::splat(0.0);
        let (mut g_ao, mut g_aw) = (L::splat(0.0), L::splat(0.0));
        if weight_gradient {
            let dwdp = gr.dwdp();
            let dudw = V::c_cross(a, e.u).scale_c(-theta);
            let dudw_psi = V::c_cross(a, u_psi).scale_c(-theta);
            for (c, (cb, d3)) in col_bar.iter().zip(rows).enumerate() {
                let s_k = dwdp.dot(*d3);
                let cb_dudw = cb.dot(dudw);
                g_psi = g_psi + ww * s_k * cb.dot(dudw_psi);
                g_w_direct = g_w_direct + cb_dudw * (L::splat(1.0) - e.w * 2.0) * s_k;
                let g_s = cb_dudw * ww;
                g_ao = g_ao + g_s * an_d[c];
                g_aw = g_aw - g_s * as_d[c];
            }
        }
        let g_logit = (g_psi * theta + g_w_direct) * ww;
        [g_aw - g_logit * e.rho_s, g_logit, g_ao + g_logit * e.rho_n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (no dependency for a unit test).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    /// The op's inputs and an upstream weight per output float.
    struct Case {
        points: Vec<f32>,
        pose: Vec<f32>,
        groups: Vec<f32>,
        params: Vec<f32>,
        upstream: Vec<f32>,
    }

    /// Two parts with three groups each (one of them padding, θ = 0), a
    /// random rotation-like pose, random points and upstream weights.
    fn case(seed: u64) -> Case {
        case_with(seed, 40)
    }

    /// [`case`] with `b` points.
    fn case_with(seed: u64, b: usize) -> Case {
        let mut r = Lcg(seed);
        let (parts, g) = (2, 3);
        let points: Vec<f32> = (0..3 * b).map(|_| 0.2 * r.next()).collect();
        let mut pose = Vec::new();
        for _ in 0..parts {
            let q = glam::Quat::from_axis_angle(
                Vec3::new(r.next(), r.next(), r.next()).normalize(),
                r.next(),
            );
            let m = glam::Mat3::from_quat(q);
            for row in 0..3 {
                pose.extend([m.x_axis[row], m.y_axis[row], m.z_axis[row]]);
            }
            pose.extend([0.05 * r.next(), 0.05 * r.next(), 0.05 * r.next()]);
        }
        let mut groups = Vec::new();
        let mut params = Vec::new();
        for _ in 0..parts {
            for k in 0..g {
                let mut v = || Vec3::new(r.next(), r.next(), r.next());
                let (q, a_s, a_n, c) = (v() * 0.05, v().normalize(), v().normalize(), v() * 0.05);
                let axis = v().normalize();
                let angle = if k == 2 {
                    0.0
                } else {
                    0.3 + 0.5 * r.next().abs()
                };
                for x in [q, a_s, a_n, c, axis] {
                    groups.extend(x.to_array());
                }
                groups.push(angle);
                params.extend([
                    20.0 + 5.0 * r.next(),
                    r.next(),
                    20.0 + 5.0 * r.next(),
                    r.next(),
                ]);
            }
        }
        let upstream: Vec<f32> = (0..parts * b * OUT_FLOATS).map(|_| r.next()).collect();
        Case {
            points,
            pose,
            groups,
            params,
            upstream,
        }
    }

    fn loss(
        points: &[f32],
        pose: &[f32],
        groups: &[f32],
        params: &[f32],
        up: &[f32],
        wg: bool,
    ) -> f64 {
        forward(points, pose, groups, params, 2, 3, wg)
            .iter()
            .zip(up)
            .map(|(&o, &u)| f64::from(o) * f64::from(u))
            .sum()
    }

    /// The lane modes this host runs (AVX2 + FMA on every x86-64 host this
    /// project runs on; `fused_kernel`'s tests fail where it lacks them).
    fn modes() -> Vec<Mode> {
        let mut m = vec![Mode::Lanes];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            m.push(Mode::LanesAvx2);
        }
        m
    }

    /// The lanes' forward and backward equal the point-by-point code's bit
    /// for bit, with and without the weight-gradient term, at a point count
    /// that leaves a partial batch of lanes in every task.
    #[test]
    fn lanes_equal_the_point_by_point_code() {
        let b = 2 * CHUNK_POINTS + 101;
        for (seed, wg) in [(4, true), (5, false)] {
            let Case {
                points,
                pose,
                groups,
                params,
                upstream: up,
            } = case_with(seed, b);
            let inputs = Inputs {
                points: &points,
                pose: &pose,
                groups: &groups,
                params: &params,
                parts: 2,
                g: 3,
                weight_gradient: wg,
            };
            let plain = forward_with(&inputs, Mode::Points);
            let grads = backward_with(&inputs, &up, Mode::Points);
            assert!(
                grads.iter().any(|&v| v != 0.0),
                "zero gradients prove nothing"
            );
            for mode in modes() {
                let lanes = forward_with(&inputs, mode);
                assert!(
                    lanes == plain,
                    "forward: {mode:?} differs from the point-by-point code"
                );
                let lanes = backward_with(&inputs, &up, mode);
                assert!(lanes == grads, "backward, {mode:?}: {lanes:?} vs {grads:?}");
            }
        }
    }

    /// More points than one task takes: the forward equals the op run on
    /// each point alone, and the backward's per-chunk sums added in chunk
    /// order equal one pass over all points (both in f64) to f32 rounding.
    #[test]
    fn chunked_tasks_match_one_pass() {
        let b = 2 * CHUNK_POINTS + 100;
        let Case {
            points,
            pose,
            groups,
            params,
            upstream: up,
        } = case_with(3, b);
        let out = forward(&points, &pose, &groups, &params, 2, 3, true);
        for i in (0..b).step_by(97) {
            let one = forward(
                &points[3 * i..3 * i + 3],
                &pose,
                &groups,
                &params,
                2,
                3,
                true,
            );
            for n in 0..2 {
                let row = &out[(n * b + i) * OUT_FLOATS..(n * b + i + 1) * OUT_FLOATS];
                assert_eq!(
                    row,
                    &one[n * OUT_FLOATS..(n + 1) * OUT_FLOATS],
                    "point {i}, part {n}"
                );
            }
        }
        let grads = backward(&points, &pose, &groups, &params, 2, 3, true, &up);
        let scale = grads.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let inputs = Inputs {
            points: &points,
            pose: &pose,
            groups: &groups,
            params: &params,
            parts: 2,
            g: 3,
            weight_gradient: true,
        };
        for n in 0..2 {
            let part = inputs.part(n);
            let go = &up[n * b * OUT_FLOATS..(n + 1) * b * OUT_FLOATS];
            let whole = chunk_sums(&inputs.chunk(&part, 0), go, false);
            for ((k, _), sums) in part.gs.iter().zip(whole) {
                for (j, s) in sums.into_iter().enumerate() {
                    let got = grads[(n * 3 + k) * 4 + j];
                    assert!(
                        (f64::from(got) - s).abs() <= 1e-6 * f64::from(scale),
                        "part {n} group {k} param {j}: {got} vs one pass {s}"
                    );
                }
            }
        }
    }

    /// The hand-written backward against central differences of the
    /// forward, for every parameter, with and without the weight-gradient
    /// term; padding groups get exactly zero.
    #[test]
    fn backward_matches_finite_differences() {
        for (seed, wg) in [(1, true), (2, false)] {
            let Case {
                points,
                pose,
                groups,
                params,
                upstream: up,
            } = case(seed);
            let grads = backward(&points, &pose, &groups, &params, 2, 3, wg, &up);
            let scale = grads.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(scale > 1e-2, "gradients ~0: the test would prove nothing");
            let mut worst = 0.0f64;
            for i in 0..params.len() {
                let h = 1e-2f32;
                let mut plus = params.clone();
                plus[i] += h;
                let mut minus = params.clone();
                minus[i] -= h;
                let fd = (loss(&points, &pose, &groups, &plus, &up, wg)
                    - loss(&points, &pose, &groups, &minus, &up, wg))
                    / f64::from(2.0 * h);
                worst = worst.max((fd - f64::from(grads[i])).abs());
                if (i / 4) % 3 == 2 {
                    assert_eq!(grads[i], 0.0, "padding group {i} got a gradient");
                }
            }
            println!(
                "weight gradient {wg}: worst |FD − backward| = {worst:.2e} (scale {scale:.2e})"
            );
            assert!(
                worst < 1e-2 * f64::from(scale),
                "backward differs from FD by {worst}"
            );
        }
    }

    /// The Jacobian columns against central differences of x̄ in the world
    /// point, with the weight-gradient term (it is then the exact Jacobian).
    #[test]
    fn jacobian_matches_finite_differences_of_xbar() {
        let Case {
            points,
            pose,
            groups,
            params,
            ..
        } = case(3);
        let out = forward(&points, &pose, &groups, &params, 2, 3, true);
        let b = points.len() / 3;
        let mut worst = 0.0f32;
        for k in 0..3 {
            let h = 1e-3f32;
            let shifted = |s: f32| {
                let mut p = points.clone();
                for r in 0..b {
                    p[3 * r + k] += s;
                }
                forward(&p, &pose, &groups, &params, 2, 3, true)
            };
            let (plus, minus) = (shifted(h), shifted(-h));
            for row in 0..2 * b {
                for i in 0..3 {
                    let fd = (plus[row * OUT_FLOATS + i] - minus[row * OUT_FLOATS + i]) / (2.0 * h);
                    let j = out[row * OUT_FLOATS + 3 + 3 * k + i];
                    worst = worst.max((fd - j).abs());
                }
            }
        }
        println!("worst |FD − Jacobian| = {worst:.2e}");
        assert!(worst < 5e-3, "Jacobian differs from FD by {worst}");
    }
}
