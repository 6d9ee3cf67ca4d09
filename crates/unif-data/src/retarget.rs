//! Retargeting a BVH motion to the 24 SMPL joints by joint-name mapping.
//!
//! **Mapping.** Each BVH joint name is looked up first in the override file
//! (exact name), then, normalised (the part before the last `:` dropped —
//! mixamo's `mixamorig:` — then lower case without `_`, `-`, `.` and spaces),
//! in [`DEFAULT_JOINT_MAP`]. The pelvis must be mapped; two BVH joints on one
//! SMPL joint are an error; BVH joints that map to nothing still move their
//! descendants (only global rotations are transferred).
//!
//! **Rotations, with the rest-pose difference.** Let `B_k` be BVH joint k's
//! global rotation in a frame (identity in the BVH rest pose) and, for SMPL
//! joint j mapped to k, `C_j` the rest correction: the smallest rotation
//! taking SMPL's rest bone direction (j to the next mapped joint down its
//! chain, e.g. shoulder → elbow) to the BVH's rest bone direction between
//! the same two mapped joints. Then SMPL's global rotation is
//! `G_j = B_k · C_j`: SMPL's bone is first turned into the BVH's rest
//! direction, then moved as the BVH bone moves, so posed bone directions
//! agree. A joint without a mapped joint below it (head, feet, hands) takes
//! its parent's correction; an unmapped SMPL joint follows its parent
//! (`G_j = G_parent`). SMPL's local axis-angle is `θ_j = log(G_parentᵀ G_j)`
//! (`θ_0 = log G_0`). The twist of a bone about its own axis in the rest
//! pose is taken as equal (the smallest rotation has none).
//!
//! **World and units.** The BVH world is taken as SMPL's (y up; mixamo and
//! the CMU conversions are). Root translation: the pelvis moves by its BVH
//! displacement from the first frame, `t = s·(p(f) − p(0))`, so frame 0
//! stands at SMPL's rest position. `s` (metres per BVH unit) is
//! [`RetargetConfig::metres_per_unit`] when given (0.01 for centimetres),
//! otherwise the ratio of SMPL's to the BVH's summed rest distances from the
//! pelvis to every mapped joint, which carries strides over to SMPL's
//! proportions.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};
use unif_core::Pose;
use unif_core::rotation::axis_angle_from_matrix;
use unif_core::skeleton::{SMPL_JOINT_COUNT, SMPL_JOINT_NAMES, SMPL_PARENTS, Skeleton};

use crate::bvh::Bvh;
use crate::error::DataError;
use crate::pose_file::PoseSequence;

/// Normalised BVH joint name → SMPL joint name.
pub const DEFAULT_JOINT_MAP: &[(&str, &str)] = &[
    ("hips", "pelvis"),
    ("pelvis", "pelvis"),
    ("hip", "pelvis"),
    ("spine", "spine1"),
    ("spine1", "spine2"),
    ("spine2", "spine3"),
    ("chest", "spine3"),
    ("neck", "neck"),
    ("head", "head"),
    ("leftupleg", "left_hip"),
    ("leftthigh", "left_hip"),
    ("lthigh", "left_hip"),
    ("lefthip", "left_hip"),
    ("leftleg", "left_knee"),
    ("leftknee", "left_knee"),
    ("leftshin", "left_knee"),
    ("lshin", "left_knee"),
    ("leftfoot", "left_ankle"),
    ("leftankle", "left_ankle"),
    ("lfoot", "left_ankle"),
    ("lefttoebase", "left_foot"),
    ("lefttoe", "left_foot"),
    ("ltoe", "left_foot"),
    ("leftshoulder", "left_collar"),
    ("leftcollar", "left_collar"),
    ("lcollar", "left_collar"),
    ("leftclavicle", "left_collar"),
    ("leftarm", "left_shoulder"),
    ("leftupperarm", "left_shoulder"),
    ("lshldr", "left_shoulder"),
    ("leftforearm", "left_elbow"),
    ("leftlowerarm", "left_elbow"),
    ("leftelbow", "left_elbow"),
    ("lforearm", "left_elbow"),
    ("lefthand", "left_wrist"),
    ("leftwrist", "left_wrist"),
    ("lhand", "left_wrist"),
    ("lefthandmiddle1", "left_hand"),
    ("rightupleg", "right_hip"),
    ("rightthigh", "right_hip"),
    ("rthigh", "right_hip"),
    ("righthip", "right_hip"),
    ("rightleg", "right_knee"),
    ("rightknee", "right_knee"),
    ("rightshin", "right_knee"),
    ("rshin", "right_knee"),
    ("rightfoot", "right_ankle"),
    ("rightankle", "right_ankle"),
    ("rfoot", "right_ankle"),
    ("righttoebase", "right_foot"),
    ("righttoe", "right_foot"),
    ("rtoe", "right_foot"),
    ("rightshoulder", "right_collar"),
    ("rightcollar", "right_collar"),
    ("rcollar", "right_collar"),
    ("rightclavicle", "right_collar"),
    ("rightarm", "right_shoulder"),
    ("rightupperarm", "right_shoulder"),
    ("rshldr", "right_shoulder"),
    ("rightforearm", "right_elbow"),
    ("rightlowerarm", "right_elbow"),
    ("rightelbow", "right_elbow"),
    ("rforearm", "right_elbow"),
    ("righthand", "right_wrist"),
    ("rightwrist", "right_wrist"),
    ("rhand", "right_wrist"),
    ("righthandmiddle1", "right_hand"),
];

