//! The synthetic clothed human in its rest (T) pose: a body from smooth
//! unions of tapered capsules and ellipsoids around the SMPL skeleton,
//! clothing as loose offset shells (shirt, trousers/shorts) or a flared
//! skirt, hair and shoes; meshed by surface nets, with per-vertex material,
//! smooth skinning weights and fold parameters. Metres, world frame.

use glam::Vec3;
use serde::{Deserialize, Serialize};
use unif_core::Skeleton;
use unif_core::parts::segment_distance;

use super::mesher::surface_nets;
use super::sdf::{Capsule, Ellipsoid, Shape, smin};
use unif_mesh::Mesh;

/// Upper-body garment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Top {
    /// Long-sleeved shirt.
    LongSleeves,
    /// Short-sleeved shirt.
    ShortSleeves,
}

/// Lower-body garment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Bottom {
    /// Long trousers.
    Trousers,
    /// Shorts.
    Shorts,
    /// A skirt.
    Skirt,
}

/// Clothing of a subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outfit {
    /// The shirt.
    pub top: Top,
    /// Trousers, shorts or skirt.
    pub bottom: Bottom,
    /// Extra looseness of the shirt over the body, metres, in
    /// [0, [`MAX_LOOSENESS_M`]].
    pub shirt_looseness_m: f32,
    /// Extra looseness of trousers/shorts, metres, in [0, [`MAX_LOOSENESS_M`]].
    pub trouser_looseness_m: f32,
}

/// Largest `*_looseness_m`, metres. The cloth stands off the body by up to
/// 1.2 × the looseness; at 0.2 m it reaches the meshing box and the shirt
/// tears open, at 0.1 m it is very baggy but whole.
pub const MAX_LOOSENESS_M: f32 = 0.1;

impl Default for Outfit {
    fn default() -> Self {
        Self {
            top: Top::LongSleeves,
            bottom: Bottom::Trousers,
            shirt_looseness_m: 0.02,
            trouser_looseness_m: 0.015,
        }
    }
}

/// What a vertex is made of (drives colours and clothing behaviour).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Bare skin.
    Skin,
    /// The top garment.
    Shirt,
    /// The bottom garment.
    Lower,
    /// Hair.
    Hair,
    /// Shoes.
    Shoe,
}

impl Material {
    /// Render/scan colour.
    pub fn color(self, outfit: &Outfit) -> [u8; 3] {
        match self {
            Material::Skin => [222, 170, 138],
            Material::Shirt => match outfit.top {
                Top::LongSleeves => [58, 104, 170],
                Top::ShortSleeves => [214, 214, 206],
            },
            Material::Lower => match outfit.bottom {
                Bottom::Trousers => [52, 54, 66],
                Bottom::Shorts => [120, 104, 78],
                Bottom::Skirt => [150, 42, 62],
            },
            Material::Hair => [62, 42, 30],
            Material::Shoe => [34, 32, 32],
        }
    }

    /// Whether the material is clothing (shirt or bottom), which folds and lags.
    pub fn is_cloth(self) -> bool {
        matches!(self, Material::Shirt | Material::Lower)
    }
}

/// A body primitive and the joint whose bone owns it for skinning.
#[derive(Debug, Clone, Copy)]
struct Part {
    shape: Shape,
    bone: usize,
}

/// The body and clothing as signed distance fields (rest pose).
#[derive(Debug, Clone)]
pub struct BodyModel {
    parts: Vec<Part>,
    outfit: Outfit,
    rest: Vec<Vec3>,
}

fn cap(a: Vec3, b: Vec3, ra: f32, rb: f32) -> Shape {
    Shape::Capsule(Capsule { a, b, ra, rb })
}

fn ell(centre: Vec3, radii: Vec3) -> Shape {
    Shape::Ellipsoid(Ellipsoid { centre, radii })
}

const BLEND_M: f32 = 0.035;

