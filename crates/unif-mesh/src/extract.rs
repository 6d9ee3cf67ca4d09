//! Multiresolution extraction of the zero level (MISE-like) with part
//! pruning, then marching cubes at the finest level.
//!
//! A coarse grid (`coarse_resolution` cells along the box's longest axis) is
//! evaluated with every part. Each level then refines only cells that the
//! surface may cross and evaluates the new corner nodes, until
//! `resolution`. Both decisions use a local Lipschitz bound: in a cell of
//! size h, L is the steepest slope along the cell's 12 edges times
//! `lipschitz_safety` (at least `min_lipschitz`), and every value inside is
//! taken to lie within L·h·√3/2 of its nearest corner's. The slope is
//! measured, not proven (neural parts have no useful global bound), so the
//! bound is as good as the safety factor; the tests compare pruned and
//! unpruned meshes.
//! - refine a cell when its corners change sign or min |F| ≤ L·h·√3/2;
//! - keep part n in a cell only when `min_corners f_n − L_n·h·√3/2 ≤
//!   min_m (max_corners f_m + L_m·h·√3/2) + prune_margin`. A dropped part is
//!   at least `prune_margin` above the minimum everywhere in the cell, so
//!   its soft-union weight is below exp(−k·margin) (k = 200/m, 0.1 m:
//!   2·10⁻⁹).

use web_time::Instant;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::MeshError;
use crate::field::{FieldValues, SKIPPED, UnionField, all_parts};
use crate::marching::{EDGES, GridSource, march};
use crate::mesh::Mesh;

/// An axis-aligned box, world frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aabb {
    /// Lowest corner (metres, world).
    pub min: Vec3,
    /// Highest corner (metres, world).
    pub max: Vec3,
}

/// Margin (metres) around posed joints that holds a clothed body: the head
/// top, hands and feet reach past their joints.
pub const BODY_MARGIN: f32 = 0.25;

impl Aabb {
    /// The box of `points` (at least one) grown by `margin` on every side.
    pub fn around(points: &[Vec3], margin: f32) -> Self {
        let first = points.first().copied().unwrap_or(Vec3::ZERO);
        let (min, max) = points
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        Self {
            min: min - Vec3::splat(margin),
            max: max + Vec3::splat(margin),
        }
    }

    /// The box of posed joints enlarged to hold the body ([`BODY_MARGIN`]).
    pub fn body(joints_in_world: &[Vec3]) -> Self {
        Self::around(joints_in_world, BODY_MARGIN)
    }

    /// The smallest box holding both.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// The box of `points` scaled by `factor` about its centre (a scan's box
    /// ×1.1, as the method meshes).
    pub fn scaled(points: &[Vec3], factor: f32) -> Self {
        let b = Self::around(points, 0.0);
        let c = 0.5 * (b.min + b.max);
        let half = 0.5 * (b.max - b.min) * factor;
        Self {
            min: c - half,
            max: c + half,
        }
    }

    /// Edge lengths (metres).
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
}

/// Extraction settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeshConfig {
    /// Finest cells along the box's longest axis (256 by default).
    pub resolution: u32,
    /// Cells along the longest axis of the first, fully evaluated grid; the
    /// resolution must be this times a power of two.
    pub coarse_resolution: u32,
    /// Skip parts that cannot be the minimum (see the module docs).
    pub prune: bool,
    /// Metres above the cell's minimum bound beyond which a part is dropped.
    pub prune_margin: f32,
    /// Factor on the slopes measured along a cell's edges.
    pub lipschitz_safety: f32,
    /// Lower limit of every part's slope bound (SDFs have slope ≈ 1).
    pub min_lipschitz: f32,
    /// Iso-level of F, metres.
    pub level: f32,
}

impl Default for MeshConfig {
    fn default() -> Self {
        Self {
            resolution: 256,
            coarse_resolution: 32,
            prune: true,
            prune_margin: 0.1,
            lipschitz_safety: 2.0,
            min_lipschitz: 1.0,
            level: 0.0,
        }
    }
}

