//! The UNIF network in burn: 20 part MLPs as grouped matmuls, the pose
//! projector, Competing Parts parameters, APS and the soft union, with
//! spatial gradients carried forward as tangents inside the graph (burn has
//! no double backward), so one reverse pass trains every loss.
//!
//! Rows of every MLP batch are `[values (M) | tangent x (M) | tangent y (M) |
//! tangent z (M)]`; a linear layer is one matmul over all 4M rows (bias on
//! the value rows only) and Softplus(β) scales tangents by sigmoid(βy).

use burn::module::{Module, Param, ParamId, Parameter};
use burn::tensor::activation::{sigmoid, softmax, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use unif_core::mlp::{GroupedLinear, GroupedMlp, MlpArchitecture};
use unif_core::model::UnifModel;
use unif_core::{ModelOptions, WeightGradient};

use std::sync::Arc;

use crate::frame::{FrameTensors, V3};
use crate::fused_losses::{LossPlan, UnionRows};
use crate::fused_rows::RowPlan;
use crate::losses::{FrameTargets, LossConfig, LossTerms};

/// One grouped linear layer: `W = g·V/‖V‖_F` per part (weight normalisation
/// with one gain per part per layer) or `W = V`.
#[derive(Module, Debug)]
pub struct GroupedLayer {
    /// `[P, in, out]`
    pub v: Param<Tensor<3>>,
    /// `[P, 1, 1]` gains (weight normalisation) or none.
    pub g: Option<Param<Tensor<3>>>,
    /// `[P, 1, out]`
    pub b: Param<Tensor<3>>,
}

impl GroupedLayer {
    /// Effective weight `[P, in, out]`.
    pub fn weight(&self) -> Tensor<3> {
        let v = self.v.val();
        match &self.g {
            None => v,
            Some(g) => {
                let norm = v.clone().powi_scalar(2).sum_dim(1).sum_dim(2).sqrt();
                v * (g.val() / norm)
            }
        }
    }
}

/// All learnable parameters.
#[derive(Module, Debug)]
pub struct UnifNet {
    /// The part SDF networks' layers, input first.
    pub sdf: Vec<GroupedLayer>,
    /// The pose-condition projectors' layers, input first.
    pub projector: Vec<GroupedLayer>,
    /// Raw α per ordered adjacent pair: α = ELU(a − 1) + 1.
    pub alpha_raw: Param<Tensor<1>>,
    /// β per ordered adjacent pair.
    pub beta: Param<Tensor<1>>,
}

/// The parts of the model that are not parameters.
#[derive(Debug, Clone)]
pub struct NetSpec {
    /// P, the number of parts.
    pub parts: usize,
    /// APS groups per part after padding (the skeleton's most, at most
    /// `unif_core::limits::MAX_APS_GROUPS`; SMPL: 4).
    pub groups: usize,
    /// Layer widths of the part SDF networks.
    pub sdf_arch: MlpArchitecture,
    /// Layer widths of the pose-condition projectors.
    pub projector_arch: MlpArchitecture,
    /// The model's options (APS, pose condition, union k, ∂w/∂x in ∇ₓ).
    pub options: ModelOptions,
    /// Weight normalisation (a gain per part per layer) on.
    pub weight_norm: bool,
    /// Run the part MLPs through the fused op ([`crate::fused`]: a CPU
    /// kernel on burn-flex, CubeCL kernels on the Cube backend) instead of
    /// the composite of burn ops (the reference).
    pub fused: bool,
    /// Run APS (canonical points and their Jacobian) through the fused op
    /// ([`crate::fused_aps`]) instead of the composite of burn ops (the
    /// reference). The op has a CPU kernel only: on other devices the
    /// composite runs whatever this says.
    pub fused_aps: bool,
    /// With `fused`, evaluate the soft union and the losses through the
    /// fused op ([`crate::fused_losses`]) instead of the composite of burn
    /// ops ([`soft_union`], [`crate::losses::losses`]; the reference), in
    /// [`UnifNet::forward_losses`]. CPU only, like `fused_aps`.
    pub fused_losses: bool,
    /// With `fused` on the CPU, the kernel backward's row skip (a fraction
    /// of a part's largest output gradient, [`crate::fused_kernel::backward`];
    /// 0: exactly zero rows only), and with `fused_losses` its forward's
    /// sweep skip at surface rows ([`crate::fused_losses::UnionRows`]; 0:
    /// exactly zero union weights only).
    pub fused_negligible_gradient: f32,
}

/// Inputs of one frame: its constants and world points `[B, 3]` (metres).
#[derive(Debug, Clone)]
pub struct FrameInput {
    /// The frame's constants on the device.
    pub constants: FrameTensors,
    /// World points `[B, 3]`, metres.
    pub points: Tensor<2>,
}

/// Outputs of one frame.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// f_n at the points `[P, B]`.
    pub part_sdf: Tensor<2>,
    /// ∇ₓ f_n (world) per component `[P, B]`.
    pub part_grad: V3<2>,
    /// F `[1, B]` and ∇ₓF (world) per component `[1, B]`.
    pub sdf: Tensor<2>,
    /// ∇ₓF (world) per component `[1, B]`.
    pub grad: V3<2>,
    /// f_n at its limit points `[P, G]` and the part-local gradient `[P, G, 3]`.
    pub limit_sdf: Tensor<2>,
    /// Part-local ∇ f_n at its limit points `[P, G, 3]`.
    pub limit_grad: Tensor<3>,
}