impl BodyModel {
    /// Builds the body around an SMPL skeleton's rest joints.
    pub fn new(skeleton: &Skeleton, outfit: Outfit) -> Self {
        let j = skeleton.rest_joints().to_vec();
        let v = Vec3::new;
        let mut parts = Vec::new();
        let mut add = |bone: usize, shape: Shape| parts.push(Part { shape, bone });
        // Torso: pelvis, belly, chest, shoulders.
        add(0, ell(j[0] + v(0.0, -0.02, -0.01), v(0.155, 0.11, 0.11)));
        for s in [1.0f32, -1.0] {
            let hip = if s > 0.0 { 1 } else { 2 };
            add(
                hip,
                ell(j[hip] + v(-0.012 * s, 0.02, -0.055), v(0.075, 0.085, 0.07)),
            ); // glute
        }
        add(3, ell(j[3] + v(0.0, 0.0, 0.005), v(0.135, 0.12, 0.1)));
        add(6, ell(j[6] + v(0.0, 0.02, 0.01), v(0.145, 0.13, 0.105)));
        add(9, ell(j[9] + v(0.0, 0.06, -0.005), v(0.165, 0.12, 0.1)));
        for (collar, shoulder) in [(13usize, 16usize), (14, 17)] {
            add(
                collar,
                cap(
                    j[collar] + v(0.0, 0.015, -0.005),
                    j[shoulder] + v(0.0, 0.0, -0.005),
                    0.065,
                    0.058,
                ),
            );
        }
        // Neck and head.
        add(
            12,
            cap(
                j[12] + v(0.0, -0.06, 0.0),
                j[12] + v(0.0, 0.08, 0.02),
                0.055,
                0.05,
            ),
        );
        add(15, ell(j[15] + v(0.0, 0.085, 0.005), v(0.08, 0.105, 0.095)));
        add(15, ell(j[15] + v(0.0, 0.03, 0.06), v(0.05, 0.06, 0.05))); // jaw / face
        // Arms.
        for (sh, el, wr, hand) in [(16usize, 18usize, 20usize, 22usize), (17, 19, 21, 23)] {
            add(sh, cap(j[sh], j[el], 0.052, 0.04));
            add(el, cap(j[el], j[wr], 0.04, 0.029));
            let dir = (j[hand] - j[wr]).normalize();
            add(wr, ell(j[wr] + dir * 0.07, v(0.065, 0.022, 0.045)));
            add(
                wr,
                cap(
                    j[wr] + dir * 0.03 + v(0.0, 0.0, 0.035),
                    j[wr] + dir * 0.06 + v(0.0, -0.01, 0.06),
                    0.014,
                    0.012,
                ),
            ); // thumb
        }
        // Legs and feet.
        for (hip, knee, ankle, foot) in [(1usize, 4usize, 7usize, 10usize), (2, 5, 8, 11)] {
            add(
                hip,
                cap(j[hip] + v(0.0, 0.02, -0.005), j[knee], 0.078, 0.05),
            );
            add(knee, cap(j[knee], j[ankle], 0.05, 0.033));
            add(
                ankle,
                cap(
                    j[ankle] + v(0.0, -0.03, -0.035),
                    j[foot] + v(0.0, -0.03, 0.06),
                    0.035,
                    0.03,
                ),
            );
            add(
                ankle,
                cap(
                    j[ankle] + v(0.0, 0.0, -0.01),
                    j[ankle] + v(0.0, -0.04, -0.02),
                    0.035,
                    0.035,
                ),
            ); // heel
        }
        Self {
            parts,
            outfit,
            rest: j,
        }
    }

    /// Signed distance of the bare body (metres).
    pub fn body_sdf(&self, p: Vec3) -> f32 {
        let first = self.parts[0].shape.sdf(p);
        self.parts[1..]
            .iter()
            .fold(first, |d, part| smin(d, part.shape.sdf(p), BLEND_M))
    }

    /// Bone (joint index) owning the body primitive nearest to `p`.
    pub fn nearest_bone(&self, p: Vec3) -> usize {
        self.parts
            .iter()
            .map(|part| (part.shape.sdf(p), part.bone))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("a body has parts")
            .1
    }

