//! Seeded initialisation of a UNIF model: SAL's geometric initialisation in
//! bone-local coordinates ("bone-centred initialisation": every part starts
//! as a small sphere at its bone centre) and a near-zero pose projector.
//!
//! A tiny self-contained generator (SplitMix64 + Box–Muller) keeps this crate
//! free of dependencies and makes the init identical everywhere.

use serde::{Deserialize, Serialize};

use crate::mlp::GroupedMlp;
use crate::model::{UnifModel, zero_model};
use crate::parts::PartTable;
use crate::skeleton::Skeleton;

/// Deterministic SplitMix64 generator with normal and uniform draws.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator seeded with `seed` (mixed with the golden-ratio constant, so 0 is fine).
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// How the last layer's bias is set at initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SphereInit {
    /// Bias −r, as in SAL/IGR and the authors' code. With Softplus(100) the
    /// accumulated softplus(0) offsets leave f_n(t_n) ≈ +0.14: no surface yet.
    Authors,
    /// Bias chosen so that f_n(t_n) = −r exactly at z = 0: every part's
    /// zero set really exists around its bone centre (default). It is a
    /// sphere of radius ≈ r only with `input_scale` ≈ 10; at the paper's
    /// scale 1 it is an irregular blob whose radius spreads over 0.2 m
    /// ([`geometric_init`]).
    #[default]
    ExactRadius,
}

/// Initialisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitConfig {
    /// Seed of the weight draws.
    pub seed: u64,
    /// Radius r of the initial spheres, metres.
    pub radius: f32,
    /// How the last layer's bias is set.
    pub sphere: SphereInit,
    /// Hidden width of the part networks (64 in the paper).
    pub width: usize,
    /// Length of z (4 in the paper).
    pub latent: usize,
    /// Std of the projector's last layer (z ≈ 0 at start).
    pub projector_last_std: f32,
    /// s of [`geometric_init`]: each part network starts as g(s·x)/s with g
    /// the geometric init (1: the paper's; see there).
    #[serde(default = "unit_scale")]
    pub input_scale: f32,
}

fn unit_scale() -> f32 {
    1.0
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            radius: 0.01,
            sphere: SphereInit::default(),
            width: 64,
            latent: 4,
            projector_last_std: 1e-5,
            input_scale: 1.0,
        }
    }
}

/// Geometric initialisation of the part networks: hidden `W ~ N(0, 2/out)`,
/// `b = 0`; last `W ~ N(√π/√in, 1e-5²)`, `b = −r` (or exact radius).
///
/// `input_scale` s > 1 makes each network g(s·x)/s (the weights reading the
/// input, in the first and the skip layer, ×s; the last layer ÷s): the
/// same function family, but inputs near the r = 1 cm sphere reach
/// pre-activations s times larger against Softplus(100)'s 1 cm smoothing.
/// At s = 1 (the paper's) they stay inside it, the softplus(0) offsets act
/// as centimetre-size random biases, and the zero sets start as irregular
/// blobs whose radii spread over 0.2 m; s = 10 brings the spread to
/// ≈ 5 cm. The rest is the geometric init itself: at width 64 its slope
/// depends on the direction (0.3–1.5), so even in the ReLU limit the radii
/// spread 6–35 mm (measured in the tests below).
pub fn geometric_init(
    mlp: &mut GroupedMlp,
    rng: &mut SplitMix64,
    radius: f32,
    sphere: SphereInit,
    input_scale: f32,
) {
    let last = mlp.layers.len() - 1;
    let input_dim = mlp.arch.input_dim;
    let skips = mlp.arch.skip_layers.clone();
    for (l, layer) in mlp.layers.iter_mut().enumerate() {
        if l < last {
            let std = (2.0 / layer.out_dim as f64).sqrt();
            layer
                .weight
                .iter_mut()
                .for_each(|w| *w = (rng.normal() * std) as f32);
            layer.bias.iter_mut().for_each(|b| *b = 0.0);
        } else {
            let mean = std::f64::consts::PI.sqrt() / (layer.in_dim as f64).sqrt();
            layer
                .weight
                .iter_mut()
                .for_each(|w| *w = (mean + rng.normal() * 1e-5) as f32);
            layer.bias.iter_mut().for_each(|b| *b = -radius);
        }
        if input_scale != 1.0 {
            let (i_dim, o_dim) = (layer.in_dim, layer.out_dim);
            // Rows `[from, i_dim)` of each part's `[in][out]` block read the
            // network input: all of layer 0, the appended input of a skip.
            let from = if l == 0 {
                Some(0)
            } else if skips.contains(&l) {
                Some(i_dim - input_dim)
            } else {
                None
            };
            for part in 0..mlp.parts {
                let w = &mut layer.weight[part * i_dim * o_dim..(part + 1) * i_dim * o_dim];
                if let Some(from) = from {
                    w[from * o_dim..].iter_mut().for_each(|v| *v *= input_scale);
                }
                if l == last {
                    w.iter_mut().for_each(|v| *v /= input_scale);
                }
            }
        }
    }
    if sphere == SphereInit::ExactRadius {
        let input = vec![0.0; mlp.arch.input_dim];
        for part in 0..mlp.parts {
            let f0 = mlp.forward(part, &input, &[]).0[0];
            // f0 = (value without bias) − r, so shift by −(f0 + r).
            mlp.layers[last].bias[part] -= f0 + radius;
        }
    }
}