fn param<const D: usize>(id: &mut u64, t: Tensor<D>) -> Param<Tensor<D>> {
    *id += 1;
    Param::initialized(ParamId::from(*id), Parameter::set_require_grad(t, true))
}

fn layer_from_core(
    l: &GroupedLinear,
    parts: usize,
    wn: bool,
    id: &mut u64,
    device: &Device,
) -> GroupedLayer {
    let v = Tensor::<3>::from_data(
        TensorData::new(l.weight.clone(), [parts, l.in_dim, l.out_dim]),
        device,
    );
    let g = wn.then(|| {
        let norms: Vec<f32> = (0..parts)
            .map(|n| {
                let s = &l.weight[n * l.in_dim * l.out_dim..(n + 1) * l.in_dim * l.out_dim];
                s.iter().map(|w| w * w).sum::<f32>().sqrt()
            })
            .collect();
        param(
            id,
            Tensor::<3>::from_data(TensorData::new(norms, [parts, 1, 1]), device),
        )
    });
    let v = param(id, v);
    let b = param(
        id,
        Tensor::<3>::from_data(
            TensorData::new(l.bias.clone(), [parts, 1, l.out_dim]),
            device,
        ),
    );
    GroupedLayer { v, g, b }
}

/// Inverse of α = ELU(a − 1) + 1 (for α > 0).
pub fn raw_from_alpha(alpha: f32) -> f32 {
    if alpha > 1.0 { alpha } else { alpha.ln() + 1.0 }
}

fn alpha_from_raw(raw: Tensor<1>) -> Tensor<1> {
    let x = raw.sub_scalar(1.0);
    // ELU(x) + 1 = relu(x) + exp(−relu(−x))
    x.clone().clamp_min(0.0) + x.neg().clamp_min(0.0).neg().exp()
}

/// A tensor's values on the host, as f32.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 tensor")
}

