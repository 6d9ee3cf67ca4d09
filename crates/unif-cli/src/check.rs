//! `unif check`: a model meshed in the rest pose and in frames of the
//! synthetic generator's walk, squat and arms-overhead motions
//! ([`check_frames`]), each mesh measured with `unif_mesh::topology`:
//! connected shells, closed internal cavities and how far each part
//! reaches from its posed bone. What a demo avatar must pass: one shell,
//! no cavities, no part far outside where its bone can put it.
//!
//! Units in the report: cm, cm², cm³ (the mesh is in metres).

use std::time::Instant;

use serde::Serialize;
use unif_core::parts::part_segments;
use unif_core::{Pose, UnifModel};
use unif_data::synthetic::motion::{Motion, pose_at};
use unif_mesh::topology::{WELD_TOLERANCE_M, cavities, part_reach, shells};
use unif_mesh::{Mesh, MeshError, Mesher};

/// Why a check could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The check's motions are poses of SMPL's 24 joints (names and tree).
    #[error(
        "the check's motions pose SMPL's 24 joints, and the model's skeleton differs: {0} (retarget it or check with `unif mesh`)"
    )]
    Skeleton(String),
    /// A frame meshed to nothing: the surface does not cross the body box
    /// (the shell, cavity and reach checks would pass vacuously).
    #[error("{frame}: empty mesh (the model's surface does not cross the body box)")]
    Empty {
        /// The frame.
        frame: String,
    },
    /// Meshing a frame failed.
    #[error("meshing {frame}")]
    Mesh {
        /// The frame.
        frame: String,
        /// The mesher's error.
        #[source]
        source: MeshError,
    },
    /// A pose that forward kinematics refuses.
    #[error("posing the skeleton for {frame}")]
    Pose {
        /// The frame.
        frame: String,
        /// The skeleton's error.
        #[source]
        source: unif_core::skeleton::SkeletonError,
    },
    /// A mesh the topology checks refuse (malformed, or without labels).
    #[error("checking the mesh of {frame}")]
    Invalid {
        /// The frame.
        frame: String,
        /// What is wrong with it.
        #[source]
        source: unif_mesh::mesh::InvalidMesh,
    },
}

/// One frame the check meshes: the rest pose or a phase of a motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckFrame {
    /// The motion (`None`: the rest pose).
    pub motion: Option<Motion>,
    /// Phase in the motion's cycle, 0..1.
    pub phase: f32,
}

impl CheckFrame {
    /// `rest`, or `<motion> t=<phase>` (e.g. `walk t=0.25`).
    pub fn name(&self) -> String {
        match self.motion {
            None => "rest".into(),
            Some(m) => format!("{} t={:.2}", m.name(), self.phase),
        }
    }

    /// A file name stem: `rest`, `walk_025`, `arms_overhead_extreme_050`.
    pub fn file_stem(&self) -> String {
        match self.motion {
            None => "rest".into(),
            Some(m) => format!("{}_{:03.0}", m.name(), 100.0 * self.phase),
        }
    }

    /// The pose (the generator's nominal amplitude), SMPL's 24 joints.
    pub fn pose(&self) -> Pose {
        match self.motion {
            None => Pose::rest(24),
            Some(m) => pose_at(m, self.phase, 1.0),
        }
    }
}

/// The frames `unif check` meshes: the rest pose; the walk at phases 0,
/// ¼, ½ and ¾ (each leg forward and passing); the squat at its deepest
/// (½); arms overhead (`arms_overhead_extreme`) at ¼ (torso bent to the
/// side) and ½ (arms highest, torso upright).
pub fn check_frames() -> Vec<CheckFrame> {
    let f = |motion, phase| CheckFrame {
        motion: Some(motion),
        phase,
    };
    vec![
        CheckFrame {
            motion: None,
            phase: 0.0,
        },
        f(Motion::Walk, 0.0),
        f(Motion::Walk, 0.25),
        f(Motion::Walk, 0.5),
        f(Motion::Walk, 0.75),
        f(Motion::Squat, 0.5),
        f(Motion::ArmsOverheadExtreme, 0.25),
        f(Motion::ArmsOverheadExtreme, 0.5),
    ]
}

/// Triangles of one part in a shell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PartShare {
    /// Part index (the mesh label).
    pub part: u32,
    /// The part's name (its joint's).
    pub name: String,
    /// Triangles of the shell labelled with the part.
    pub triangles: usize,
}

