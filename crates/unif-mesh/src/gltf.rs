//! Binary glTF 2.0 (GLB) written by hand, in two kinds:
//!
//! - [`glb_bytes`]: one mesh node per frame with positions, normals and
//!   per-vertex part colours (`COLOR_0`, linear RGB). A sequence of frames
//!   becomes an animation in which node i has scale 1 during frame i and 0
//!   otherwise (STEP keyframes), which Blender imports as a flip-book: every
//!   frame is the model's own surface, pose-dependent shape included.
//! - [`rig_glb_bytes`]: one rest-pose mesh on a glTF skin whose joints are
//!   the model's skeleton ([`crate::rig`]), with `JOINTS_0`/`WEIGHTS_0`, and
//!   optionally one animation of joint rotations and root translation, which
//!   Blender imports as an armature with an action.

use glam::{Quat, Vec3};
use serde_json::{Value, json};
use unif_core::Pose;

use crate::MeshError;
use crate::mesh::Mesh;
use crate::palette::{part_colour_linear, srgb8_to_linear};
use crate::rig::Rig;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// Appends data as a new view and accessor; returns the accessor index.
    fn push(&mut self, data: &[u8], target: Option<u32>, accessor: Value) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({
            "buffer": 0,
            "byteOffset": self.bin.len(),
            "byteLength": data.len(),
        });
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        self.bin.extend_from_slice(data);
        self.views.push(view);
        let mut a = accessor;
        a["bufferView"] = json!(self.views.len() - 1);
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn vec3s(&mut self, v: &[[f32; 3]], target: Option<u32>, bounds: bool) -> usize {
        let mut a = json!({"componentType": FLOAT, "count": v.len(), "type": "VEC3"});
        if bounds {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in v {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.push(bytemuck::cast_slice(v), target, a)
    }

    /// Positions (with bounds), normals, part colours and indices of a
    /// mesh: the primitive's `attributes` object and its `indices`.
    fn mesh_attributes(&mut self, m: &Mesh) -> (Value, usize) {
        let pos: Vec<[f32; 3]> = m.positions.iter().map(|p| p.to_array()).collect();
        let nrm: Vec<[f32; 3]> = m.vertex_normals().iter().map(|n| n.to_array()).collect();
        // Part colours (or the mesh's own colours), linear light; white
        // without either.
        let col: Vec<[f32; 3]> = match (&m.labels, &m.colors) {
            (Some(l), _) => l.iter().map(|&l| part_colour_linear(l)).collect(),
            (None, Some(c)) => c.iter().map(|&c| srgb8_to_linear(c)).collect(),
            (None, None) => vec![[1.0; 3]; m.positions.len()],
        };
        let idx: Vec<u32> = m.triangles.iter().flatten().copied().collect();
        let p = self.vec3s(&pos, Some(ARRAY_BUFFER), true);
        let n = self.vec3s(&nrm, Some(ARRAY_BUFFER), false);
        let c = self.vec3s(&col, Some(ARRAY_BUFFER), false);
        let ix = self.push(
            bytemuck::cast_slice(&idx),
            Some(ELEMENT_ARRAY_BUFFER),
            json!({"componentType": UNSIGNED_INT, "count": idx.len(), "type": "SCALAR"}),
        );
        (json!({"POSITION": p, "NORMAL": n, "COLOR_0": c}), ix)
    }

    /// The accessor of keyframe times (from [`keyframe_times`]; with the
    /// bounds glTF requires).
    fn times(&mut self, times: &[f32]) -> usize {
        let frames = times.len();
        self.push(
            bytemuck::cast_slice(times),
            None,
            json!({
                "componentType": FLOAT, "count": frames, "type": "SCALAR",
                "min": [0.0], "max": [times[frames - 1]],
            }),
        )
    }

    /// The GLB file: `doc` with the buffer, views and accessors added.
    fn finish(mut self, mut doc: Value) -> Vec<u8> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        doc["buffers"] = json!([{"byteLength": self.bin.len()}]);
        doc["bufferViews"] = json!(self.views);
        doc["accessors"] = json!(self.accessors);
        let mut text = serde_json::to_vec(&doc).expect("JSON values serialise");
        while !text.len().is_multiple_of(4) {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + self.bin.len();
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&text);
        out.extend_from_slice(&(self.bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&self.bin);
        out
    }
}

fn new_builder() -> Builder {
    Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    }
}

/// The one material: vertex colours (`COLOR_0`) times white.
fn part_colour_material() -> Value {
    json!({
        "name": "part colours (vertex COLOR_0)",
        "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
            "metallicFactor": 0.0,
            "roughnessFactor": 0.8,
        },
        "doubleSided": false,
    })
}