impl UnifNet {
    /// Parameters from a unif-core model (e.g. `unif_core::init::init_model`).
    /// Parameter ids are fixed (1, 2, …) so optimiser state can be resumed.
    pub fn from_core(model: &UnifModel, weight_norm: bool, device: &Device) -> Self {
        let parts = model.part_count();
        let mut id = 0;
        let sdf = model
            .sdf
            .layers
            .iter()
            .map(|l| layer_from_core(l, parts, weight_norm, &mut id, device))
            .collect();
        let projector = model
            .projector
            .layers
            .iter()
            .map(|l| layer_from_core(l, parts, false, &mut id, device))
            .collect();
        let raw: Vec<f32> = model
            .pair_params
            .iter()
            .map(|p| raw_from_alpha(p.alpha))
            .collect();
        let beta: Vec<f32> = model.pair_params.iter().map(|p| p.beta).collect();
        let n = raw.len();
        let alpha_raw = param(
            &mut id,
            Tensor::from_data(TensorData::new(raw, [n]), device),
        );
        let beta = param(
            &mut id,
            Tensor::from_data(TensorData::new(beta, [n]), device),
        );
        Self {
            sdf,
            projector,
            alpha_raw,
            beta,
        }
    }

    /// Writes the effective weights back into a unif-core model (export).
    pub fn to_core(&self, template: &UnifModel) -> UnifModel {
        let mut m = template.clone();
        let fill = |mlp: &mut GroupedMlp, layers: &[GroupedLayer]| {
            for (dst, src) in mlp.layers.iter_mut().zip(layers) {
                dst.weight = to_vec(src.weight());
                dst.bias = to_vec(src.b.val());
            }
        };
        fill(&mut m.sdf, &self.sdf);
        fill(&mut m.projector, &self.projector);
        let alpha = to_vec(alpha_from_raw(self.alpha_raw.val()));
        let beta = to_vec(self.beta.val());
        for ((p, a), b) in m.pair_params.iter_mut().zip(alpha).zip(beta) {
            p.alpha = a;
            p.beta = b;
        }
        m
    }

    /// z_n for a frame `[P, 1, latent]`.
    fn latent(&self, spec: &NetSpec, c: &FrameTensors) -> Tensor<3> {
        let z = grouped_mlp_values(&self.projector, &spec.projector_arch, c.condition.clone());
        if spec.options.pose_condition {
            z
        } else {
            z.zeros_like()
        }
    }