/// Largest accepted `resolution` (cells along the longest axis): 1024³ is
/// already 16× the paper's 256³ in memory and time.
pub const MAX_RESOLUTION: u32 = 1024;

impl MeshConfig {
    /// The defaults at a finest resolution (cells along the box's longest axis).
    pub fn with_resolution(resolution: u32) -> Self {
        Self {
            resolution,
            ..Self::default()
        }
    }

    /// Number of refinements from the coarse grid to the finest.
    pub fn refinements(&self) -> Result<u32, MeshError> {
        let (r, c) = (self.resolution, self.coarse_resolution);
        if r > MAX_RESOLUTION {
            return Err(MeshError::Config(format!(
                "resolution {r} is above the limit of {MAX_RESOLUTION} cells"
            )));
        }
        if c < 2 {
            return Err(MeshError::Config(format!(
                "the coarse grid has {c} cells, fewer than 2 (resolution {r})"
            )));
        }
        if r < c || r % c != 0 || !(r / c).is_power_of_two() {
            return Err(MeshError::Config(format!(
                "resolution {r} must be the coarse grid's {c} cells (≥ 2) times a power of \
                 two ({c}, {}, {}, ...; refined by halving)",
                c.saturating_mul(2),
                c.saturating_mul(4)
            )));
        }
        for (name, v) in [
            ("prune_margin", self.prune_margin),
            ("lipschitz_safety", self.lipschitz_safety),
            ("min_lipschitz", self.min_lipschitz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MeshError::Config(format!("{name} must be > 0, got {v}")));
            }
        }
        if !self.level.is_finite() {
            return Err(MeshError::Config("level is not finite".into()));
        }
        Ok((r / c).trailing_zeros())
    }
}

/// What one level of the extraction did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelStats {
    /// Cells along the longest axis at this level.
    pub resolution: u32,
    /// Cells the surface may cross at this level.
    pub active_cells: usize,
    /// Grid nodes evaluated at this level.
    pub nodes_evaluated: usize,
    /// (point, part) evaluations at this level.
    pub part_evaluations: u64,
    /// Wall time from asking for this level's nodes to their values
    /// (seconds): the field's share of the level.
    pub seconds_evaluating: f64,
}

/// Counters and timings of one extraction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExtractStats {
    /// Finest grid cells per axis.
    pub grid: [u32; 3],
    /// Finest cell size, metres.
    pub cell_size: f32,
    /// Per refinement level, coarse first.
    pub levels: Vec<LevelStats>,
    /// Points evaluated over all levels.
    pub points_evaluated: u64,
    /// (point, part) evaluations over all levels, after pruning.
    pub part_evaluations: u64,
    /// Part evaluations without pruning (points × parts).
    pub part_evaluations_unpruned: u64,
    /// Wall time in the field, seconds.
    pub seconds_evaluating: f64,
    /// Wall time in marching cubes, seconds.
    pub seconds_marching: f64,
    /// Wall time of the whole extraction, seconds.
    pub seconds_total: f64,
}

/// Evaluated nodes: sorted (id, slot) and per-slot values.
struct NodeStore {
    index: Vec<(u64, u32)>,
    sdf: Vec<f32>,
    label: Vec<u32>,
    parts: Vec<f32>,
    part_count: usize,
}

impl NodeStore {
    fn slot(&self, id: u64) -> Option<usize> {
        self.index
            .binary_search_by_key(&id, |e| e.0)
            .ok()
            .map(|i| self.index[i].1 as usize)
    }

    /// Adds nodes (sorted ids, absent from the store) with their values.
    fn insert_sorted(&mut self, ids: &[u64], values: FieldValues) {
        let first = self.sdf.len() as u32;
        self.sdf.extend(values.sdf);
        self.label.extend(values.label);
        self.parts.extend(values.parts);
        let mut merged = Vec::with_capacity(self.index.len() + ids.len());
        let (mut a, mut b) = (0, 0);
        while a < self.index.len() || b < ids.len() {
            if b == ids.len() || (a < self.index.len() && self.index[a].0 < ids[b]) {
                merged.push(self.index[a]);
                a += 1;
            } else {
                merged.push((ids[b], first + b as u32));
                b += 1;
            }
        }
        self.index = merged;
    }