/// The next joint down each SMPL joint's chain (the bone it rotates).
const CHAIN_CHILD: [Option<usize>; SMPL_JOINT_COUNT] = [
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(10),
    Some(11),
    Some(12),
    None,
    None,
    Some(15),
    Some(16),
    Some(17),
    None,
    Some(18),
    Some(19),
    Some(20),
    Some(21),
    Some(22),
    Some(23),
    None,
    None,
];

/// The override file (JSON): `{"replace_defaults": false, "joints":
/// {"BVH name": "smpl_name" | null}}`; `null` unmaps a joint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointMapFile {
    /// When true, only `joints` is used (no default table).
    #[serde(default)]
    pub replace_defaults: bool,
    /// BVH joint name → skeleton joint name (`None`: ignore that BVH joint).
    /// Every key must name a joint of the BVH it is used with, once.
    #[serde(deserialize_with = "unique_keys")]
    pub joints: BTreeMap<String, Option<String>>,
    /// The file it was read from (set by [`JointMapFile::read`]; named in
    /// errors).
    #[serde(skip)]
    pub path: Option<PathBuf>,
}

/// A JSON object as a map, refusing a key given twice (serde's maps keep
/// the last, so one of two mappings would vanish without a word).
fn unique_keys<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, Option<String>>, D::Error> {
    struct Unique;
    impl<'de> serde::de::Visitor<'de> for Unique {
        type Value = BTreeMap<String, Option<String>>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an object of BVH joint names to SMPL joint names or null")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut a: A,
        ) -> Result<Self::Value, A::Error> {
            let mut m = BTreeMap::new();
            while let Some((k, v)) = a.next_entry::<String, Option<String>>()? {
                if m.contains_key(&k) {
                    return Err(serde::de::Error::custom(format!(
                        "joint '{k}' is mapped twice"
                    )));
                }
                m.insert(k, v);
            }
            Ok(m)
        }
    }
    d.deserialize_map(Unique)
}

impl JointMapFile {
    /// Reads and checks a joint-map JSON file.
    pub fn read(path: &Path) -> Result<Self, DataError> {
        let text =
            crate::input::read_text(path, crate::input::limits::MAX_DOCUMENT_BYTES, "joint map")?;
        let mut m: Self =
            serde_json::from_str(&text).map_err(|e| DataError::parse(path, "joint map", e))?;
        m.path = Some(path.to_path_buf());
        for (b, s) in &m.joints {
            if let Some(s) = s
                && !SMPL_JOINT_NAMES.contains(&s.as_str())
            {
                return Err(DataError::malformed(
                    path,
                    "joint map",
                    format!("'{b}' maps to '{s}', which is not an SMPL joint name"),
                ));
            }
        }
        Ok(m)
    }
}

/// Retargeting settings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RetargetConfig {
    /// Metres per BVH unit (0.01 for centimetres); `None`: from the rest
    /// poses (see the module docs).
    pub metres_per_unit: Option<f32>,
    /// Joint-name overrides on top of (or replacing) the default table.
    pub overrides: Option<JointMapFile>,
}

/// `mixamorig:LeftUpLeg` → `leftupleg`.
pub fn normalise_joint_name(name: &str) -> String {
    let tail = name.rsplit(':').next().unwrap_or(name);
    tail.chars()
        .filter(|c| !matches!(c, '_' | '-' | '.' | ' '))
        .flat_map(char::to_lowercase)
        .collect()
}