/// One shell of a frame's mesh, in report units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShellReport {
    /// Triangles.
    pub triangles: usize,
    /// Surface area, cm².
    pub area_cm2: f64,
    /// Signed enclosed volume, cm³ (negative: an inward-facing wall).
    pub volume_cm3: f64,
    /// Every edge used by two triangles.
    pub closed: bool,
    /// Size of its bounds along x, y, z, cm.
    pub size_cm: [f32; 3],
    /// Centre of its bounds, world frame, metres.
    pub centre_m: [f32; 3],
    /// Its parts, most triangles first.
    pub parts: Vec<PartShare>,
}

/// One closed internal cavity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CavityReport {
    /// Volume, cm³.
    pub volume_cm3: f64,
    /// Centre of its bounds, world frame, metres.
    pub centre_m: [f32; 3],
    /// The parts of its wall, most triangles first.
    pub parts: Vec<PartShare>,
}

/// How far one part reaches from its posed bone, in report units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachReport {
    /// Part index.
    pub part: u32,
    /// The part's name.
    pub name: String,
    /// Largest distance of the part's vertices from its bone, cm.
    pub reach_cm: f32,
    /// `reach_cm` minus the part's reach in the rest pose, cm (`None` for
    /// the rest pose itself or a part the rest mesh lacks).
    pub growth_over_rest_cm: Option<f32>,
    /// Largest excess of the distance to the own bone over the distance to
    /// the nearest bone of any part, cm: how far the part's surface
    /// intrudes where another bone is closer.
    pub excess_cm: f32,
    /// The farthest vertex, world frame, metres.
    pub farthest_m: [f32; 3],
}

/// The checks of one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameCheck {
    /// `rest` or `<motion> t=<phase>`.
    pub frame: String,
    /// The motion's name (`None`: the rest pose).
    pub motion: Option<String>,
    /// Phase in the motion's cycle.
    pub phase: f32,
    /// Mesh vertices (before welding).
    pub vertices: usize,
    /// Mesh triangles.
    pub triangles: usize,
    /// Connected shells after welding (cavity walls included).
    pub shells: usize,
    /// Shells that are not the wall of a cavity: 1 for an avatar in one
    /// piece.
    pub outer_shells: usize,
    /// The outer shells other than the largest (detached pieces), largest
    /// first (at most 8).
    pub detached: Vec<ShellReport>,
    /// Summed area of all detached pieces, cm².
    pub detached_area_cm2: f64,
    /// Closed internal cavities.
    pub cavities: usize,
    /// Their summed volume, cm³.
    pub cavity_volume_cm3: f64,
    /// The cavities, largest first (at most 8).
    pub cavity_list: Vec<CavityReport>,
    /// Vertices whose label has no bone segment (not measured by reach).
    pub unboned_vertices: usize,
    /// Every labelled part's reach, by part.
    pub part_reach: Vec<ReachReport>,
    /// The part with the largest reach.
    pub worst_reach: Option<ReachReport>,
    /// The part whose reach grew most over the rest pose.
    pub worst_growth: Option<ReachReport>,
    /// The part with the largest excess.
    pub worst_excess: Option<ReachReport>,
    /// Meshing and checking time, seconds.
    pub seconds: f64,
}

