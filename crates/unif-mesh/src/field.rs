//! The union SDF as a field over batches of world points (metres, world
//! frame): the [`UnionField`] trait every evaluator implements (the CPU
//! field and the per-point reference in [`crate::cpu_field`], the closed-form
//! [`AnalyticField`], unif-gpu's WGSL field), the values it returns, and
//! [`FieldChoice`], the one policy for which evaluator meshes.

use glam::Vec3;

use crate::MeshError;

/// Part value stored where a point's mask skipped the part.
pub const SKIPPED: f32 = 3.0e38;

/// Mask with the first `parts` bits set.
pub fn all_parts(parts: usize) -> u32 {
    if parts >= 32 {
        u32::MAX
    } else {
        (1u32 << parts) - 1
    }
}

/// Values of a field at a batch of points.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FieldValues {
    /// F per point (metres).
    pub sdf: Vec<f32>,
    /// argmin part per point.
    pub label: Vec<u32>,
    /// f_n per point, `[point][part]`; [`SKIPPED`] where the mask bit is clear.
    pub parts: Vec<f32>,
}

/// A union of part SDFs that can be evaluated on a batch of world points,
/// each with a mask of the parts to evaluate (bit n: part n).
pub trait UnionField {
    /// Number of parts n (mask bits used).
    fn part_count(&self) -> usize;
    /// Soft-union sharpness k (per metre) used to combine the parts.
    fn union_k(&self) -> f32;
    /// F, labels and part values at `points` (`masks.len() == points.len()`).
    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, MeshError>;
}

/// Checks that a field got one mask per point.
pub fn check_lengths(points: &[Vec3], masks: &[u32]) -> Result<(), MeshError> {
    if points.len() != masks.len() {
        return Err(MeshError::Lengths {
            points: points.len(),
            masks: masks.len(),
        });
    }
    Ok(())
}

/// Soft union over the masked entries of one point's part values, exactly
/// as the shader's `soft_union` (and `unif_core::union::soft_union`).
pub fn masked_soft_union(values: &[f32], mask: u32, k: f32) -> (f32, u32) {
    let mut min = SKIPPED;
    let mut label = 0u32;
    for (n, &f) in values.iter().enumerate() {
        if mask & (1 << n) != 0 && f < min {
            min = f;
            label = n as u32;
        }
    }
    let (mut total, mut weighted) = (0.0f32, 0.0f32);
    for (n, &f) in values.iter().enumerate() {
        if mask & (1 << n) != 0 {
            let s = (-k * (f - min)).exp();
            total += s;
            weighted += s * f;
        }
    }
    (weighted / total, label)
}

/// Closed-form part SDFs (metres) combined with the soft union.
pub struct AnalyticField {
    /// f_n as closures of a world point (metres).
    pub parts: Vec<Box<dyn Fn(Vec3) -> f32 + Send + Sync>>,
    /// Soft-union sharpness k, per metre.
    pub union_k: f32,
}

impl UnionField for AnalyticField {
    fn part_count(&self) -> usize {
        self.parts.len()
    }
    fn union_k(&self) -> f32 {
        self.union_k
    }
    fn evaluate(&mut self, points: &[Vec3], masks: &[u32]) -> Result<FieldValues, MeshError> {
        check_lengths(points, masks)?;
        let mut out = FieldValues::default();
        for (&x, &m) in points.iter().zip(masks) {
            let start = out.parts.len();
            for (n, f) in self.parts.iter().enumerate() {
                out.parts
                    .push(if m & (1 << n) != 0 { f(x) } else { SKIPPED });
            }
            let (f, l) = masked_soft_union(&out.parts[start..], m, self.union_k);
            out.sdf.push(f);
            out.label.push(l);
        }
        Ok(out)
    }
}

/// Which evaluator meshes: the one policy of the CLI, the viewer, eval and
/// the web demo.
///
/// - `Auto`: the WGSL field on a hardware GPU adapter; otherwise (no
///   adapter, or a software one such as lavapipe, which runs the shader on
///   the same cores more slowly than the CPU field) the CPU field.
/// - `Gpu`: the WGSL field on whatever adapter opens (lavapipe too); an
///   error when none does.
/// - `Cpu`: the CPU field.
///
/// An explicit choice that cannot be honoured is an error everywhere; only
/// `Auto` falls back.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FieldChoice {
    /// A hardware GPU if one opens, else the CPU field.
    #[default]
    Auto,
    /// The WGSL field on any adapter; an error without one.
    Gpu,
    /// The CPU field.
    Cpu,
}