/// PyTorch-style uniform init `U(−1/√in, 1/√in)` for hidden layers and a
/// near-zero last layer.
pub fn projector_init(mlp: &mut GroupedMlp, rng: &mut SplitMix64, last_std: f32) {
    let last = mlp.layers.len() - 1;
    for (l, layer) in mlp.layers.iter_mut().enumerate() {
        if l < last {
            let bound = 1.0 / (layer.in_dim as f64).sqrt();
            layer
                .weight
                .iter_mut()
                .for_each(|w| *w = ((rng.uniform() * 2.0 - 1.0) * bound) as f32);
            layer
                .bias
                .iter_mut()
                .for_each(|b| *b = ((rng.uniform() * 2.0 - 1.0) * bound) as f32);
        } else {
            layer
                .weight
                .iter_mut()
                .for_each(|w| *w = (rng.normal() * last_std as f64) as f32);
            layer.bias.iter_mut().for_each(|b| *b = 0.0);
        }
    }
}

/// A freshly initialised model (bone-centred spheres, z ≈ 0, α = 2, β = 0).
pub fn init_model(skeleton: Skeleton, parts: PartTable, cfg: &InitConfig) -> UnifModel {
    let mut m = zero_model(skeleton, parts, cfg.width, cfg.latent);
    let mut rng = SplitMix64::new(cfg.seed);
    geometric_init(
        &mut m.sdf,
        &mut rng,
        cfg.radius,
        cfg.sphere,
        cfg.input_scale,
    );
    projector_init(&mut m.projector, &mut rng, cfg.projector_last_std);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::Pose;
    use glam::Vec3;

    fn model(sphere: SphereInit) -> UnifModel {
        let s = Skeleton::smpl_mean();
        let t = PartTable::smpl(&s).unwrap();
        init_model(
            s,
            t,
            &InitConfig {
                sphere,
                ..Default::default()
            },
        )
    }

    #[test]
    fn generator_is_deterministic_and_normal() {
        let mut a = SplitMix64::new(3);
        let mut b = SplitMix64::new(3);
        let xs: Vec<f64> = (0..20000).map(|_| a.normal()).collect();
        let ys: Vec<f64> = (0..20000).map(|_| b.normal()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    #[test]
    fn exact_radius_init_makes_small_spheres_at_bone_centres() {
        let m = model(SphereInit::ExactRadius);
        m.validate().unwrap();
        let posed = m.pose(&Pose::rest(24)).unwrap();
        for n in 0..20 {
            let c = posed.frames[n].translation;
            let at_centre = posed.part_sdf(n, c).sdf;
            assert!(
                (at_centre + 0.01).abs() < 1e-3,
                "part {n}: f(t_n) = {at_centre}"
            );
            // Distance-like: grows monotonically away from the centre and is
            // outside by 0.5 m (width-64 softplus nets give a rounded bowl,
            // not an exact cone; measured slopes 0.3–1.5 at 1 m).
            for dir in [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X] {
                let mut prev = posed.part_sdf(n, c + dir * 0.1).sdf;
                for d in [0.2f32, 0.5, 1.0] {
                    let f = posed.part_sdf(n, c + dir * d).sdf;
                    assert!(f > prev, "part {n}: not increasing at {d} m");
                    prev = f;
                }
                assert!(posed.part_sdf(n, c + dir * 0.5).sdf > 0.02);
            }
            // The bone centre belongs to its own part.
            assert_eq!(posed.evaluate(c).label, n);
        }
    }

    /// Distance from t_n to the first zero crossing of f_n along each of 26
    /// directions (metres; 1 m when there is none within 1 m).
    fn zero_set_radii(m: &UnifModel, n: usize) -> Vec<f32> {
        let posed = m.pose(&Pose::rest(24)).unwrap();
        let c = posed.frames[n].translation;
        let mut radii = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if (dx, dy, dz) == (0, 0, 0) {
                        continue;
                    }
                    let dir = Vec3::new(dx as f32, dy as f32, dz as f32).normalize();
                    let r = (1..=1000)
                        .map(|k| k as f32 * 1e-3)
                        .find(|&d| posed.part_sdf(n, c + dir * d).sdf > 0.0)
                        .unwrap_or(1.0);
                    radii.push(r);
                }
            }
        }
        radii
    }

    #[test]
    fn input_scale_turns_the_initial_blobs_into_spheres() {
        let make = |input_scale: f32| {
            let s = Skeleton::smpl_mean();
            let t = PartTable::smpl(&s).unwrap();
            init_model(
                s,
                t,
                &InitConfig {
                    input_scale,
                    ..Default::default()
                },
            )
        };
        let (paper, scaled) = (make(1.0), make(10.0));
        let spread = |m: &UnifModel| {
            let mut worst = 0.0f32;
            for n in 0..20 {
                let r = zero_set_radii(m, n);
                let (lo, hi) = r
                    .iter()
                    .fold((f32::MAX, 0.0f32), |(a, b), &x| (a.min(x), b.max(x)));
                worst = worst.max(hi - lo);
            }
            worst
        };
        let (sp, ss) = (spread(&paper), spread(&scaled));
        // The paper's init: zero-set radii spread over 0.22 m (blobs).
        assert!(sp > 0.1, "paper init radius spread {sp} m");
        // s = 10: 0.047 m measured. Not all of it goes: even in the ReLU
        // limit (s = 1000) the width-64 geometric init's slope depends on the
        // direction (0.3–1.5), so the radii still spread 6–35 mm around the
        // exact f(t_n) = −r.
        assert!(
            ss < 0.06 && ss < sp / 3.0,
            "scaled init radius spread {ss} m (paper: {sp} m)"
        );
        for n in 0..20 {
            for r in zero_set_radii(&scaled, n) {
                assert!((0.005..0.08).contains(&r), "part {n}: radius {r} m");
            }
        }
    }

    #[test]
    fn authors_init_has_no_surface_at_the_centre() {
        let m = model(SphereInit::Authors);
        let posed = m.pose(&Pose::rest(24)).unwrap();
        let f = posed.part_sdf(5, posed.frames[5].translation).sdf;
        assert!(f > 0.05, "f(t_n) = {f}: the notes measured ≈ +0.14");
    }

    #[test]
    fn projector_output_is_near_zero() {
        let m = model(SphereInit::ExactRadius);
        let posed = m.pose(&Pose::rest(24)).unwrap();
        for z in &posed.latents {
            assert!(z.iter().all(|v| v.abs() < 1e-3));
        }
    }
}