    /// Canonical points x̄ `[P, B]` per component (part-local, metres) and
    /// their tangents ∂x̄/∂x_k for the three world directions, from world
    /// points given both as `[B, 3]` and as `[1, B]` per component: the
    /// composite of burn ops, or the fused op with `spec.fused_aps`.
    pub fn canonical(
        &self,
        spec: &NetSpec,
        c: &FrameTensors,
        points: &Tensor<2>,
        x: &V3<2>,
    ) -> (V3<2>, [V3<2>; 3]) {
        if fused_aps_here(spec, points) {
            return self.canonical_fused(spec, c, points);
        }
        let r = &c.rotation;
        let d = x.sub(&c.translation); // [P, B]
        // p_i = Σ_j R_ji d_j
        let p = V3 {
            x: r[0][0].clone() * d.x.clone()
                + r[1][0].clone() * d.y.clone()
                + r[2][0].clone() * d.z.clone(),
            y: r[0][1].clone() * d.x.clone()
                + r[1][1].clone() * d.y.clone()
                + r[2][1].clone() * d.z.clone(),
            z: r[0][2].clone() * d.x.clone()
                + r[1][2].clone() * d.y.clone()
                + r[2][2].clone() * d.z.clone(),
        };
        // ∂p/∂x_k = R_nᵀ e_k: component i is R_ki, each [P, 1].
        let dp: [V3<2>; 3] = std::array::from_fn(|k| V3 {
            x: r[k][0].clone(),
            y: r[k][1].clone(),
            z: r[k][2].clone(),
        });
        let b = x.x.dims()[1];
        let parts = spec.parts;
        if !spec.options.aps {
            let dp = dp.map(|t| V3 {
                x: t.x.expand([parts, b]),
                y: t.y.expand([parts, b]),
                z: t.z.expand([parts, b]),
            });
            return (p, dp);
        }
        let [a_own, b_own, a_oth, b_oth] = self.group_pair_params(spec, c);

        let u3 = |t: Tensor<2>| t.unsqueeze_dim::<3>(1); // [P, 1, B]
        let p3 = V3 {
            x: u3(p.x.clone()),
            y: u3(p.y.clone()),
            z: u3(p.z.clone()),
        };
        let pq = p3.sub(&c.q); // [P, G, B]
        let rho_s = pq.dot(&c.a_s);
        let rho_n = pq.dot(&c.a_n);
        let logit = a_oth.clone() * rho_n + b_oth - a_own.clone() * rho_s - b_own;
        let w = sigmoid(logit);
        let psi = w.clone() * c.angle.clone();
        let (cs, sn) = (psi.clone().cos(), psi.sin());
        let one_minus_c = cs.clone().neg().add_scalar(1.0);
        let rotate = |v: &V3<3>| -> V3<3> {
            // Rot(−ψ about axis) v = v cosψ − sinψ (a × v) + (1 − cosψ)(a·v) a
            let axv = c.axis.cross(v);
            let adv = c.axis.dot(v);
            v.scale(&cs)
                .sub(&axv.scale(&sn))
                .add(&c.axis.scale(&(one_minus_c.clone() * adv)))
        };
        let v = p3.sub(&c.c);
        let u = rotate(&v);
        let delta = u.sub(&v).sum_dim(1); // [P, 1, B]
        let sq = |t: Tensor<3>| t.squeeze_dim::<2>(1);
        let xbar = V3 {
            x: p.x + sq(delta.x),
            y: p.y + sq(delta.y),
            z: p.z + sq(delta.z),
        };
        // Weight-gradient pieces: ∂w/∂p = w(1−w)(α_mn a_n − α_nm a_s), ∂u/∂w = −θ a × u.
        let wg = (spec.options.aps_weight_gradient == WeightGradient::Include).then(|| {
            let dwdp = c.a_n.scale(&a_oth).sub(&c.a_s.scale(&a_own));
            let ww = w.clone() * w.clone().neg().add_scalar(1.0);
            let dudw = c.axis.cross(&u).scale(&c.angle.clone().neg());
            (dwdp, ww, dudw)
        });
        let tangents = dp.map(|dpk| {
            let d3 = V3 {
                x: dpk.x.clone().unsqueeze_dim::<3>(2), // [P, 1, 1]
                y: dpk.y.clone().unsqueeze_dim::<3>(2),
                z: dpk.z.clone().unsqueeze_dim::<3>(2),
            };
            let mut term = rotate(&d3).sub(&d3); // [P, G, B]
            if let Some((dwdp, ww, dudw)) = &wg {
                let dw = ww.clone() * dwdp.dot(&d3);
                term = term.add(&dudw.scale(&dw));
            }
            let s = term.sum_dim(1);
            V3 {
                x: dpk.x + sq(s.x),
                y: dpk.y + sq(s.y),
                z: dpk.z + sq(s.z),
            }
        });
        (xbar, tangents)
    }

    /// (α_w, β_w, α_o, β_o) of every part's APS groups, each `[P, G, 1]`:
    /// the own pair's parameters and the reverse pair's.
    fn group_pair_params(&self, spec: &NetSpec, c: &FrameTensors) -> [Tensor<3>; 4] {
        let (parts, g) = (spec.parts, spec.groups);
        let alpha = alpha_from_raw(self.alpha_raw.val());
        let beta = self.beta.val();
        let pick = |t: &Tensor<1>, idx: &Tensor<1, burn::tensor::Int>| {
            t.clone().select(0, idx.clone()).reshape([parts, g, 1])
        };
        [
            pick(&alpha, &c.pair),
            pick(&beta, &c.pair),
            pick(&alpha, &c.reverse_pair),
            pick(&beta, &c.reverse_pair),
        ]
    }

    /// [`Self::canonical`] through the fused APS op: one `[P, B, 12]` tensor
    /// (x̄, then ∂x̄/∂x_k) from world points `[B, 3]`.
    fn canonical_fused(
        &self,
        spec: &NetSpec,
        c: &FrameTensors,
        points: &Tensor<2>,
    ) -> (V3<2>, [V3<2>; 3]) {
        let out = self.aps_packed(spec, c, points);
        let col = |k: usize| out.clone().narrow(2, k, 1).squeeze_dim::<2>(2); // [P, B]
        let v3 = |k: usize| V3 {
            x: col(k),
            y: col(k + 1),
            z: col(k + 2),
        };
        (v3(0), [v3(3), v3(6), v3(9)])
    }