    fn shirt_thickness(&self, p: Vec3) -> Option<f32> {
        let j = &self.rest;
        let hem = j[0].y - 0.09;
        let neck = p.y > j[12].y - 0.035 && p.x.abs() < 0.1;
        if p.y < hem || neck || p.y > j[12].y + 0.04 {
            return None;
        }
        let ax = p.x.abs();
        let shoulder_x = j[16].x;
        let sleeve_end = match self.outfit.top {
            Top::LongSleeves => j[20].x - 0.03,
            Top::ShortSleeves => shoulder_x + 0.15,
        };
        if ax > shoulder_x + 0.02 {
            // Sleeve: loose, widening towards the cuff.
            if ax > sleeve_end {
                return None;
            }
            let t = ((ax - shoulder_x) / (sleeve_end - shoulder_x)).clamp(0.0, 1.0);
            return Some(0.008 + self.outfit.shirt_looseness_m * (0.4 + 0.5 * t));
        }
        // Torso: looser over the belly and towards the hem.
        let down = ((j[9].y - p.y) / (j[9].y - hem)).clamp(0.0, 1.0);
        Some(0.008 + self.outfit.shirt_looseness_m * (0.5 + 0.7 * down))
    }

    fn lower_thickness(&self, p: Vec3) -> Option<f32> {
        let j = &self.rest;
        let waist = j[3].y - 0.02;
        let end = match self.outfit.bottom {
            Bottom::Trousers => j[7].y + 0.06,
            Bottom::Shorts => j[4].y + 0.12,
            Bottom::Skirt => return None,
        };
        if p.y > waist || p.y < end || p.x.abs() > 0.32 {
            return None;
        }
        let down = ((waist - p.y) / (waist - end)).clamp(0.0, 1.0);
        Some(0.006 + self.outfit.trouser_looseness_m * (0.6 + 0.6 * down))
    }

    fn skirt_sdf(&self, p: Vec3) -> f32 {
        if self.outfit.bottom != Bottom::Skirt {
            return f32::INFINITY;
        }
        let j = &self.rest;
        let top = j[3].y - 0.01;
        let bottom = j[4].y + 0.1;
        let t = ((top - p.y) / (top - bottom)).clamp(0.0, 1.0);
        let rx = 0.15 + 0.13 * t.powf(0.8);
        let rz = 0.12 + 0.1 * t.powf(0.8);
        let c = Vec3::new(0.0, 0.0, -0.01 + 0.01 * t);
        let q = Vec3::new((p.x - c.x) / rx, 0.0, (p.z - c.z) / rz);
        let radial = (q.length() - 1.0) * rx.min(rz);
        radial.max(p.y - top).max(bottom - p.y)
    }

    fn hair_sdf(&self, p: Vec3) -> f32 {
        let h = self.rest[15];
        let e = Ellipsoid {
            centre: h + Vec3::new(0.0, 0.1, -0.012),
            radii: Vec3::new(0.088, 0.1, 0.1),
        };
        // Only the top and the back of the head, never the face.
        let on_top = p.y > h.y + 0.1;
        let at_back = p.z < h.z - 0.005 && p.y > h.y + 0.0;
        if on_top || at_back {
            e.sdf(p)
        } else {
            f32::INFINITY
        }
    }

    fn shoe_sdf(&self, p: Vec3) -> f32 {
        if p.y > self.rest[7].y + 0.02 {
            return f32::INFINITY;
        }
        self.body_sdf(p) - 0.008
    }

    /// Distance of each component (body, shirt, lower, skirt, hair, shoe).
    fn components(&self, p: Vec3) -> [(f32, Material); 5] {
        let body = self.body_sdf(p);
        let shirt = self.shirt_thickness(p).map_or(f32::INFINITY, |t| body - t);
        let lower = self
            .lower_thickness(p)
            .map_or(f32::INFINITY, |t| body - t)
            .min(self.skirt_sdf(p));
        [
            (body, Material::Skin),
            (shirt, Material::Shirt),
            (lower, Material::Lower),
            (self.hair_sdf(p), Material::Hair),
            (self.shoe_sdf(p), Material::Shoe),
        ]
    }

    /// Signed distance of the clothed person (metres).
    pub fn sdf(&self, p: Vec3) -> f32 {
        self.components(p)
            .iter()
            .fold(f32::INFINITY, |d, c| d.min(c.0))
    }

    /// Material at (or nearest to) a surface point.
    pub fn material(&self, p: Vec3) -> Material {
        self.components(p)
            .into_iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("a body has components")
            .1
    }
}

