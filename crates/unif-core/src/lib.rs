//! `unif-core`: the geometry of UNIF (United Neural Implicit Functions,
//! ECCV 2022) as pure f32 functions on glam types.
//!
//! - [`skeleton`]: kinematic trees (SMPL's 24 joints), poses, forward kinematics.
//! - [`rotation`]: Rodrigues' formula and its inverse.
//! - [`parts`]: the 20 parts, bone frames, APS neighbour groups, limit points,
//!   section normals.
//! - [`aps`]: Adjacent Part Seaming with Competing Parts blending weights,
//!   value and exact Jacobian.
//! - [`condition`]: the 240-d pose condition.
//! - [`mlp`], [`union`], [`model`]: the grouped part networks, the soft union
//!   and the reference evaluator of a whole model.
//! - [`model_file`]: the exported `.unif` model format.
//! - [`limits`]: the model limits every port holds, defined once;
//!   [`fast_math`]: the CPU kernels' exp/log1p/softplus/sigmoid with their
//!   error bounds, tested once.
//! - [`fixtures`]: seeded models, poses and points shared by every crate's
//!   tests and the conformance suite, `assert_close`, and how a test that
//!   cannot run says so.
//!
//! Units: metres and radians; frames are named (`point_in_world`,
//! `point_in_part`).

pub mod aps;
pub mod condition;
pub mod fast_math;
pub mod fixtures;
pub mod init;
pub mod limits;
pub mod mlp;
pub mod model;
pub mod model_file;
pub mod parts;
pub mod report;
pub mod rotation;
pub mod skeleton;
pub mod union;

pub use aps::{PairParams, WeightGradient};
pub use model::{ModelOptions, PointEval, PosedModel, UnifModel};
pub use parts::{PartFrame, PartTable};
pub use skeleton::{
    Pose, PosedSkeleton, Skeleton, Z_UP_TO_Y_UP, poses_z_up_to_y_up, rotate_pose_in_world,
};