/// SMPL joint index → BVH joint index, for the mapped joints.
pub fn map_joints(
    bvh: &Bvh,
    overrides: Option<&JointMapFile>,
    path: &Path,
) -> Result<[Option<usize>; SMPL_JOINT_COUNT], DataError> {
    if let Some(o) = overrides {
        let unknown: Vec<&str> = o
            .joints
            .keys()
            .filter(|k| !bvh.joints.iter().any(|j| &j.name == *k))
            .map(String::as_str)
            .collect();
        // A map shared by several rigs (finger keys a rig without fingers
        // lacks, two name prefixes) is fine: its unmatched keys are listed
        // in the retarget summary. One that matches no joint at all is for
        // another rig, or all typos.
        if !o.joints.is_empty() && unknown.len() == o.joints.len() {
            const SHOWN: usize = 8;
            let some: Vec<&str> = bvh
                .joints
                .iter()
                .take(SHOWN)
                .map(|j| j.name.as_str())
                .collect();
            let more = bvh.joints.len().saturating_sub(SHOWN);
            return Err(DataError::invalid(
                path,
                format!(
                    "the joint map{} names no joint this BVH has: {unknown:?} (keys are \
                     BVH joint names, matched exactly; its joints: {some:?}{})",
                    o.path
                        .as_ref()
                        .map_or(String::new(), |p| format!(" {}", p.display())),
                    if more > 0 {
                        format!(" and {more} more")
                    } else {
                        String::new()
                    }
                ),
            ));
        }
    }
    let mut map: [Option<usize>; SMPL_JOINT_COUNT] = [None; SMPL_JOINT_COUNT];
    let use_defaults = overrides.is_none_or(|o| !o.replace_defaults);
    for (k, j) in bvh.joints.iter().enumerate() {
        let target: Option<&str> = match overrides.and_then(|o| o.joints.get(&j.name)) {
            Some(t) => t.as_deref(),
            None if use_defaults => {
                let n = normalise_joint_name(&j.name);
                DEFAULT_JOINT_MAP
                    .iter()
                    .find(|(b, _)| *b == n)
                    .map(|(_, s)| *s)
            }
            None => None,
        };
        let Some(target) = target else { continue };
        let s = SMPL_JOINT_NAMES
            .iter()
            .position(|n| *n == target)
            .expect("tables hold SMPL names");
        if let Some(prev) = map[s] {
            return Err(DataError::malformed(
                path,
                "bvh",
                format!(
                    "joints '{}' and '{}' both map to SMPL '{target}' (unmap one in a joint-map file)",
                    bvh.joints[prev].name, j.name
                ),
            ));
        }
        map[s] = Some(k);
    }
    if map[0].is_none() {
        let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
        return Err(DataError::malformed(
            path,
            "bvh",
            format!(
                "no joint maps to the SMPL pelvis (joints: {names:?}); name it in a joint-map file"
            ),
        ));
    }
    Ok(map)
}

/// The BVH motion as SMPL poses on `skeleton` (the SMPL tree).
pub fn retarget_bvh(
    bvh: &Bvh,
    skeleton: &Skeleton,
    cfg: &RetargetConfig,
    path: &Path,
) -> Result<PoseSequence, DataError> {
    retarget_bvh_with_report(bvh, skeleton, cfg, path).map(|(seq, _)| seq)
}