    fn part(&self, slot: usize, n: usize) -> f32 {
        self.parts[slot * self.part_count + n]
    }
}

/// The finest grid: node (i, j, k) at `origin + h·(i, j, k)`.
struct Grid {
    origin: Vec3,
    h: f32,
    cells: [u32; 3],
}

impl Grid {
    fn id(&self, n: [u32; 3]) -> u64 {
        let sx = self.cells[0] as u64 + 1;
        let sy = self.cells[1] as u64 + 1;
        n[0] as u64 + sx * (n[1] as u64 + sy * n[2] as u64)
    }
    fn position(&self, n: [u32; 3]) -> Vec3 {
        self.origin + self.h * Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32)
    }
}

fn corner(cell: [u32; 3], c: u32, stride: u32) -> [u32; 3] {
    [
        (cell[0] + (c & 1)) * stride,
        (cell[1] + ((c >> 1) & 1)) * stride,
        (cell[2] + ((c >> 2) & 1)) * stride,
    ]
}

/// Extracts the `cfg.level` surface of `field` inside `bounds`: an
/// [`Extraction`] whose levels `field` evaluates one after the other.
pub fn extract_mesh(
    field: &mut dyn UnionField,
    bounds: Aabb,
    cfg: &MeshConfig,
) -> Result<(Mesh, ExtractStats), MeshError> {
    let mut extraction = Extraction::new(field.part_count(), bounds, cfg)?;
    while let Some((points, masks)) = extraction.request() {
        let values = field.evaluate(points, masks)?;
        extraction.supply(values)?;
    }
    extraction.finish()
}

/// Refuses values with a non-finite F or masked f_n, naming the first
/// point and its non-finite parts.
fn check_finite(
    points: &[Vec3],
    masks: &[u32],
    values: &FieldValues,
    parts: usize,
) -> Result<(), MeshError> {
    let row = |i: usize| &values.parts[i * parts..(i + 1) * parts];
    let bad = (0..points.len()).find(|&i| {
        !values.sdf[i].is_finite()
            || row(i)
                .iter()
                .enumerate()
                .any(|(n, f)| masks[i] & (1 << n) != 0 && !f.is_finite())
    });
    let Some(i) = bad else {
        return Ok(());
    };
    let mut what: Vec<String> = row(i)
        .iter()
        .enumerate()
        .filter(|&(n, f)| masks[i] & (1 << n) != 0 && !f.is_finite())
        .map(|(n, f)| format!("part {n} is {f}"))
        .collect();
    if what.is_empty() {
        what.push(format!("F is {} with finite parts", values.sdf[i]));
    }
    Err(MeshError::NotFinite {
        at: points[i].to_array(),
        what: what.join(", "),
    })
}

/// The nodes one level asks for: sorted grid ids, world positions
/// (metres) and part masks.
#[derive(Default)]
struct NodeRequest {
    ids: Vec<u64>,
    points: Vec<Vec3>,
    masks: Vec<u32>,
}

/// A resumable extraction. Each level asks for the field at its new nodes
/// ([`Extraction::request`]) and continues when given the values
/// ([`Extraction::supply`]), so the caller chooses how to evaluate them:
/// at once ([`extract_mesh`]), in slices spread over a UI's frames, or by
/// an asynchronous GPU readback (the web demo). Results are the same.
pub struct Extraction {
    cfg: MeshConfig,
    grid: Grid,
    store: NodeStore,
    coarse: [u32; 3],
    ratio: u32,
    refinements: u32,
    level: u32,
    /// Active cells of the current level with their part masks.
    cells: Vec<([u32; 3], u32)>,
    request: NodeRequest,
    done: bool,
    stats: ExtractStats,
    started: Instant,
    asked: Instant,
}

