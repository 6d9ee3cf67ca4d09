//! Grouped MLPs: one small network per part, stored as stacked weights so
//! that all parts run as one batched matmul in burn and WGSL.
//!
//! Layout of a layer: `weight[part][in][out]` (row-major, `y = x·W + b`),
//! `bias[part][out]`. Activations are Softplus(β) between layers, none after
//! the last. A skip layer concatenates the network input again and divides
//! the concatenation by √2 (IGR).

use serde::{Deserialize, Serialize};

/// Shape of a grouped MLP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpArchitecture {
    /// Width of the network input (SDF nets: 3 + latent; projectors: 12 · parts).
    pub input_dim: usize,
    /// Widths of the hidden activations (IGR: 8 × 64).
    pub hidden: Vec<usize>,
    /// Width of the output (1 for the SDF nets, the latent length for projectors).
    pub output_dim: usize,
    /// Layer indices whose input is `cat(h, input)/√2` (IGR: `[4]`).
    pub skip_layers: Vec<usize>,
    /// β of Softplus(β): `softplus(x) = ln(1 + e^{βx})/β`.
    pub softplus_beta: f32,
}

/// Widest layer (input, hidden or output) a stored architecture may have.
pub const MAX_MLP_WIDTH: usize = 4096;
/// Most hidden layers.
pub const MAX_MLP_HIDDEN_LAYERS: usize = 64;
/// Largest Softplus β.
pub const MAX_SOFTPLUS_BETA: f32 = 1.0e4;

impl MlpArchitecture {
    /// Checks the architecture before anything of its size is allocated:
    /// widths in 1..=[`MAX_MLP_WIDTH`], at most [`MAX_MLP_HIDDEN_LAYERS`]
    /// hidden layers, skip layers in 1..=hidden count, each wider than the
    /// input (the skip concatenates it), Softplus β finite in (0, 10⁴].
    pub fn validate(&self) -> Result<(), String> {
        for (key, w) in [
            ("input_dim", self.input_dim),
            ("output_dim", self.output_dim),
        ] {
            if !(1..=MAX_MLP_WIDTH).contains(&w) {
                return Err(format!("{key} = {w} must be in 1..={MAX_MLP_WIDTH}"));
            }
        }
        if self.hidden.len() > MAX_MLP_HIDDEN_LAYERS {
            return Err(format!(
                "{} hidden layers, at most {MAX_MLP_HIDDEN_LAYERS}",
                self.hidden.len()
            ));
        }
        if let Some((i, w)) = self
            .hidden
            .iter()
            .enumerate()
            .find(|(_, w)| !(1..=MAX_MLP_WIDTH).contains(*w))
        {
            return Err(format!("hidden[{i}] = {w} must be in 1..={MAX_MLP_WIDTH}"));
        }
        for (k, &l) in self.skip_layers.iter().enumerate() {
            if l == 0 || l > self.hidden.len() {
                return Err(format!(
                    "skip_layers[{k}] = {l} must be in 1..={}",
                    self.hidden.len()
                ));
            }
            if self.skip_layers[..k].contains(&l) {
                return Err(format!("skip_layers lists {l} twice"));
            }
            if self.hidden[l - 1] <= self.input_dim {
                return Err(format!(
                    "skip layer {l}: width {} must exceed the input {}",
                    self.hidden[l - 1],
                    self.input_dim
                ));
            }
        }
        let b = self.softplus_beta;
        if !(b.is_finite() && b > 0.0 && b <= MAX_SOFTPLUS_BETA) {
            return Err(format!(
                "softplus_beta = {b} must be finite and in (0, {MAX_SOFTPLUS_BETA}]"
            ));
        }
        Ok(())
    }

    /// IGR's part network: input 7 (x̄ and z), 8 hidden layers of `width`,
    /// skip at layer 4, Softplus(100), 1 output.
    pub fn igr(input_dim: usize, width: usize) -> Self {
        Self {
            input_dim,
            hidden: vec![width; 8],
            output_dim: 1,
            skip_layers: vec![4],
            softplus_beta: 100.0,
        }
    }

    /// The pose-condition projector 240 → 16 → 16 → 4.
    pub fn projector(input_dim: usize, width: usize, output_dim: usize) -> Self {
        Self {
            input_dim,
            hidden: vec![width; 2],
            output_dim,
            skip_layers: vec![],
            softplus_beta: 100.0,
        }
    }