/// The rest-pose mesh with everything the animator needs per vertex.
#[derive(Debug, Clone)]
pub struct RestAvatar {
    /// The rest-pose mesh, metres, world frame.
    pub mesh: Mesh,
    /// Material per vertex.
    pub materials: Vec<Material>,
    /// Up to 4 (joint, weight) pairs per vertex, weights summing to 1.
    pub weights: Vec<[(u16, f32); 4]>,
    /// The outfit the mesh was made with.
    pub outfit: Outfit,
}

/// Meshes the clothed body with cells of `cell_m` metres and computes
/// materials and skinning weights.
pub fn build_rest_avatar(skeleton: &Skeleton, outfit: Outfit, cell_m: f32) -> RestAvatar {
    use rayon::prelude::*;
    let model = BodyModel::new(skeleton, outfit.clone());
    let j = skeleton.rest_joints();
    let lo = Vec3::new(-0.98, j[10].y - 0.12, -0.3);
    let hi = Vec3::new(0.98, j[15].y + 0.28, 0.32);
    let sdf = |p: Vec3| model.sdf(p);
    let mut mesh = surface_nets(&sdf, lo, hi, cell_m);
    let materials: Vec<Material> = mesh
        .positions
        .par_iter()
        .map(|&p| model.material(p))
        .collect();
    let weights = mesh
        .positions
        .par_iter()
        .zip(&materials)
        .map(|(&p, m)| skin_weights(skeleton, &model, p, m.is_cloth()))
        .collect();
    mesh.colors = Some(materials.iter().map(|m| m.color(&outfit)).collect());
    mesh.normals = Some(mesh.vertex_normals());
    RestAvatar {
        mesh,
        materials,
        weights,
        outfit,
    }
}

/// The far end of joint `j`'s bone in the rest pose (its child, the mean of
/// several children, or an extension for leaves).
fn bone_end(skeleton: &Skeleton, j: usize) -> Vec3 {
    let r = skeleton.rest_joints();
    let children = skeleton.children(j);
    if children.is_empty() {
        let p = skeleton
            .parent(j)
            .map_or(r[j] + Vec3::Y * 0.1, |p| r[j] + (r[j] - r[p]) * 0.8);
        return if j == 15 { r[j] + Vec3::Y * 0.18 } else { p };
    }
    // The spine's top splits into neck and collars: follow the neck.
    if j == 9 {
        return r[12];
    }
    // Pelvis: towards spine1 (the hips are owned by the thighs).
    if j == 0 {
        return r[3];
    }
    children.iter().map(|&c| r[c]).sum::<Vec3>() / children.len() as f32
}

/// Smooth skinning weights: the bone of the nearest body primitive, its
/// parent and children, weighted by inverse distance to their bone segments
/// (power 8 for skin; 4 for cloth, which blends over a wider band).
fn skin_weights(skeleton: &Skeleton, model: &BodyModel, p: Vec3, cloth: bool) -> [(u16, f32); 4] {
    let primary = model.nearest_bone(p);
    let r = skeleton.rest_joints();
    let mut cand: Vec<usize> = vec![primary];
    if let Some(par) = skeleton.parent(primary) {
        cand.push(par);
    }
    cand.extend(
        skeleton
            .children(primary)
            .into_iter()
            .filter(|&c| !skeleton.children(c).is_empty() || c == 15),
    );
    let power = if cloth { 4 } else { 8 };
    let mut ws: Vec<(usize, f32)> = cand
        .iter()
        .map(|&b| {
            let d = segment_distance(p, r[b], bone_end(skeleton, b)).max(0.005);
            (b, d)
        })
        .collect();
    let dmin = ws.iter().map(|w| w.1).fold(f32::INFINITY, f32::min);
    for w in &mut ws {
        w.1 = (dmin / w.1).powi(power);
        // The owning bone keeps a head start so limbs stay rigid mid-bone.
        if w.0 == primary {
            w.1 *= 1.5;
        }
    }
    ws.sort_by(|a, b| b.1.total_cmp(&a.1));
    ws.truncate(4);
    let sum: f32 = ws.iter().map(|w| w.1).sum();
    let mut out = [(0u16, 0.0f32); 4];
    for (k, w) in ws.iter().enumerate() {
        out[k] = (w.0 as u16, w.1 / sum);
    }
    out
}