impl Extraction {
    /// Starts an extraction of a field with `parts` parts inside `bounds`
    /// (world, metres); the first request is the whole coarse grid.
    pub fn new(parts: usize, bounds: Aabb, cfg: &MeshConfig) -> Result<Self, MeshError> {
        let started = Instant::now();
        let refinements = cfg.refinements()?;
        let size = bounds.size();
        if !(size.is_finite() && size.min_element() > 0.0) {
            return Err(MeshError::Config(format!(
                "bounding box {:?}..{:?} is empty or not finite",
                bounds.min, bounds.max
            )));
        }
        if parts == 0 || parts > 32 {
            return Err(MeshError::Config(format!(
                "{parts} parts (1 to 32 supported)"
            )));
        }
        let ratio = 1u32 << refinements;
        let h = size.max_element() / cfg.resolution as f32;
        let coarse: [u32; 3] =
            std::array::from_fn(|a| ((size[a] / h).ceil() as u32).div_ceil(ratio).max(1));
        let grid = Grid {
            origin: bounds.min,
            h,
            cells: coarse.map(|c| c * ratio),
        };
        let full = all_parts(parts);
        // Level 0: every cell, every part.
        let mut cells: Vec<([u32; 3], u32)> = Vec::new();
        for k in 0..coarse[2] {
            for j in 0..coarse[1] {
                for i in 0..coarse[0] {
                    cells.push(([i, j, k], full));
                }
            }
        }
        let mut extraction = Self {
            cfg: cfg.clone(),
            stats: ExtractStats {
                grid: grid.cells,
                cell_size: h,
                levels: Vec::new(),
                points_evaluated: 0,
                part_evaluations: 0,
                part_evaluations_unpruned: 0,
                seconds_evaluating: 0.0,
                seconds_marching: 0.0,
                seconds_total: 0.0,
            },
            grid,
            store: NodeStore {
                index: Vec::new(),
                sdf: Vec::new(),
                label: Vec::new(),
                parts: Vec::new(),
                part_count: parts,
            },
            coarse,
            ratio,
            refinements,
            level: 0,
            cells,
            request: NodeRequest::default(),
            done: false,
            started,
            asked: started,
        };
        extraction.plan();
        Ok(extraction)
    }

    /// The points (world, metres) and part masks (bit n: part n) whose
    /// values the current level needs, or None once every level is done.
    pub fn request(&self) -> Option<(&[Vec3], &[u32])> {
        (!self.done).then_some((&self.request.points, &self.request.masks))
    }

    /// (levels finished, levels in all): progress for a caller's display.
    pub fn progress(&self) -> (u32, u32) {
        (
            if self.done {
                self.refinements + 1
            } else {
                self.level
            },
            self.refinements + 1,
        )
    }

    /// Takes the values at the points of [`Extraction::request`] (in its
    /// order) and moves on to the next level.
    pub fn supply(&mut self, values: FieldValues) -> Result<(), MeshError> {
        let n = self.request.points.len();
        let parts = self.store.part_count;
        if self.done {
            return Err(MeshError::Model("the extraction asked for nothing".into()));
        }
        if values.sdf.len() != n || values.label.len() != n || values.parts.len() != n * parts {
            return Err(MeshError::Model(format!(
                "{n} points asked for but {} values, {} labels and {} part values given",
                values.sdf.len(),
                values.label.len(),
                values.parts.len()
            )));
        }
        check_finite(&self.request.points, &self.request.masks, &values, parts)?;
        let seconds = self.asked.elapsed().as_secs_f64();
        self.stats.seconds_evaluating += seconds;
        self.advance(values, seconds);
        self.plan();
        Ok(())
    }