    /// (in, out) of every linear layer. A layer that feeds a skip layer
    /// outputs `width − input_dim` so that the concatenation keeps `width`.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = vec![self.input_dim];
        dims.extend(&self.hidden);
        dims.push(self.output_dim);
        (0..dims.len() - 1)
            .map(|l| {
                let out = if self.skip_layers.contains(&(l + 1)) {
                    // `validate` refuses skips no wider than the input.
                    dims[l + 1].saturating_sub(self.input_dim)
                } else {
                    dims[l + 1]
                };
                (dims[l], out)
            })
            .collect()
    }

    /// Number of linear layers (hidden layers + the output layer).
    pub fn layer_count(&self) -> usize {
        self.hidden.len() + 1
    }
}

/// One grouped linear layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupedLinear {
    /// Input width of the layer.
    pub in_dim: usize,
    /// Output width of the layer.
    pub out_dim: usize,
    /// `[parts][in][out]`
    pub weight: Vec<f32>,
    /// `[parts][out]`
    pub bias: Vec<f32>,
}

/// A grouped MLP: architecture and the effective weights of all parts
/// (weight normalisation already folded in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupedMlp {
    /// The layer widths, skips and softplus β shared by every part.
    pub arch: MlpArchitecture,
    /// Number of parts (independent networks) in the group.
    pub parts: usize,
    /// The layers, input first.
    pub layers: Vec<GroupedLinear>,
}

/// Softplus(β) and its derivative sigmoid(βx), stable for large |βx|.
pub fn softplus(x: f32, beta: f32) -> (f32, f32) {
    let bx = beta * x;
    let value = if bx > 20.0 {
        x
    } else if bx < -20.0 {
        bx.exp() / beta
    } else {
        bx.exp().ln_1p() / beta
    };
    (value, crate::aps::sigmoid(bx))
}

/// Whether [`GroupedMlp::forward`] carries tangents.
pub const MAX_TANGENTS: usize = 3;

impl GroupedMlp {
    /// Zero-weight network of this shape (callers fill it).
    pub fn zeros(arch: MlpArchitecture, parts: usize) -> Self {
        let layers = arch
            .layer_dims()
            .into_iter()
            .map(|(i, o)| GroupedLinear {
                in_dim: i,
                out_dim: o,
                weight: vec![0.0; parts * i * o],
                bias: vec![0.0; parts * o],
            })
            .collect();
        Self {
            arch,
            parts,
            layers,
        }
    }

    /// Checks that every layer matches the architecture.
    pub fn check_shapes(&self) -> Result<(), String> {
        self.arch.validate()?;
        let dims = self.arch.layer_dims();
        if dims.len() != self.layers.len() {
            return Err(format!(
                "architecture has {} layers, weights have {}",
                dims.len(),
                self.layers.len()
            ));
        }
        for (l, ((i, o), layer)) in dims.iter().zip(&self.layers).enumerate() {
            if layer.in_dim != *i
                || layer.out_dim != *o
                || layer.weight.len() != self.parts * i * o
                || layer.bias.len() != self.parts * o
            {
                return Err(format!(
                    "layer {l}: expected {}x{}x{} weights and {}x{} biases, got {} and {}",
                    self.parts,
                    i,
                    o,
                    self.parts,
                    o,
                    layer.weight.len(),
                    layer.bias.len()
                ));
            }
            if layer
                .weight
                .iter()
                .chain(&layer.bias)
                .any(|v| !v.is_finite())
            {
                return Err(format!("layer {l} has non-finite weights"));
            }
        }
        Ok(())
    }