    /// The fused APS op's output `[P, B, 12]` ([`crate::fused_aps`] layout).
    fn aps_packed(&self, spec: &NetSpec, c: &FrameTensors, points: &Tensor<2>) -> Tensor<3> {
        // [P, G, 4]: α_w, β_w, α_o, β_o
        let params = Tensor::cat(self.group_pair_params(spec, c).to_vec(), 2);
        crate::fused_aps::fused_aps(
            points.clone(),
            c.pose.clone(),
            c.aps_groups.clone(),
            params,
            spec.options.aps_weight_gradient == WeightGradient::Include,
        )
    }

    /// [`Self::canonical`] as one `[P, B, 12]` tensor in the fused APS op's
    /// layout: x̄ (part-local, metres), then ∂x̄/∂x_k for k = 0, 1, 2. The op's
    /// output itself where it runs, else the composite's pieces side by side.
    pub fn canonical_packed(
        &self,
        spec: &NetSpec,
        c: &FrameTensors,
        points: &Tensor<2>,
    ) -> Tensor<3> {
        if fused_aps_here(spec, points) {
            return self.aps_packed(spec, c, points);
        }
        let (xbar, dx) = self.canonical(spec, c, points, &world_components(points));
        let u = |t: Tensor<2>| t.unsqueeze_dim::<3>(2); // [P, B, 1]
        let mut cols = Vec::with_capacity(crate::fused_aps::OUT_FLOATS);
        for v in std::iter::once(xbar).chain(dx) {
            cols.extend([u(v.x), u(v.y), u(v.z)]);
        }
        Tensor::cat(cols, 2)
    }

    /// One frame's MLP input rows: its points `[P, B, 3 + L]` from x̄
    /// `[P, B, 3]` and its limit points `[P, G, 3 + L]` (part-local, no
    /// APS, as in the authors' code), each with the part's latent code.
    fn frame_rows(&self, spec: &NetSpec, c: &FrameTensors, xbar: Tensor<3>) -> [Tensor<3>; 2] {
        let (parts, g) = (spec.parts, spec.groups);
        let b = xbar.dims()[1];
        let z = self.latent(spec, c); // [P, 1, L]
        let latent = z.dims()[2];
        let zb = z.clone().expand([parts, b, latent]);
        let zl = z.expand([parts, g, latent]);
        [
            Tensor::cat(vec![xbar, zb], 2),
            Tensor::cat(vec![c.limit_points.clone(), zl], 2),
        ]
    }

    /// The fused MLP op on the batch's rows `[P, M, 3 + L]` → `[P, M, 4]`
    /// (f, ∂f/∂x̄); `union` as in [`crate::fused::fused_mlp`].
    fn fused_mlp(&self, spec: &NetSpec, v: Tensor<3>, union: UnionRows) -> Tensor<3> {
        let arch = &spec.sdf_arch;
        assert!(
            arch.hidden.iter().all(|&w| w == arch.hidden[0]),
            "fused MLP needs equal hidden widths"
        );
        assert!(
            arch.skip_layers.len() <= 1,
            "fused MLP supports one skip layer"
        );
        let skip = arch
            .skip_layers
            .first()
            .copied()
            .unwrap_or(arch.hidden.len());
        crate::fused::fused_mlp(
            v,
            self.packed_sdf_weights(),
            arch.hidden[0],
            arch.hidden.len(),
            skip,
            arch.softplus_beta,
            spec.fused_negligible_gradient,
            Arc::new(union),
        )
    }