    /// The mesh at the finest level (marching cubes) and the counters.
    pub fn finish(mut self) -> Result<(Mesh, ExtractStats), MeshError> {
        if !self.done {
            return Err(MeshError::Model(format!(
                "the extraction is at level {} of {}",
                self.level,
                self.refinements + 1
            )));
        }
        let tm = Instant::now();
        let (grid, store) = (&self.grid, &self.store);
        let lookup = |n: [u32; 3]| {
            let id = grid.id(n);
            let s = store.slot(id).expect("finest corners were evaluated");
            (store.sdf[s], store.label[s], id)
        };
        let source = GridSource {
            origin: grid.origin,
            h: grid.h,
            node: &lookup,
        };
        let finest: Vec<[u32; 3]> = self.cells.iter().map(|c| c.0).collect();
        let mesh = march(&finest, &source, self.cfg.level);
        self.stats.seconds_marching = tm.elapsed().as_secs_f64();
        self.stats.seconds_total = self.started.elapsed().as_secs_f64();
        Ok((mesh, self.stats))
    }

    /// Collects the current level's new corner nodes, each with the union
    /// of its cells' masks; levels with none are passed at once.
    fn plan(&mut self) {
        while !self.done {
            let stride = self.ratio >> self.level;
            let mut wanted: Vec<(u64, u32, [u32; 3])> = Vec::with_capacity(self.cells.len() * 8);
            for &(cell, mask) in &self.cells {
                for c in 0..8 {
                    let n = corner(cell, c, stride);
                    wanted.push((self.grid.id(n), mask, n));
                }
            }
            wanted.sort_unstable_by_key(|w| w.0);
            let mut req = NodeRequest::default();
            for w in wanted {
                if req.ids.last() == Some(&w.0) {
                    *req.masks.last_mut().expect("pushed with the id") |= w.1;
                } else if self.store.slot(w.0).is_none() {
                    req.ids.push(w.0);
                    req.points.push(self.grid.position(w.2));
                    req.masks.push(w.1);
                }
            }
            self.request = req;
            if !self.request.points.is_empty() {
                break;
            }
            self.advance(FieldValues::default(), 0.0);
        }
        self.asked = Instant::now();
    }

    /// Stores the current level's values, then refines the cells the
    /// surface may cross (children inherit the pruned mask).
    fn advance(&mut self, values: FieldValues, seconds_evaluating: f64) {
        let parts = self.store.part_count;
        let req = std::mem::take(&mut self.request);
        let evaluations: u64 = req.masks.iter().map(|m| m.count_ones() as u64).sum();
        self.stats.points_evaluated += req.points.len() as u64;
        self.stats.part_evaluations += evaluations;
        self.stats.part_evaluations_unpruned += (req.points.len() * parts) as u64;
        self.stats.levels.push(LevelStats {
            resolution: self.coarse.iter().max().copied().unwrap_or(1) << self.level,
            active_cells: self.cells.len(),
            nodes_evaluated: req.points.len(),
            part_evaluations: evaluations,
            seconds_evaluating,
        });
        self.store.insert_sorted(&req.ids, values);
        if self.level == self.refinements {
            self.done = true;
            return;
        }
        let cfg = &self.cfg;
        let stride = self.ratio >> self.level;
        let cell_h = self.grid.h * stride as f32;
        let reach = cell_h * 3f32.sqrt() * 0.5;
        let slope = |values: &[f32; 8]| {
            let steepest = EDGES
                .iter()
                .map(|&(a, b)| (values[a as usize] - values[b as usize]).abs())
                .fold(0.0f32, f32::max)
                / cell_h;
            (steepest * cfg.lipschitz_safety).max(cfg.min_lipschitz)
        };
        let (grid, store) = (&self.grid, &self.store);
        let mut next = Vec::new();
        for &(cell, mask) in &self.cells {
            let slots: [usize; 8] = std::array::from_fn(|c| {
                store
                    .slot(grid.id(corner(cell, c as u32, stride)))
                    .expect("corners were evaluated")
            });
            let (mut any_in, mut any_out, mut closest) = (false, false, f32::INFINITY);
            let union_slope = slope(&slots.map(|s| store.sdf[s]));
            for &s in &slots {
                let f = store.sdf[s] - cfg.level;
                any_in |= f < 0.0;
                any_out |= f >= 0.0;
                closest = closest.min(f.abs());
            }
            if !(any_in && any_out) && closest > union_slope * reach {
                continue;
            }
            let child_mask = if cfg.prune {
                prune_mask(store, &slots, mask, &slope, reach, cfg.prune_margin)
            } else {
                mask
            };
            for c in 0..8 {
                let child = [
                    2 * cell[0] + (c & 1),
                    2 * cell[1] + ((c >> 1) & 1),
                    2 * cell[2] + ((c >> 2) & 1),
                ];
                next.push((child, child_mask));
            }
        }
        self.cells = next;
        self.level += 1;
    }
}