    /// Forward pass of part `part` on one input, carrying `T ≤ 3` tangent
    /// directions (forward-mode derivatives of the input). Returns the output
    /// values and their tangents `[t][out]`.
    pub fn forward(
        &self,
        part: usize,
        input: &[f32],
        tangents: &[Vec<f32>],
    ) -> (Vec<f32>, Vec<Vec<f32>>) {
        debug_assert_eq!(input.len(), self.arch.input_dim);
        let beta = self.arch.softplus_beta;
        let inv_sqrt2 = std::f32::consts::FRAC_1_SQRT_2;
        let mut h = input.to_vec();
        let mut ht: Vec<Vec<f32>> = tangents.to_vec();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            if self.arch.skip_layers.contains(&l) {
                h.extend_from_slice(input);
                h.iter_mut().for_each(|v| *v *= inv_sqrt2);
                for (t, tin) in ht.iter_mut().zip(tangents) {
                    t.extend_from_slice(tin);
                    t.iter_mut().for_each(|v| *v *= inv_sqrt2);
                }
            }
            let (i_dim, o_dim) = (layer.in_dim, layer.out_dim);
            let w = &layer.weight[part * i_dim * o_dim..(part + 1) * i_dim * o_dim];
            let b = &layer.bias[part * o_dim..(part + 1) * o_dim];
            let mut y = b.to_vec();
            let mut yt = vec![vec![0.0f32; o_dim]; ht.len()];
            for i in 0..i_dim {
                let row = &w[i * o_dim..(i + 1) * o_dim];
                let hi = h[i];
                for o in 0..o_dim {
                    y[o] += hi * row[o];
                }
                for (t, yt) in ht.iter().zip(yt.iter_mut()) {
                    let ti = t[i];
                    if ti != 0.0 {
                        for o in 0..o_dim {
                            yt[o] += ti * row[o];
                        }
                    }
                }
            }
            if l < last {
                for o in 0..o_dim {
                    let (v, d) = softplus(y[o], beta);
                    y[o] = v;
                    for t in yt.iter_mut() {
                        t[o] *= d;
                    }
                }
            }
            h = y;
            ht = yt;
        }
        (h, ht)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    pub(crate) fn random_mlp(
        rng: &mut StdRng,
        arch: MlpArchitecture,
        parts: usize,
        scale: f32,
    ) -> GroupedMlp {
        let mut m = GroupedMlp::zeros(arch, parts);
        for layer in &mut m.layers {
            let s = scale / (layer.in_dim as f32).sqrt();
            layer
                .weight
                .iter_mut()
                .for_each(|w| *w = rng.random_range(-s..s));
            layer
                .bias
                .iter_mut()
                .for_each(|b| *b = rng.random_range(-0.1..0.1));
        }
        m
    }

    #[test]
    fn igr_layer_dims() {
        let a = MlpArchitecture::igr(7, 64);
        let dims = a.layer_dims();
        assert_eq!(dims.len(), 9);
        assert_eq!(dims[0], (7, 64));
        assert_eq!(dims[3], (64, 57));
        assert_eq!(dims[4], (64, 64));
        assert_eq!(dims[8], (64, 1));
        let p = MlpArchitecture::projector(240, 16, 4);
        assert_eq!(p.layer_dims(), vec![(240, 16), (16, 16), (16, 4)]);
    }

    #[test]
    fn softplus_is_smooth_and_stable() {
        let beta = 100.0;
        assert!((softplus(0.0, beta).0 - 2f32.ln() / beta).abs() < 1e-7);
        assert_eq!(softplus(10.0, beta).0, 10.0);
        assert!(softplus(-10.0, beta).0 >= 0.0);
        for x in [-0.3f32, -0.05, -0.01, 0.0, 0.01, 0.05, 0.3] {
            let h = 1e-4;
            let fd = (softplus(x + h, beta).0 - softplus(x - h, beta).0) / (2.0 * h);
            assert!((fd - softplus(x, beta).1).abs() < 2e-3, "x={x}");
        }
    }

    #[test]
    fn tangents_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(31);
        let mut arch = MlpArchitecture::igr(7, 16);
        arch.softplus_beta = 10.0; // smoother, so central differences are accurate
        let m = random_mlp(&mut rng, arch, 3, 1.5);
        m.check_shapes().unwrap();
        for part in 0..3 {
            let x: Vec<f32> = (0..7).map(|_| rng.random_range(-0.5..0.5)).collect();
            let tangents: Vec<Vec<f32>> = (0..3)
                .map(|k| (0..7).map(|i| if i == k { 1.0 } else { 0.0 }).collect())
                .collect();
            let (_, t) = m.forward(part, &x, &tangents);
            for k in 0..3 {
                let h = 1e-2;
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[k] += h;
                xm[k] -= h;
                let fd =
                    (m.forward(part, &xp, &[]).0[0] - m.forward(part, &xm, &[]).0[0]) / (2.0 * h);
                assert!(
                    (fd - t[k][0]).abs() < 1e-3 * (1.0 + fd.abs()),
                    "part {part} dir {k}: {fd} vs {}",
                    t[k][0]
                );
            }
        }
    }

    #[test]
    fn parts_are_independent() {
        let mut rng = StdRng::seed_from_u64(32);
        let mut m = random_mlp(&mut rng, MlpArchitecture::igr(7, 8), 2, 1.0);
        let x = vec![0.1; 7];
        let before = m.forward(0, &x, &[]).0[0];
        // Changing part 1's weights leaves part 0 unchanged.
        for layer in &mut m.layers {
            let n = layer.in_dim * layer.out_dim;
            layer.weight[n..].iter_mut().for_each(|w| *w += 1.0);
        }
        assert_eq!(m.forward(0, &x, &[]).0[0], before);
        assert_ne!(m.forward(1, &x, &[]).0[0], before);
        let mut bad = m.clone();
        bad.layers[2].bias.pop();
        assert!(bad.check_shapes().is_err());
    }
}