impl FrameCheck {
    /// One line for a terminal: shells, cavities, worst reach.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "{}: {} shell{} ({} outer, {} cavity wall{})",
            self.frame,
            self.shells,
            plural(self.shells),
            self.outer_shells,
            self.cavities,
            plural(self.cavities)
        );
        if let Some(d) = self.detached.first() {
            let parts = d
                .parts
                .iter()
                .take(3)
                .map(|p| {
                    format!(
                        "{} {:.0} %",
                        p.name,
                        100.0 * p.triangles as f64 / d.triangles.max(1) as f64
                    )
                })
                .collect::<Vec<_>>()
                .join(", ");
            s += &format!(
                "; largest detached piece: {parts}; {:.1} cm², {:.1} cm³, {:.1}×{:.1}×{:.1} cm at ({:.2}, {:.2}, {:.2}) m; all detached {:.1} cm²",
                d.area_cm2,
                d.volume_cm3,
                d.size_cm[0],
                d.size_cm[1],
                d.size_cm[2],
                d.centre_m[0],
                d.centre_m[1],
                d.centre_m[2],
                self.detached_area_cm2
            );
        }
        s += &format!(
            "; {} cavit{} {:.1} cm³",
            self.cavities,
            if self.cavities == 1 { "y" } else { "ies" },
            self.cavity_volume_cm3
        );
        if let Some(c) = self.cavity_list.first() {
            let parts = c
                .parts
                .iter()
                .take(2)
                .map(|p| p.name.as_str())
                .collect::<Vec<_>>()
                .join(", ");
            s += &format!(" (largest {:.1} cm³ in {parts})", c.volume_cm3);
        }
        if let Some(r) = &self.worst_reach {
            s += &format!("; worst reach {} {:.1} cm", r.name, r.reach_cm);
        }
        if let Some(r) = &self.worst_growth
            && let Some(g) = r.growth_over_rest_cm
        {
            s += &format!(", most grown {} {:+.1} cm over rest", r.name, g);
        }
        if let Some(r) = &self.worst_excess {
            s += &format!(", worst excess {} {:.1} cm", r.name, r.excess_cm);
        }
        s
    }
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// The whole check of a model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    /// Finest grid cells along the body box's longest axis.
    pub resolution: u32,
    /// What evaluated the field.
    pub field: String,
    /// Vertices closer than this were welded before finding shells, metres.
    pub weld_tolerance_m: f32,
    /// One entry per frame of [`check_frames`], in order.
    pub frames: Vec<FrameCheck>,
    /// Every frame is one shell (no detached piece, no cavity wall).
    pub one_shell_everywhere: bool,
    /// No frame has a closed internal cavity.
    pub no_cavities_anywhere: bool,
    /// The most shells of any frame (cavity walls included).
    pub max_shells: usize,
    /// The most outer shells (pieces) of any frame.
    pub max_outer_shells: usize,
    /// The largest summed cavity volume of any frame, cm³.
    pub max_cavity_volume_cm3: f64,
    /// The largest part reach of any frame, cm.
    pub max_reach_cm: f32,
    /// The largest excess of any frame, cm.
    pub max_excess_cm: f32,
}

/// The name of part `part`: its joint's name (or `part_<n>`).
pub fn part_name(model: &UnifModel, part: u32) -> String {
    model
        .parts
        .part_joint
        .get(part as usize)
        .and_then(|&j| model.skeleton.names().get(j))
        .cloned()
        .unwrap_or_else(|| format!("part_{part}"))
}

fn shares(model: &UnifModel, labels: &[(u32, usize)]) -> Vec<PartShare> {
    labels
        .iter()
        .map(|&(part, triangles)| PartShare {
            part,
            name: part_name(model, part),
            triangles,
        })
        .collect()
}

/// The topology checks of one mesh of `model` in `pose` (metres, world
/// frame, part labels from the mesher); `rest` holds the rest pose's
/// reach per part (cm) for the growth column.
pub fn check_mesh(
    model: &UnifModel,
    mesh: &Mesh,
    pose: &Pose,
    frame: &str,
    rest: Option<&[ReachReport]>,
) -> Result<FrameCheck, CheckError> {
    let invalid = |source| CheckError::Invalid {
        frame: frame.into(),
        source,
    };
    let s = shells(mesh, WELD_TOLERANCE_M).map_err(invalid)?;
    let cav = cavities(mesh, &s);
    let segments =
        part_segments(&model.skeleton, &model.parts, pose).map_err(|source| CheckError::Pose {
            frame: frame.into(),
            source,
        })?;
    let reach = part_reach(mesh, &segments).map_err(invalid)?;
    let shell_report = |sh: &unif_mesh::topology::Shell| ShellReport {
        triangles: sh.triangle_count,
        area_cm2: sh.area_m2 * 1e4,
        volume_cm3: sh.signed_volume_m3 * 1e6,
        closed: sh.closed,
        size_cm: (100.0 * (sh.bounds.1 - sh.bounds.0)).to_array(),
        centre_m: (0.5 * (sh.bounds.0 + sh.bounds.1)).to_array(),
        parts: shares(model, &sh.labels),
    };
    let walls: std::collections::HashSet<usize> = cav.iter().map(|c| c.shell).collect();
    let outer: Vec<&unif_mesh::topology::Shell> = s
        .shells
        .iter()
        .enumerate()
        .filter(|(i, _)| !walls.contains(i))
        .map(|(_, sh)| sh)
        .collect();
    let mut cavity_list: Vec<CavityReport> = cav
        .iter()
        .map(|c| CavityReport {
            volume_cm3: c.volume_m3 * 1e6,
            centre_m: c.centre.to_array(),
            parts: shares(model, &s.shells[c.shell].labels),
        })
        .collect();
    cavity_list.sort_by(|a, b| b.volume_cm3.total_cmp(&a.volume_cm3));
    let part_reach: Vec<ReachReport> = reach
        .parts
        .iter()
        .map(|r| {
            let reach_cm = 100.0 * r.reach_m;
            ReachReport {
                part: r.part,
                name: part_name(model, r.part),
                reach_cm,
                growth_over_rest_cm: rest.and_then(|rest| {
                    rest.iter()
                        .find(|x| x.part == r.part)
                        .map(|x| reach_cm - x.reach_cm)
                }),
                excess_cm: 100.0 * r.excess_m,
                farthest_m: r.farthest_m.to_array(),
            }
        })
        .collect();
    let worst = |key: &dyn Fn(&ReachReport) -> f32| {
        part_reach
            .iter()
            .max_by(|a, b| key(a).total_cmp(&key(b)))
            .cloned()
    };
    Ok(FrameCheck {
        frame: frame.into(),
        motion: None,
        phase: 0.0,
        vertices: mesh.vertex_count(),
        triangles: mesh.triangles.len(),
        shells: s.shells.len(),
        outer_shells: outer.len(),
        detached: outer
            .iter()
            .skip(1)
            .take(8)
            .map(|x| shell_report(x))
            .collect(),
        detached_area_cm2: outer
            .iter()
            .skip(1)
            .map(|x| x.area_m2 * 1e4)
            .fold(0.0, |a, x| a + x),
        cavities: cav.len(),
        cavity_volume_cm3: cav
            .iter()
            .map(|c| c.volume_m3 * 1e6)
            .fold(0.0, |a, x| a + x),
        cavity_list: cavity_list.into_iter().take(8).collect(),
        unboned_vertices: reach.unboned_vertices,
        worst_reach: worst(&|r| r.reach_cm),
        worst_growth: rest.and_then(|_| {
            worst(&|r| r.growth_over_rest_cm.unwrap_or(f32::NEG_INFINITY))
                .filter(|r| r.growth_over_rest_cm.is_some())
        }),
        worst_excess: worst(&|r| r.excess_cm),
        part_reach,
        seconds: 0.0,
    })
}

