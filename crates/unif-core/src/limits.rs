//! The limits of a UNIF model that every port holds, defined once. The WGSL
//! field gets them from Rust (`unif_gpu::layout::wgsl_prelude`), training
//! sizes its padded tensors by the skeleton within them, and
//! [`crate::PartTable::new`] refuses a skeleton outside them with an error.

/// Parts per model: a point's part mask is a 32-bit word (CPU field, WGSL).
pub const MAX_PARTS: usize = 32;

/// APS groups (adjacent joints) per part: the WGSL field's fixed array per
/// part; training pads every part to the skeleton's largest count, at most
/// this (SMPL's spine3 part has 4).
pub const MAX_APS_GROUPS: usize = 8;

/// Largest soft-union sharpness k, per metre.
pub const MAX_UNION_K: f32 = 1.0e6;