    /// The loss terms of a batch: [`Self::forward`] then
    /// [`crate::losses::losses`], or with `spec.fused` and
    /// `spec.fused_losses` on the CPU the fused MLP's and APS's packed
    /// outputs straight into the fused union-and-losses op
    /// ([`crate::fused_losses`]).
    pub fn forward_losses(
        &self,
        spec: &NetSpec,
        frames: &[FrameInput],
        cfg: &LossConfig,
        targets: &[FrameTargets],
    ) -> LossTerms {
        let device = frames[0].points.device();
        if !(spec.fused && spec.fused_losses && crate::device::is_cpu(&device)) {
            return crate::losses::losses(cfg, &self.forward(spec, frames), targets);
        }
        let n = frames.len();
        let (mut jacs, mut latents, mut limits) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for f in frames {
            jacs.push(self.canonical_packed(spec, &f.constants, &f.points));
            latents.push(self.latent(spec, &f.constants));
            limits.push(f.constants.limit_points.clone());
        }
        // The rows of `frame_rows` for every frame, as one op.
        let row_plan = RowPlan {
            points: frames.iter().map(|f| f.points.dims()[0]).collect(),
            groups: spec.groups,
            latent: spec.projector_arch.output_dim,
        };
        let jac = Tensor::cat(jacs, 1);
        let rows = crate::fused_rows::fused_rows(
            jac.clone(),
            Tensor::cat(latents, 1),
            Tensor::cat(limits, 1),
            Arc::new(row_plan),
        );
        let plan = LossPlan::new(cfg, spec.options.union_k, spec.parts, spec.groups, targets);
        let union = UnionRows::of(&plan, spec.fused_negligible_gradient);
        let mlp = self.fused_mlp(spec, rows, union);
        let terms = crate::fused_losses::fused_losses(mlp, jac, Arc::new(plan));
        crate::losses::from_terms(cfg, terms)
    }

    /// Evaluates frames in one grouped-MLP pass (points of all frames and the
    /// limit points of each frame are rows of the same batch).
    pub fn forward(&self, spec: &NetSpec, frames: &[FrameInput]) -> Vec<FrameOutput> {
        let parts = spec.parts;
        let g = spec.groups;
        let device = frames[0].points.device();
        let mut values = Vec::new();
        let mut tangents: [Vec<Tensor<3>>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let mut sizes = Vec::new();
        let mut canon_tangents = Vec::new();
        for f in frames {
            let b = f.points.dims()[0];
            sizes.push(b);
            let x = world_components(&f.points);
            let (xbar, dx) = self.canonical(spec, &f.constants, &f.points, &x);
            let u = |t: Tensor<2>| t.unsqueeze_dim::<3>(2); // [P, B, 1]
            let xbar = Tensor::cat(vec![u(xbar.x), u(xbar.y), u(xbar.z)], 2);
            values.extend(self.frame_rows(spec, &f.constants, xbar));
            if spec.fused {
                canon_tangents.push(dx);
                continue;
            }
            let latent = spec.projector_arch.output_dim;
            let zeros_b = Tensor::<3>::zeros([parts, b, latent], &device);
            let zeros_l = Tensor::<3>::zeros([parts, g, latent], &device);
            for (k, t) in dx.into_iter().enumerate() {
                tangents[k].push(Tensor::cat(
                    vec![u(t.x), u(t.y), u(t.z), zeros_b.clone()],
                    2,
                ));
                let mut e = vec![0.0f32; 3];
                e[k] = 1.0;
                let ek = Tensor::<3>::from_data(TensorData::new(e, [1, 1, 3]), &device)
                    .expand([parts, g, 3]);
                tangents[k].push(Tensor::cat(vec![ek, zeros_l.clone()], 2));
            }
        }
        let v = Tensor::cat(values, 1); // [P, M, 3 + L]
        let m = v.dims()[1];
        if spec.fused {
            return self.finish_fused(spec, v, &sizes, canon_tangents);
        }
        let [t0, t1, t2] = tangents;
        let t = Tensor::cat(
            vec![Tensor::cat(t0, 1), Tensor::cat(t1, 1), Tensor::cat(t2, 1)],
            1,
        );
        let (fv, ft) = grouped_mlp_tangents(&self.sdf, &spec.sdf_arch, v, t);
        let fv: Tensor<2> = fv.squeeze_dim(2); // [P, M]
        let ft: Tensor<3> = ft.squeeze_dim::<2>(2).reshape([parts, 3, m]); // [P, 3, M]
        let mut outputs = Vec::with_capacity(frames.len());
        let mut offset = 0;
        for &b in &sizes {
            let rows = |t: &Tensor<2>, a: usize, n: usize| t.clone().slice([0..parts, a..a + n]);
            let trow = |k: usize, a: usize, n: usize| {
                ft.clone()
                    .slice([0..parts, k..k + 1, a..a + n])
                    .squeeze_dim::<2>(1)
            };
            let part_sdf = rows(&fv, offset, b);
            let part_grad = V3 {
                x: trow(0, offset, b),
                y: trow(1, offset, b),
                z: trow(2, offset, b),
            };
            let limit_sdf = rows(&fv, offset + b, g);
            let limit_grad = Tensor::stack::<3>(
                vec![
                    trow(0, offset + b, g),
                    trow(1, offset + b, g),
                    trow(2, offset + b, g),
                ],
                2,
            );
            offset += b + g;
            let (sdf, grad) = soft_union(&part_sdf, &part_grad, spec.options.union_k);
            outputs.push(FrameOutput {
                part_sdf,
                part_grad,
                sdf,
                grad,
                limit_sdf,
                limit_grad,
            });
        }
        outputs
    }
}

impl UnifNet {
    /// θ `[P, K]`: every layer's effective `W` (row-major) then `b`.
    pub fn packed_sdf_weights(&self) -> Tensor<2> {
        let parts = self.sdf[0].v.val().dims()[0];
        let mut pieces = Vec::with_capacity(2 * self.sdf.len());
        for layer in &self.sdf {
            let [_, i, o] = layer.v.val().dims();
            pieces.push(layer.weight().reshape([parts, i * o]));
            pieces.push(layer.b.val().reshape([parts, o]));
        }
        Tensor::cat(pieces, 1)
    }