/// [`retarget_bvh`] and what it did (scale, mapped and unmapped joints),
/// from one mapping.
pub fn retarget_bvh_with_report(
    bvh: &Bvh,
    skeleton: &Skeleton,
    cfg: &RetargetConfig,
    path: &Path,
) -> Result<(PoseSequence, RetargetSummary), DataError> {
    if !skeleton.is_smpl_tree() {
        return Err(DataError::Config(
            "BVH retargeting needs a model on the SMPL tree (24 joints)".into(),
        ));
    }
    let map = map_joints(bvh, cfg.overrides.as_ref(), path)?;
    let smpl_rest = skeleton.rest_joints();
    let bvh_rest = bvh.rest_positions();
    // Rest corrections C_j (parents precede children in SMPL order).
    let mut corr = [Mat3::IDENTITY; SMPL_JOINT_COUNT];
    for j in 0..SMPL_JOINT_COUNT {
        let inherited = SMPL_PARENTS[j].map_or(Mat3::IDENTITY, |p| corr[p]);
        corr[j] = inherited;
        let Some(k) = map[j] else { continue };
        let mut d = CHAIN_CHILD[j];
        while let Some(c) = d {
            if map[c].is_some() {
                break;
            }
            d = CHAIN_CHILD[c];
        }
        let Some(d) = d else { continue };
        let kd = map[d].expect("loop stops on a mapped joint");
        let u_s = smpl_rest[d] - smpl_rest[j];
        let u_b = bvh_rest[kd] - bvh_rest[k];
        if u_s.length() < 1e-6 || u_b.length() < 1e-9 {
            continue;
        }
        corr[j] = Mat3::from_quat(Quat::from_rotation_arc(u_s.normalize(), u_b.normalize()));
    }
    let scale = retarget_scale(&map, smpl_rest, &bvh_rest, cfg, path)?;
    let k0 = map[0].expect("pelvis is mapped");
    let p0 = bvh.global(0).1[k0];
    let poses = (0..bvh.frames.len())
        .map(|f| {
            let (rot, pos) = bvh.global(f);
            let mut g = [Mat3::IDENTITY; SMPL_JOINT_COUNT];
            let mut aa = vec![Vec3::ZERO; SMPL_JOINT_COUNT];
            for j in 0..SMPL_JOINT_COUNT {
                let parent = SMPL_PARENTS[j].map_or(Mat3::IDENTITY, |p| g[p]);
                g[j] = match map[j] {
                    Some(k) => rot[k] * corr[j],
                    None => parent,
                };
                aa[j] = axis_angle_from_matrix(parent.transpose() * g[j]);
            }
            Pose {
                local_axis_angles: aa,
                root_translation: (pos[k0] - p0) * scale,
            }
        })
        .collect();
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        joint_parents: Some(SMPL_PARENTS.to_vec()),
        frame_seconds: bvh.frame_seconds,
        poses,
    };
    seq.validate(path)?;
    let report = summary_of(bvh, &map, scale, cfg);
    Ok((seq, report))
}

/// Metres per BVH unit: the configured one, or inferred from the rest
/// poses (see the module docs).
fn retarget_scale(
    map: &[Option<usize>; SMPL_JOINT_COUNT],
    smpl_rest: &[Vec3],
    bvh_rest: &[Vec3],
    cfg: &RetargetConfig,
    path: &Path,
) -> Result<f32, DataError> {
    match cfg.metres_per_unit {
        Some(s) if s.is_finite() && s > 0.0 => Ok(s),
        Some(s) => Err(DataError::Config(format!(
            "BVH scale must be > 0 metres per unit, got {s}"
        ))),
        None => {
            let k0 = map[0].expect("pelvis is mapped");
            let (mut num, mut den) = (0.0f32, 0.0f32);
            for j in 1..SMPL_JOINT_COUNT {
                if let Some(k) = map[j] {
                    num += (smpl_rest[j] - smpl_rest[0]).length();
                    den += (bvh_rest[k] - bvh_rest[k0]).length();
                }
            }
            if den <= 0.0 || num <= 0.0 {
                return Err(DataError::malformed(
                    path,
                    "bvh",
                    "cannot infer the scale (only the pelvis is mapped or all joints coincide); \
                     give metres per unit",
                ));
            }
            Ok(num / den)
        }
    }
}

/// What [`retarget_bvh`] makes of a BVH, for the user to check: the scale
/// and the joint mapping (the same computations, nothing else is read).
#[derive(Debug, Clone, PartialEq)]
pub struct RetargetSummary {
    /// Metres per BVH unit applied to the root translation.
    pub metres_per_unit: f32,
    /// The scale was inferred from the rest poses (not given).
    pub scale_inferred: bool,
    /// (BVH joint, SMPL joint) for every mapped SMPL joint, in SMPL order.
    pub mapped: Vec<(String, String)>,
    /// BVH joints that map to no SMPL joint (they still move their
    /// descendants), in file order.
    pub unmapped_bvh: Vec<String>,
    /// SMPL joints no BVH joint maps to (they follow their parent), in
    /// SMPL order.
    pub unmapped_smpl: Vec<String>,
    /// Joint-map keys that name no joint of this BVH (ignored: a typo, or
    /// a key for another rig the map also serves), sorted.
    pub unused_map_keys: Vec<String>,
}