/// Keyframe times `i · frame_seconds`, seconds, for `frames` frames: each
/// finite and later than the one before in f32, as glTF requires of an
/// animation's input (3·10³⁸ s a frame overflows to ∞ at the third frame).
fn keyframe_times(frames: usize, frame_seconds: f32) -> Result<Vec<f32>, MeshError> {
    if !(frame_seconds.is_finite() && frame_seconds > 0.0) {
        return Err(MeshError::Config(format!(
            "frame duration must be > 0 s, got {frame_seconds}"
        )));
    }
    let times: Vec<f32> = (0..frames).map(|i| i as f32 * frame_seconds).collect();
    if let Some(i) = (1..frames).find(|&i| !(times[i].is_finite() && times[i] > times[i - 1])) {
        return Err(MeshError::Config(format!(
            "a frame duration of {frame_seconds} s over {frames} frames gives keyframe {i} the \
             time {} s after {} s: the times must be finite and increasing",
            times[i],
            times[i - 1]
        )));
    }
    Ok(times)
}

/// A GLB of one mesh (`meshes.len() == 1`) or of an animation whose frames
/// last `frame_seconds` each.
pub fn glb_bytes(meshes: &[Mesh], frame_seconds: f32) -> Result<Vec<u8>, MeshError> {
    if meshes.is_empty() {
        return Err(MeshError::Config("no meshes to export".into()));
    }
    if let Some(i) = meshes.iter().position(|m| m.triangles.is_empty()) {
        return Err(MeshError::Config(format!("frame {i} has an empty mesh")));
    }
    // Non-finite positions or normals are invalid glTF (the writers of PLY
    // and OBJ refuse them too).
    for (i, m) in meshes.iter().enumerate() {
        m.validate()
            .map_err(|e| crate::mesh::InvalidMesh(format!("frame {i}: {}", e.0)))?;
    }
    let times = keyframe_times(meshes.len(), frame_seconds)?;
    let mut b = new_builder();
    let mut gl_meshes = Vec::new();
    let mut nodes = Vec::new();
    let animated = meshes.len() > 1;
    for (i, m) in meshes.iter().enumerate() {
        let (attributes, ix) = b.mesh_attributes(m);
        gl_meshes.push(json!({
            "name": format!("unif_{i:04}"),
            "primitives": [{"attributes": attributes, "indices": ix, "material": 0, "mode": 4}],
        }));
        let s = if i == 0 { 1.0 } else { 0.0 };
        nodes.push(json!({
            "name": format!("frame_{i:04}"),
            "mesh": i,
            "scale": [s, s, s],
        }));
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "unif-gpu"},
        "scene": 0,
        "scenes": [{"name": "unif", "nodes": (0..meshes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": gl_meshes,
        "materials": [part_colour_material()],
    });
    if animated {
        let frames = meshes.len();
        let t = b.times(&times);
        let mut samplers = Vec::new();
        let mut channels = Vec::new();
        for node in 0..frames {
            let scales: Vec<[f32; 3]> = (0..frames)
                .map(|f| if f == node { [1.0; 3] } else { [0.0; 3] })
                .collect();
            let out = b.vec3s(&scales, None, false);
            samplers.push(json!({"input": t, "output": out, "interpolation": "STEP"}));
            channels.push(json!({
                "sampler": node,
                "target": {"node": node, "path": "scale"},
            }));
        }
        doc["animations"] = json!([{
            "name": "unif sequence",
            "samplers": samplers,
            "channels": channels,
        }]);
    }
    Ok(b.finish(doc))
}

/// Writes [`glb_bytes`] to a file.
pub fn write_glb(
    meshes: &[Mesh],
    frame_seconds: f32,
    path: &std::path::Path,
) -> Result<(), MeshError> {
    let bytes = glb_bytes(meshes, frame_seconds)?;
    std::fs::write(path, bytes).map_err(|e| MeshError::io(path, e))
}

/// A motion for [`rig_glb_bytes`]: poses on the rig's skeleton, one per
/// keyframe, `frame_seconds` apart.
#[derive(Debug, Clone, Copy)]
pub struct RigMotion<'a> {
    /// The animation's name in the file.
    pub name: &'a str,
    /// One pose per keyframe.
    pub poses: &'a [Pose],
    /// Seconds between keyframes.
    pub frame_seconds: f32,
}

