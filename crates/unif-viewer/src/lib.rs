//! `unif-viewer`: an egui app to look at and pose a UNIF avatar.
//!
//! - [`app`]: the [`eframe::App`] ([`ViewerApp`]) with its panel and view.
//! - [`model_source`]: the model shown (a file, the demo avatar, or an
//!   initialised model when no demo exists).
//! - [`posing`]: the edited pose and its Euler-angle sliders (degrees).
//! - [`motion`]: motions (manifest, pose file, npz, BVH), the playback clock.
//! - [`mesher`]: meshing on a background thread with coalesced requests.
//! - [`preview`]: the last mesh carried rigidly with its parts meanwhile.
//! - [`view3d`]: orbit/pan/zoom-to-cursor camera, frame-all, follow-root,
//!   CPU-shaded egui mesh, skeleton, picking.
//! - [`export`]: PLY/GLB meshes and PNG screenshots.
//!
//! Units: metres and radians inside, world frame (y up); the sliders show
//! degrees.

pub mod app;
pub mod error;
pub mod export;
pub mod mesher;
pub mod model_source;
pub mod motion;
pub mod posing;
pub mod preview;
pub mod view3d;

pub use app::{Automation, Outcome, ViewerApp, ViewerOptions};
pub use error::ViewerError;