/// Parts of `mask` that may be within `margin` of the minimum somewhere in
/// the cell whose corners are `slots`.
fn prune_mask(
    store: &NodeStore,
    slots: &[usize; 8],
    mask: u32,
    slope: &dyn Fn(&[f32; 8]) -> f32,
    reach: f32,
    margin: f32,
) -> u32 {
    let parts = store.part_count;
    let mut lo = [f32::NEG_INFINITY; 32];
    let mut best_hi = f32::INFINITY;
    for n in 0..parts {
        if mask & (1 << n) == 0 {
            continue;
        }
        let values = slots.map(|s| store.part(s, n));
        if values.iter().all(|&f| f < SKIPPED * 0.5) {
            let mn = values.iter().copied().fold(f32::INFINITY, f32::min);
            let mx = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let l = slope(&values);
            lo[n] = mn - l * reach;
            best_hi = best_hi.min(mx + l * reach);
        }
    }
    let mut out = 0;
    for n in 0..parts {
        if mask & (1 << n) != 0 && lo[n] <= best_hi + margin {
            out |= 1 << n;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::AnalyticField;
    use std::f64::consts::PI;
    use unif_core::fixtures::assert_points_close;

    fn spheres(centres: Vec<(Vec3, f32)>) -> AnalyticField {
        AnalyticField {
            parts: centres
                .into_iter()
                .map(|(c, r)| {
                    Box::new(move |x: Vec3| (x - c).length() - r)
                        as Box<dyn Fn(Vec3) -> f32 + Send + Sync>
                })
                .collect(),
            union_k: 200.0,
        }
    }

    fn cfg(resolution: u32, coarse: u32, prune: bool) -> MeshConfig {
        MeshConfig {
            resolution,
            coarse_resolution: coarse,
            prune,
            ..Default::default()
        }
    }

    /// A sphere of radius 0.3 m at 64³ over a 0.8 m box (h = 12.5 mm):
    /// area and volume within 1 % of 4πr² and 4/3πr³ (linear interpolation
    /// on chords of a sphere errs by O(h²/r) ≈ 0.5 %), closed, oriented.
    #[test]
    fn sphere_area_and_volume() {
        let r = 0.3f32;
        let c = Vec3::new(0.1, -0.2, 0.05);
        let mut field = spheres(vec![(c, r)]);
        let b = Aabb::around(&[c], 0.4);
        let (mesh, stats) = extract_mesh(&mut field, b, &cfg(64, 16, true)).unwrap();
        let area = 4.0 * PI * (r as f64).powi(2);
        let volume = 4.0 / 3.0 * PI * (r as f64).powi(3);
        let (ea, ev) = (mesh.area() / area - 1.0, mesh.volume() / volume - 1.0);
        assert!(
            ea.abs() < 0.01 && ev.abs() < 0.01,
            "area {ea:+.4}, volume {ev:+.4}"
        );
        assert_eq!(mesh.boundary_edge_count(), 0);
        for p in &mesh.positions {
            assert!(((*p - c).length() - r).abs() < 0.1 * stats.cell_size);
        }
        // Refinement skips most of the box.
        let full = 65u64.pow(3);
        assert!(stats.points_evaluated < full / 3, "{stats:?}");
    }

    /// Several parts: pruned and unpruned extraction agree exactly, the
    /// union is closed, labels are the nearest sphere's.
    #[test]
    fn pruning_is_invisible_on_spheres() {
        let centres: Vec<(Vec3, f32)> = (0..12)
            .map(|i| {
                let t = i as f32 * 0.5;
                (
                    Vec3::new(t.cos() * 0.4, i as f32 * 0.08 - 0.4, t.sin() * 0.3),
                    0.07 + 0.01 * (i % 3) as f32,
                )
            })
            .collect();
        let mut field = spheres(centres.clone());
        let pts: Vec<Vec3> = centres.iter().map(|c| c.0).collect();
        let b = Aabb::around(&pts, 0.15);
        let (a, sa) = extract_mesh(&mut field, b, &cfg(64, 16, true)).unwrap();
        let (f, sf) = extract_mesh(&mut field, b, &cfg(64, 16, false)).unwrap();
        assert!(
            sa.part_evaluations * 2 < sf.part_evaluations,
            "{} vs {}",
            sa.part_evaluations,
            sf.part_evaluations
        );
        assert_eq!(a.triangles, f.triangles);
        assert_eq!(a.labels, f.labels);
        assert_points_close("pruned vs full vertices", &a.positions, &f.positions, 1e-6);
        assert_eq!(a.boundary_edge_count(), 0);
        for (p, &l) in a.positions.iter().zip(a.labels.as_ref().unwrap()) {
            let nearest = (0..centres.len())
                .min_by(|&i, &j| {
                    let di = (*p - centres[i].0).length() - centres[i].1;
                    let dj = (*p - centres[j].0).length() - centres[j].1;
                    di.total_cmp(&dj)
                })
                .unwrap();
            let d = |i: usize| (*p - centres[i].0).length() - centres[i].1;
            assert!(l as usize == nearest || (d(l as usize) - d(nearest)).abs() < 0.02);
        }
    }

    /// A field that is NaN or infinite somewhere is an error naming the
    /// point and the part, not an empty mesh (NaN wins no comparison, so
    /// one NaN part made F NaN everywhere and the surface vanished) or a
    /// mesh with NaN vertices.
    #[test]
    fn a_non_finite_field_is_an_error_naming_the_part() {
        for (bad, says) in [
            (f32::NAN, "part 1 is NaN"),
            (f32::INFINITY, "part 1 is inf"),
        ] {
            let mut field = spheres(vec![(Vec3::ZERO, 0.1), (Vec3::X * 0.05, 0.1)]);
            field.parts[1] =
                Box::new(move |x: Vec3| if x.x > 0.05 { bad } else { x.length() - 0.1 });
            let b = Aabb::around(&[Vec3::ZERO], 0.2);
            let e = extract_mesh(&mut field, b, &cfg(32, 16, true)).unwrap_err();
            assert!(matches!(e, MeshError::NotFinite { .. }), "{e}");
            let text = e.to_string();
            assert!(text.contains(says) && text.contains("m (world)"), "{text}");
        }
    }

    #[test]
    fn bad_configs_are_errors() {
        let mut field = spheres(vec![(Vec3::ZERO, 0.1)]);
        let b = Aabb::around(&[Vec3::ZERO], 0.2);
        for c in [cfg(48, 32, true), cfg(64, 1, true), cfg(16, 32, true)] {
            let e = extract_mesh(&mut field, b, &c).unwrap_err();
            assert!(e.to_string().contains("resolution"), "{e}");
        }
        let flat = Aabb {
            min: Vec3::ZERO,
            max: Vec3::new(1.0, 0.0, 1.0),
        };
        assert!(extract_mesh(&mut field, flat, &cfg(32, 16, true)).is_err());
        let bad: Result<MeshConfig, _> = serde_json::from_str(r#"{"resolutoin": 64}"#);
        assert!(bad.is_err());
    }
}
