//! Binary glTF 2.0 (GLB) written by hand: one mesh node per frame with
//! positions, normals and per-vertex part colours (`COLOR_0`, linear RGB).
//! A sequence of frames becomes an animation in which node i has scale 1
//! during frame i and 0 otherwise (STEP keyframes), which Blender imports
//! as a flip-book.

use serde_json::{Value, json};

use crate::GpuError;
use crate::mesh::Mesh;
use crate::palette::part_colour_linear;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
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
}

/// A GLB of one mesh (`meshes.len() == 1`) or of an animation whose frames
/// last `frame_seconds` each.
pub fn glb_bytes(meshes: &[Mesh], frame_seconds: f32) -> Result<Vec<u8>, GpuError> {
    if meshes.is_empty() {
        return Err(GpuError::Config("no meshes to export".into()));
    }
    if let Some(i) = meshes.iter().position(|m| m.triangles.is_empty()) {
        return Err(GpuError::Config(format!("frame {i} has an empty mesh")));
    }
    if !(frame_seconds.is_finite() && frame_seconds > 0.0) {
        return Err(GpuError::Config(format!(
            "frame duration must be > 0 s, got {frame_seconds}"
        )));
    }
    let mut b = Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let mut gl_meshes = Vec::new();
    let mut nodes = Vec::new();
    let animated = meshes.len() > 1;
    for (i, m) in meshes.iter().enumerate() {
        let pos: Vec<[f32; 3]> = m.positions.iter().map(|p| p.to_array()).collect();
        let nrm: Vec<[f32; 3]> = m.vertex_normals().iter().map(|n| n.to_array()).collect();
        let col: Vec<[f32; 3]> = m.labels.iter().map(|&l| part_colour_linear(l)).collect();
        let idx: Vec<u32> = m.triangles.iter().flatten().copied().collect();
        let p = b.vec3s(&pos, Some(ARRAY_BUFFER), true);
        let n = b.vec3s(&nrm, Some(ARRAY_BUFFER), false);
        let c = b.vec3s(&col, Some(ARRAY_BUFFER), false);
        let ix = b.push(
            bytemuck::cast_slice(&idx),
            Some(ELEMENT_ARRAY_BUFFER),
            json!({"componentType": UNSIGNED_INT, "count": idx.len(), "type": "SCALAR"}),
        );
        gl_meshes.push(json!({
            "name": format!("unif_{i:04}"),
            "primitives": [{
                "attributes": {"POSITION": p, "NORMAL": n, "COLOR_0": c},
                "indices": ix,
                "material": 0,
                "mode": 4,
            }],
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
        "materials": [{
            "name": "part colours (vertex COLOR_0)",
            "pbrMetallicRoughness": {
                "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.8,
            },
            "doubleSided": false,
        }],
    });
    if animated {
        let frames = meshes.len();
        let times: Vec<f32> = (0..frames).map(|i| i as f32 * frame_seconds).collect();
        let t = b.push(
            bytemuck::cast_slice(&times),
            None,
            json!({
                "componentType": FLOAT, "count": frames, "type": "SCALAR",
                "min": [0.0], "max": [times[frames - 1]],
            }),
        );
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
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    doc["buffers"] = json!([{"byteLength": b.bin.len()}]);
    doc["bufferViews"] = json!(b.views);
    doc["accessors"] = json!(b.accessors);
    let mut text = serde_json::to_vec(&doc).expect("JSON values serialise");
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() + 8 + b.bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(&(b.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b.bin);
    Ok(out)
}

/// Writes [`glb_bytes`] to a file.
pub fn write_glb(
    meshes: &[Mesh],
    frame_seconds: f32,
    path: &std::path::Path,
) -> Result<(), GpuError> {
    crate::export::write_file(path, &glb_bytes(meshes, frame_seconds)?)
}