/// Meshes `model` with `mesher` in every frame of [`check_frames`] and
/// checks each mesh; `on_frame` sees each frame, its result and its mesh
/// as it is done (and may fail, which stops the check).
pub fn check_model<E: From<CheckError>>(
    model: &UnifModel,
    mesher: &mut Mesher<'_>,
    mut on_frame: impl FnMut(&CheckFrame, &FrameCheck, &Mesh) -> Result<(), E>,
) -> Result<CheckReport, E> {
    // Poses are local rotations by joint index: another skeleton with 24
    // joints would be posed joint by joint as SMPL's, wrongly.
    if let Some(why) = unif_core::Skeleton::smpl_mean().pose_mismatch(&model.skeleton) {
        return Err(CheckError::Skeleton(why).into());
    }
    let mut frames: Vec<FrameCheck> = Vec::new();
    let mut rest_reach: Option<Vec<ReachReport>> = None;
    for f in check_frames() {
        let name = f.name();
        let t = Instant::now();
        let pose = f.pose();
        let (mesh, _) = mesher.mesh(&pose).map_err(|source| CheckError::Mesh {
            frame: name.clone(),
            source,
        })?;
        if mesh.triangles.is_empty() {
            return Err(CheckError::Empty { frame: name }.into());
        }
        let mut c = check_mesh(model, &mesh, &pose, &name, rest_reach.as_deref())?;
        c.motion = f.motion.map(|m| m.name().to_string());
        c.phase = f.phase;
        c.seconds = t.elapsed().as_secs_f64();
        if f.motion.is_none() {
            rest_reach = Some(c.part_reach.clone());
        }
        on_frame(&f, &c, &mesh)?;
        frames.push(c);
    }
    let max_f32 = |v: &mut dyn Iterator<Item = f32>| v.fold(0.0f32, f32::max);
    Ok(CheckReport {
        resolution: mesher.config.resolution,
        field: mesher.describe(),
        weld_tolerance_m: WELD_TOLERANCE_M,
        one_shell_everywhere: frames.iter().all(|f| f.shells == 1),
        no_cavities_anywhere: frames.iter().all(|f| f.cavities == 0),
        max_shells: frames.iter().map(|f| f.shells).max().unwrap_or(0),
        max_outer_shells: frames.iter().map(|f| f.outer_shells).max().unwrap_or(0),
        max_cavity_volume_cm3: frames
            .iter()
            .map(|f| f.cavity_volume_cm3)
            .fold(0.0, f64::max),
        max_reach_cm: max_f32(
            &mut frames
                .iter()
                .filter_map(|f| f.worst_reach.as_ref())
                .map(|r| r.reach_cm),
        ),
        max_excess_cm: max_f32(
            &mut frames
                .iter()
                .filter_map(|f| f.worst_excess.as_ref())
                .map(|r| r.excess_cm),
        ),
        frames,
    })
}