/// A skinned GLB (see the module docs): nodes `0..J` are the joints (rest
/// transforms: no rotation, `translation = rest_j − rest_parent`), node `J`
/// holds the mesh and the skin; with `motion`, one animation with a
/// rotation channel per joint and the root's translation (LINEAR).
pub fn rig_glb_bytes(rig: &Rig, motion: Option<RigMotion<'_>>) -> Result<Vec<u8>, MeshError> {
    let mesh = &rig.mesh;
    if mesh.triangles.is_empty() {
        return Err(MeshError::Config("the rig's mesh is empty".into()));
    }
    mesh.validate()?;
    let skeleton = &rig.skeleton;
    let joint_count = skeleton.len();
    let rest = skeleton.rest_joints();
    let mut b = new_builder();
    let (mut attributes, ix) = b.mesh_attributes(mesh);
    let joints = b.push(
        bytemuck::cast_slice(&rig.joints),
        Some(ARRAY_BUFFER),
        json!({"componentType": UNSIGNED_SHORT, "count": rig.joints.len(), "type": "VEC4"}),
    );
    let weights = b.push(
        bytemuck::cast_slice(&rig.weights),
        Some(ARRAY_BUFFER),
        json!({"componentType": FLOAT, "count": rig.weights.len(), "type": "VEC4"}),
    );
    attributes["JOINTS_0"] = json!(joints);
    attributes["WEIGHTS_0"] = json!(weights);
    // Column-major inverse bind matrices: translate(−rest_j).
    let ibm: Vec<[f32; 16]> = rest
        .iter()
        .map(|&r| glam::Mat4::from_translation(-r).to_cols_array())
        .collect();
    let ibm = b.push(
        bytemuck::cast_slice(&ibm),
        None,
        json!({"componentType": FLOAT, "count": joint_count, "type": "MAT4"}),
    );
    let mut nodes: Vec<Value> = (0..joint_count)
        .map(|j| {
            let t = match skeleton.parent(j) {
                Some(p) => rest[j] - rest[p],
                None => rest[j],
            };
            let mut node = json!({"name": skeleton.names()[j], "translation": t.to_array()});
            let children = skeleton.children(j);
            if !children.is_empty() {
                node["children"] = json!(children);
            }
            node
        })
        .collect();
    nodes.push(json!({"name": "unif_avatar", "mesh": 0, "skin": 0}));
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "unif-gpu (rig)"},
        "scene": 0,
        "scenes": [{"name": "unif", "nodes": [0, joint_count]}],
        "nodes": nodes,
        "skins": [{
            "name": "unif_skeleton",
            "joints": (0..joint_count).collect::<Vec<_>>(),
            "inverseBindMatrices": ibm,
            "skeleton": 0,
        }],
        "meshes": [{
            "name": "unif_avatar",
            "primitives": [{"attributes": attributes, "indices": ix, "material": 0, "mode": 4}],
        }],
        "materials": [part_colour_material()],
    });
    if let Some(m) = motion {
        if m.poses.is_empty() {
            return Err(MeshError::Config("the motion has no frames".into()));
        }
        let times = keyframe_times(m.poses.len(), m.frame_seconds)?;
        for (f, p) in m.poses.iter().enumerate() {
            p.validate(joint_count)
                .map_err(|e| MeshError::Config(format!("motion frame {f}: {e}")))?;
        }
        let t = b.times(&times);
        let mut samplers = Vec::new();
        let mut channels = Vec::new();
        for j in 0..joint_count {
            let quats = continuous_rotations(m.poses.iter().map(|p| p.local_axis_angles[j]));
            let out = b.push(
                bytemuck::cast_slice(&quats),
                None,
                json!({"componentType": FLOAT, "count": quats.len(), "type": "VEC4"}),
            );
            channels.push(
                json!({"sampler": samplers.len(), "target": {"node": j, "path": "rotation"}}),
            );
            samplers.push(json!({"input": t, "output": out, "interpolation": "LINEAR"}));
        }
        let root: Vec<[f32; 3]> = m
            .poses
            .iter()
            .map(|p| (rest[0] + p.root_translation).to_array())
            .collect();
        let out = b.vec3s(&root, None, false);
        channels
            .push(json!({"sampler": samplers.len(), "target": {"node": 0, "path": "translation"}}));
        samplers.push(json!({"input": t, "output": out, "interpolation": "LINEAR"}));
        doc["animations"] = json!([{"name": m.name, "samplers": samplers, "channels": channels}]);
    }
    Ok(b.finish(doc))
}

/// Unit quaternions (x, y, z, w) of axis-angle rotations, each on the same
/// side as the previous one so that interpolation takes the short way.
fn continuous_rotations(axis_angles: impl Iterator<Item = Vec3>) -> Vec<[f32; 4]> {
    let mut prev = Quat::IDENTITY;
    axis_angles
        .map(|aa| {
            let mut q = Quat::from_scaled_axis(aa);
            if q.dot(prev) < 0.0 {
                q = -q;
            }
            prev = q;
            q.to_array()
        })
        .collect()
}

/// Writes [`rig_glb_bytes`] to a file.
pub fn write_rig_glb(
    rig: &Rig,
    motion: Option<RigMotion<'_>>,
    path: &std::path::Path,
) -> Result<(), MeshError> {
    let bytes = rig_glb_bytes(rig, motion)?;
    std::fs::write(path, bytes).map_err(|e| MeshError::io(path, e))
}