impl RetargetSummary {
    /// Lines for a log or a terminal: the scale, the mapped pairs and both
    /// unmapped lists.
    pub fn lines(&self) -> Vec<String> {
        let how = if self.scale_inferred {
            "inferred from the rest poses"
        } else {
            "given"
        };
        let pairs: Vec<String> = self
            .mapped
            .iter()
            .map(|(b, s)| format!("{b} -> {s}"))
            .collect();
        let list = |v: &[String]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        let mut lines = vec![
            format!("BVH scale: {} m per unit ({how})", {
                let s = format!("{:.6}", self.metres_per_unit);
                s.trim_end_matches('0').trim_end_matches('.').to_string()
            }),
            format!("mapped joints ({}): {}", pairs.len(), pairs.join(", ")),
            format!(
                "unmapped BVH joints ({}, they still move their children): {}",
                self.unmapped_bvh.len(),
                list(&self.unmapped_bvh)
            ),
            format!(
                "SMPL joints without a BVH joint ({}, they follow their parent): {}",
                self.unmapped_smpl.len(),
                list(&self.unmapped_smpl)
            ),
        ];
        if !self.unused_map_keys.is_empty() {
            lines.push(format!(
                "joint-map keys this BVH does not have ({}, ignored; keys are BVH joint names, \
                 matched exactly): {}",
                self.unused_map_keys.len(),
                self.unused_map_keys.join(", ")
            ));
        }
        lines
    }
}

/// The scale and joint mapping [`retarget_bvh`] uses for `bvh` with `cfg`
/// (the same errors for the same files).
pub fn retarget_summary(
    bvh: &Bvh,
    skeleton: &Skeleton,
    cfg: &RetargetConfig,
    path: &Path,
) -> Result<RetargetSummary, DataError> {
    if !skeleton.is_smpl_tree() {
        return Err(DataError::Config(
            "BVH retargeting needs a model on the SMPL tree (24 joints)".into(),
        ));
    }
    let map = map_joints(bvh, cfg.overrides.as_ref(), path)?;
    let metres_per_unit = retarget_scale(
        &map,
        skeleton.rest_joints(),
        &bvh.rest_positions(),
        cfg,
        path,
    )?;
    Ok(summary_of(bvh, &map, metres_per_unit, cfg))
}