impl FieldChoice {
    /// The lowercase name used on command lines and in configs.
    pub fn name(self) -> &'static str {
        match self {
            FieldChoice::Auto => "auto",
            FieldChoice::Gpu => "gpu",
            FieldChoice::Cpu => "cpu",
        }
    }

    /// The field this choice resolves to, given whether an adapter opened
    /// and whether it is hardware (`adapter`: `Some(hardware)`): the policy
    /// above as a pure function. `Err` (the choice's name) for an explicit
    /// `Gpu` without an adapter.
    pub fn resolve(self, adapter: Option<bool>) -> Result<FieldPath, &'static str> {
        match (self, adapter) {
            (FieldChoice::Cpu, _) => Ok(FieldPath::Cpu),
            (FieldChoice::Gpu, Some(_)) => Ok(FieldPath::Gpu),
            (FieldChoice::Gpu, None) => Err("gpu"),
            (FieldChoice::Auto, Some(true)) => Ok(FieldPath::Gpu),
            (FieldChoice::Auto, Some(false) | None) => Ok(FieldPath::Cpu),
        }
    }
}

/// The field a [`FieldChoice`] resolved to: what actually evaluates (no
/// `Auto`). Serialised as `"gpu"` / `"cpu"`, the names of the matching
/// choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FieldPath {
    /// The WGSL field on a GPU adapter.
    Gpu,
    /// The CPU field.
    Cpu,
}

impl FieldPath {
    /// The lowercase name (that of the explicit [`FieldChoice`]).
    pub fn name(self) -> &'static str {
        FieldChoice::from(self).name()
    }
}

impl From<FieldPath> for FieldChoice {
    fn from(path: FieldPath) -> Self {
        match path {
            FieldPath::Gpu => FieldChoice::Gpu,
            FieldPath::Cpu => FieldChoice::Cpu,
        }
    }
}

impl std::fmt::Display for FieldPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for FieldChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(FieldChoice::Auto),
            "gpu" => Ok(FieldChoice::Gpu),
            "cpu" => Ok(FieldChoice::Cpu),
            other => Err(format!("unknown field '{other}' (auto, gpu or cpu)")),
        }
    }
}

impl std::fmt::Display for FieldChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_falls_back_only_on_auto() {
        use FieldChoice::*;
        assert_eq!(Auto.resolve(Some(true)), Ok(FieldPath::Gpu));
        assert_eq!(Auto.resolve(Some(false)), Ok(FieldPath::Cpu));
        assert_eq!(Auto.resolve(None), Ok(FieldPath::Cpu));
        assert_eq!(Gpu.resolve(Some(false)), Ok(FieldPath::Gpu));
        assert_eq!(Gpu.resolve(None), Err("gpu"));
        assert_eq!(Cpu.resolve(Some(true)), Ok(FieldPath::Cpu));
        for c in [Auto, Gpu, Cpu] {
            assert_eq!(c.name().parse::<FieldChoice>(), Ok(c));
        }
        // A resolved path keeps its choice's name, in words and in JSON.
        for p in [FieldPath::Gpu, FieldPath::Cpu] {
            assert_eq!(p.name(), FieldChoice::from(p).name());
            assert_eq!(
                serde_json::to_string(&p).unwrap(),
                serde_json::to_string(&FieldChoice::from(p)).unwrap()
            );
        }
        assert!("vulkan".parse::<FieldChoice>().is_err());
    }

    #[test]
    fn evaluators_reject_mismatched_masks() {
        let mut f = AnalyticField {
            parts: vec![Box::new(|p: Vec3| p.length() - 1.0)],
            union_k: 200.0,
        };
        let e = f.evaluate(&[Vec3::ZERO, Vec3::X], &[1]).unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::Lengths {
                    points: 2,
                    masks: 1
                }
            ),
            "{e}"
        );
    }
}