    /// The fused path: one op gives f and ∂f/∂x̄; world gradients are
    /// `∂f/∂x_k = Σ_i ∂f/∂x̄_i · ∂x̄_i/∂x_k` with the APS tangents.
    fn finish_fused(
        &self,
        spec: &NetSpec,
        v: Tensor<3>,
        sizes: &[usize],
        canon_tangents: Vec<[V3<2>; 3]>,
    ) -> Vec<FrameOutput> {
        let parts = spec.parts;
        let g = spec.groups;
        // Every row swept: the composite losses read every part's ∂f/∂x̄.
        let out = self.fused_mlp(spec, v, UnionRows::default()); // [P, M, 4]
        let col = |k: usize, a: usize, n: usize| -> Tensor<2> {
            out.clone()
                .slice([0..parts, a..a + n, k..k + 1])
                .squeeze_dim::<2>(2)
        };
        let mut outputs = Vec::with_capacity(sizes.len());
        let mut offset = 0;
        for (&b, dx) in sizes.iter().zip(canon_tangents) {
            let part_sdf = col(0, offset, b);
            let gc = V3 {
                x: col(1, offset, b),
                y: col(2, offset, b),
                z: col(3, offset, b),
            };
            let part_grad = V3 {
                x: gc.dot(&dx[0]),
                y: gc.dot(&dx[1]),
                z: gc.dot(&dx[2]),
            };
            let limit_sdf = col(0, offset + b, g);
            let limit_grad = out
                .clone()
                .slice([0..parts, offset + b..offset + b + g, 1..4]);
            offset += b + g;
            let (sdf, grad) = soft_union(&part_sdf, &part_grad, spec.options.union_k);
            outputs.push(FrameOutput {
                part_sdf,
                part_grad,
                sdf,
                grad,
                limit_sdf,
                limit_grad,
            });
        }
        outputs
    }
}

/// Whether APS runs through the fused op: asked for, and on the CPU (its
/// only kernel); elsewhere the composite runs.
fn fused_aps_here(spec: &NetSpec, points: &Tensor<2>) -> bool {
    spec.options.aps && spec.fused_aps && crate::device::is_cpu(&points.device())
}

/// World points `[B, 3]` as `[1, B]` per component.
fn world_components(points: &Tensor<2>) -> V3<2> {
    let b = points.dims()[0];
    let cols = points.clone().swap_dims(0, 1); // [3, B]
    let comp = |i: usize| cols.clone().slice([i..i + 1, 0..b]); // [1, B]
    V3 {
        x: comp(0),
        y: comp(1),
        z: comp(2),
    }
}

/// Soft union over parts (dim 0): F = Σ s_n f_n with s = softmax(−k f), and
/// ∇F = Σ s_n (1 − k (f_n − F)) ∇f_n.
pub fn soft_union(f: &Tensor<2>, grad: &V3<2>, k: f32) -> (Tensor<2>, V3<2>) {
    let s = softmax(f.clone().mul_scalar(-k), 0);
    let value = (s.clone() * f.clone()).sum_dim(0); // [1, B]
    let coef = s * (f.clone() - value.clone()).mul_scalar(-k).add_scalar(1.0);
    let g = grad.scale(&coef).sum_dim(0);
    (value, g)
}

fn skip_concat(h: Tensor<3>, input: &Tensor<3>) -> Tensor<3> {
    Tensor::cat(vec![h, input.clone()], 2).mul_scalar(std::f32::consts::FRAC_1_SQRT_2)
}

/// Grouped MLP on values only: `[P, M, in]` → `[P, M, out]`.
pub fn grouped_mlp_values(
    layers: &[GroupedLayer],
    arch: &MlpArchitecture,
    input: Tensor<3>,
) -> Tensor<3> {
    let last = layers.len() - 1;
    let mut h = input.clone();
    for (l, layer) in layers.iter().enumerate() {
        if arch.skip_layers.contains(&l) {
            h = skip_concat(h, &input);
        }
        h = h.matmul(layer.weight()) + layer.b.val();
        if l < last {
            h = softplus(h, arch.softplus_beta as f64);
        }
    }
    h
}

/// Grouped MLP with three tangents: values `[P, M, in]`, tangents
/// `[P, 3M, in]` (direction-major) → values `[P, M, out]`, tangents `[P, 3M, out]`.
pub fn grouped_mlp_tangents(
    layers: &[GroupedLayer],
    arch: &MlpArchitecture,
    values: Tensor<3>,
    tangents: Tensor<3>,
) -> (Tensor<3>, Tensor<3>) {
    let [parts, m, _] = values.dims();
    let beta = arch.softplus_beta;
    let last = layers.len() - 1;
    let input = Tensor::cat(vec![values, tangents], 1); // [P, 4M, in]
    let mut h = input.clone();
    for (l, layer) in layers.iter().enumerate() {
        if arch.skip_layers.contains(&l) {
            h = skip_concat(h, &input);
        }
        let y = h.matmul(layer.weight());
        let out = y.dims()[2];
        let yv = y.clone().slice([0..parts, 0..m, 0..out]) + layer.b.val();
        let yt = y.slice([0..parts, m..4 * m, 0..out]);
        if l < last {
            let hv = softplus(yv.clone(), beta as f64);
            let sg = sigmoid(yv.mul_scalar(beta)).unsqueeze_dim::<4>(1); // [P, 1, M, out]
            let ht = (yt.reshape([parts, 3, m, out]) * sg).reshape([parts, 3 * m, out]);
            h = Tensor::cat(vec![hv, ht], 1);
        } else {
            h = Tensor::cat(vec![yv, yt], 1);
        }
    }
    let out = h.dims()[2];
    (
        h.clone().slice([0..parts, 0..m, 0..out]),
        h.slice([0..parts, m..4 * m, 0..out]),
    )
}