/// The summary of a mapping and a scale.
fn summary_of(
    bvh: &Bvh,
    map: &[Option<usize>; SMPL_JOINT_COUNT],
    metres_per_unit: f32,
    cfg: &RetargetConfig,
) -> RetargetSummary {
    RetargetSummary {
        metres_per_unit,
        scale_inferred: cfg.metres_per_unit.is_none(),
        mapped: (0..SMPL_JOINT_COUNT)
            .filter_map(|j| {
                map[j].map(|k| (bvh.joints[k].name.clone(), SMPL_JOINT_NAMES[j].to_string()))
            })
            .collect(),
        unmapped_bvh: (0..bvh.joints.len())
            .filter(|k| !map.contains(&Some(*k)))
            .map(|k| bvh.joints[k].name.clone())
            .collect(),
        unmapped_smpl: (0..SMPL_JOINT_COUNT)
            .filter(|&j| map[j].is_none())
            .map(|j| SMPL_JOINT_NAMES[j].to_string())
            .collect(),
        unused_map_keys: cfg.overrides.as_ref().map_or_else(Vec::new, |o| {
            let mut keys: Vec<String> = o
                .joints
                .keys()
                .filter(|k| !bvh.joints.iter().any(|j| &j.name == *k))
                .cloned()
                .collect();
            keys.sort();
            keys
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::parse_bvh;
    use std::fmt::Write as _;

    /// A BVH on SMPL's chains with mixamo names (centimetres); `rest`
    /// replaces SMPL rest positions, `frames` are rows of channel values.
    fn write_bvh(rest: &[Vec3], frames: &[Vec<f32>]) -> String {
        // (mixamo name, SMPL index), in an order where parents come first.
        let joints: &[(&str, usize)] = &[
            ("Hips", 0),
            ("Spine", 3),
            ("Spine1", 6),
            ("Spine2", 9),
            ("Neck", 12),
            ("Head", 15),
            ("LeftShoulder", 13),
            ("LeftArm", 16),
            ("LeftForeArm", 18),
            ("LeftHand", 20),
            ("RightShoulder", 14),
            ("RightArm", 17),
            ("RightForeArm", 19),
            ("RightHand", 21),
            ("LeftUpLeg", 1),
            ("LeftLeg", 4),
            ("LeftFoot", 7),
            ("RightUpLeg", 2),
            ("RightLeg", 5),
            ("RightFoot", 8),
        ];
        fn emit(s: &mut String, joints: &[(&str, usize)], idx: usize, rest: &[Vec3], depth: usize) {
            let (name, j) = joints[idx];
            let pad = "  ".repeat(depth);
            let off = match SMPL_PARENTS[j] {
                None => rest[j] * 100.0,
                Some(p) => (rest[j] - rest[p]) * 100.0,
            };
            let kind = if depth == 0 { "ROOT" } else { "JOINT" };
            let _ = writeln!(s, "{pad}{kind} mixamorig:{name}\n{pad}{{");
            let _ = writeln!(s, "{pad}  OFFSET {} {} {}", off.x, off.y, off.z);
            if depth == 0 {
                let _ = writeln!(
                    s,
                    "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
                );
            } else {
                let _ = writeln!(s, "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation");
            }
            let children: Vec<usize> = (0..joints.len())
                .filter(|&c| SMPL_PARENTS[joints[c].1] == Some(j))
                .collect();
            if children.is_empty() {
                let _ = writeln!(
                    s,
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 5 0\n{pad}  }}"
                );
            }
            for c in children {
                emit(s, joints, c, rest, depth + 1);
            }
            let _ = writeln!(s, "{pad}}}");
        }
        let mut s = String::from("HIERARCHY\n");
        emit(&mut s, joints, 0, rest, 0);
        let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: 0.0333333", frames.len());
        for f in frames {
            let row: Vec<String> = f.iter().map(|v| v.to_string()).collect();
            let _ = writeln!(s, "{}", row.join(" "));
        }
        s
    }

    /// Channel-row index of a joint's first rotation value in [`write_bvh`]
    /// order (emitted depth-first: the parse gives `first_value`).
    fn first_value(b: &Bvh, name: &str) -> usize {
        b.joints[b.joint_index(&format!("mixamorig:{name}")).unwrap()].first_value
    }

    fn smpl_rest() -> Vec<Vec3> {
        Skeleton::smpl_mean().rest_joints().to_vec()
    }

    #[test]
    fn same_rest_pose_gives_the_bvh_rotations() {
        let rest = smpl_rest();
        let zero = vec![0.0f32; 6 + 3 * 19];
        let text = write_bvh(&rest, &[zero.clone(), zero.clone()]);
        let mut b = parse_bvh(&text, Path::new("t.bvh")).unwrap();
        assert_eq!(b.joints.len(), 20);
        // Frame 1: LeftArm Zrotation 90°, Hips Yrotation 30° and a step of
        // 10 cm forward.
        let arm = first_value(&b, "LeftArm");
        b.frames[1][arm] = 90.0;
        b.frames[1][5] = 30.0;
        b.frames[1][2] = 10.0;
        let skel = Skeleton::smpl_mean();
        let cfg = RetargetConfig {
            metres_per_unit: Some(0.01),
            overrides: None,
        };
        let s = retarget_bvh(&b, &skel, &cfg, Path::new("t.bvh")).unwrap();
        for a in &s.poses[0].local_axis_angles {
            assert!(a.length() < 1e-5, "rest frame gives {a}");
        }
        let p = &s.poses[1];
        for (j, a) in p.local_axis_angles.iter().enumerate() {
            let want = match j {
                0 => Vec3::new(0.0, 30f32.to_radians(), 0.0),
                16 => Vec3::new(0.0, 0.0, std::f32::consts::FRAC_PI_2),
                _ => Vec3::ZERO,
            };
            assert!((*a - want).length() < 1e-4, "joint {j}: {a} vs {want}");
        }
        assert!((p.root_translation - Vec3::new(0.0, 0.0, 0.1)).length() < 1e-6);
        // The inferred scale of a centimetre skeleton is 0.01.
        let auto = retarget_bvh(&b, &skel, &RetargetConfig::default(), Path::new("t.bvh")).unwrap();
        assert!((auto.poses[1].root_translation.z - 0.1).abs() < 1e-5);
        // A root 10²⁸ m away is refused, and the error calls the file a BVH.
        b.frames[1][0] = 1e30;
        let e = retarget_bvh(&b, &skel, &cfg, Path::new("t.bvh"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.bvh: malformed BVH motion") && e.contains("root translation"),
            "{e}"
        );
    }

    #[test]
    fn rest_difference_and_posed_bone_directions() {
        // The BVH rests in an A-pose: arms 45° down (SMPL rests in a T-pose).
        let mut rest = smpl_rest();
        for (sh, el, wr, hand, side) in [(16, 18, 20, 22, 1.0f32), (17, 19, 21, 23, -1.0)] {
            let down = Vec3::new(side, -1.0, 0.0).normalize();
            let upper = (rest[el] - rest[sh]).length();
            let lower = (rest[wr] - rest[el]).length();
            let h = (rest[hand] - rest[wr]).length();
            rest[el] = rest[sh] + down * upper;
            rest[wr] = rest[el] + down * lower;
            rest[hand] = rest[wr] + down * h;
        }
        let zero = vec![0.0f32; 6 + 3 * 19];
        let mut frames = vec![zero.clone(); 4];
        // Random rotations on every joint in frames 1..4.
        let mut rng = crate::rng::Rng::new(7);
        for f in frames.iter_mut().skip(1) {
            for v in f.iter_mut().skip(3) {
                *v = (rng.uniform() as f32 - 0.5) * 120.0;
            }
        }
        let text = write_bvh(&rest, &frames);
        let b = parse_bvh(&text, Path::new("a.bvh")).unwrap();
        let skel = Skeleton::smpl_mean();
        let s = retarget_bvh(&b, &skel, &RetargetConfig::default(), Path::new("a.bvh")).unwrap();
        // Rest frame: SMPL's left arm now points 45° down.
        let posed = skel.forward_kinematics(&s.poses[0]).unwrap();
        let dir = (posed.joints[18] - posed.joints[16]).normalize();
        assert!(
            (dir - Vec3::new(1.0, -1.0, 0.0).normalize()).length() < 1e-4,
            "{dir}"
        );
        // Every frame: each mapped bone points where the BVH bone points.
        let bones = [
            ("LeftArm", "LeftForeArm", 16, 18),
            ("LeftForeArm", "LeftHand", 18, 20),
            ("RightArm", "RightForeArm", 17, 19),
            ("LeftUpLeg", "LeftLeg", 1, 4),
            ("RightLeg", "RightFoot", 5, 8),
            ("Spine", "Spine1", 3, 6),
            ("Neck", "Head", 12, 15),
            ("LeftShoulder", "LeftArm", 13, 16),
        ];
        for f in 0..frames.len() {
            let posed = skel.forward_kinematics(&s.poses[f]).unwrap();
            let (_, pos) = b.global(f);
            for (bn, bc, sn, sc) in bones {
                let kb = b.joint_index(&format!("mixamorig:{bn}")).unwrap();
                let kc = b.joint_index(&format!("mixamorig:{bc}")).unwrap();
                let want = (pos[kc] - pos[kb]).normalize();
                let got = (posed.joints[sc] - posed.joints[sn]).normalize();
                assert!(
                    (got - want).length() < 1e-3,
                    "frame {f} {bn}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn summary_reports_the_scale_and_the_mapping_retargeting_uses() {
        let rest = smpl_rest();
        let zero = vec![0.0f32; 6 + 3 * 19];
        let mut step = zero.clone();
        step[0] = 100.0; // 100 BVH units along x in frame 1
        // Neck renamed to a name no table knows: unmapped on both sides.
        let text = write_bvh(&rest, &[zero, step]).replace("mixamorig:Neck", "mixamorig:Tail");
        let p = Path::new("walk.bvh");
        let b = parse_bvh(&text, p).unwrap();
        let skel = Skeleton::smpl_mean();
        let cfg = RetargetConfig::default();
        let sum = retarget_summary(&b, &skel, &cfg, p).unwrap();
        assert!(sum.scale_inferred);
        // The BVH is SMPL's rest in centimetres: 0.01 m per unit.
        assert!(
            (sum.metres_per_unit - 0.01).abs() < 1e-6,
            "{}",
            sum.metres_per_unit
        );
        assert_eq!(sum.mapped.len(), 19);
        assert_eq!(
            sum.mapped[0],
            ("mixamorig:Hips".to_string(), "pelvis".to_string())
        );
        assert_eq!(sum.unmapped_bvh, vec!["mixamorig:Tail".to_string()]);
        assert_eq!(
            sum.unmapped_smpl,
            ["left_foot", "right_foot", "neck", "left_hand", "right_hand"]
        );
        // The reported scale is the one the root translation gets.
        let seq = retarget_bvh(&b, &skel, &cfg, p).unwrap();
        let t = seq.poses[1].root_translation;
        assert!((t.x - 100.0 * sum.metres_per_unit).abs() < 1e-5, "{t}");
        let lines = sum.lines();
        assert!(
            lines[0].contains("0.01") && lines[0].contains("inferred"),
            "{lines:?}"
        );
        assert!(lines[2].contains("mixamorig:Tail"), "{lines:?}");
        // A given scale is reported as given.
        let given = RetargetConfig {
            metres_per_unit: Some(0.02),
            overrides: None,
        };
        let sum = retarget_summary(&b, &skel, &given, p).unwrap();
        assert_eq!((sum.metres_per_unit, sum.scale_inferred), (0.02, false));
    }

    #[test]
    fn mapping_errors_and_overrides() {
        let text = "HIERARCHY\nROOT Body\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n \
                    JOINT Thing\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  \
                    End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0 0 0\n";
        let p = Path::new("odd.bvh");
        let b = parse_bvh(text, p).unwrap();
        let skel = Skeleton::smpl_mean();
        let err = retarget_bvh(&b, &skel, &RetargetConfig::default(), p)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("odd.bvh") && err.contains("SMPL pelvis"),
            "{err}"
        );
        let overrides = JointMapFile {
            replace_defaults: false,
            joints: [
                ("Body".to_string(), Some("pelvis".to_string())),
                ("Thing".to_string(), Some("spine1".to_string())),
            ]
            .into(),
            path: None,
        };
        let cfg = RetargetConfig {
            metres_per_unit: None,
            overrides: Some(overrides.clone()),
        };
        let s = retarget_bvh(&b, &skel, &cfg, p).unwrap();
        assert_eq!(s.poses.len(), 1);
        let mut dup = overrides;
        dup.joints.insert("Thing".into(), Some("pelvis".into()));
        let cfg = RetargetConfig {
            metres_per_unit: None,
            overrides: Some(dup),
        };
        let err = retarget_bvh(&b, &skel, &cfg, p).unwrap_err().to_string();
        assert!(err.contains("both map to SMPL 'pelvis'"), "{err}");
        // Keys that name no joint of the BVH (a typo, another rig's names)
        // are listed in the summary; a map that matches no joint at all is
        // an error naming it, its keys and some of the BVH's joints.
        let dir = crate::test_dir("joint_map_typo");
        let map_path = dir.join("map.json");
        std::fs::write(
            &map_path,
            r#"{"joints": {"Body": "pelvis", "Thingg": "spine1", "NoSuchJoint": null}}"#,
        )
        .unwrap();
        let cfg = RetargetConfig {
            metres_per_unit: Some(0.01),
            overrides: Some(JointMapFile::read(&map_path).unwrap()),
        };
        let (_, summary) = retarget_bvh_with_report(&b, &skel, &cfg, p).unwrap();
        assert_eq!(summary.unused_map_keys, ["NoSuchJoint", "Thingg"]);
        // A key given twice: serde kept the last and dropped the other.
        let twice = dir.join("twice.json");
        std::fs::write(
            &twice,
            r#"{"joints": {"Body": "pelvis", "Body": "spine1"}}"#,
        )
        .unwrap();
        let err = unif_core::report::error_report(&JointMapFile::read(&twice).unwrap_err());
        assert!(
            err.contains("twice.json") && err.contains("joint 'Body' is mapped twice"),
            "{err}"
        );
        let last = summary.lines().pop().unwrap();
        assert!(
            last.contains("joint-map keys this BVH does not have (2")
                && last.contains("NoSuchJoint, Thingg"),
            "{last}"
        );
        std::fs::write(
            &map_path,
            r#"{"joints": {"Bodyy": "pelvis", "NoSuchJoint": null}}"#,
        )
        .unwrap();
        let cfg = RetargetConfig {
            metres_per_unit: None,
            overrides: Some(JointMapFile::read(&map_path).unwrap()),
        };
        let err = retarget_bvh(&b, &skel, &cfg, p).unwrap_err().to_string();
        for want in [
            "odd.bvh",
            "map.json",
            r#"["Bodyy", "NoSuchJoint"]"#,
            r#"its joints: ["Body", "Thing"]"#,
        ] {
            assert!(err.contains(want), "{err} (wanted {want})");
        }
        assert_eq!(normalise_joint_name("mixamorig:Left_Up-Leg"), "leftupleg");
    }
}
