//! What the page says about itself: a JSON record written into the hidden
//! `#status` element whenever it changes, so that a test (or a script)
//! reads the state as text (no pixels needed for state). Visitors do not
//! see it: the page's header says in words which path runs.

use serde::Serialize;

use unif_mesh::FieldPath;

/// The page's state. Rectangles are in egui points (CSS pixels of the
/// canvas, origin at its top-left).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Status {
    /// "starting", "meshing", "ready" or "error".
    pub phase: String,
    /// The field that meshes, once chosen (`"gpu"` or `"cpu"` in the JSON).
    pub path: Option<FieldPath>,
    /// How egui draws: "WebGPU" or "WebGL2" (natively: the wgpu backend).
    pub renderer: String,
    /// The adapter's own description.
    pub adapter: String,
    /// The model shown: the embedded demo or a dropped file's name.
    pub model: String,
    /// Finest meshing resolution, cells along the body box's longest axis.
    pub resolution: u32,
    /// Meshes finished since the page loaded.
    pub meshes: u32,
    /// Triangles of the last mesh.
    pub triangles: usize,
    /// Wall time of the last mesh, milliseconds.
    pub last_mesh_ms: f32,
    /// From the page's start (navigation) to the first mesh, milliseconds.
    pub first_mesh_at_ms: Option<f64>,
    /// Pose edits made with the sliders.
    pub slider_edits: u32,
    /// Whether the motion is playing.
    pub playing: bool,
    /// The X, Y and Z sliders of the selected joint (−180° at the left
    /// end, +180° at the right): [left, top, width, height].
    pub slider_rects: [Option<[f32; 4]>; 3],
    /// The Play/Pause button: [left, top, width, height].
    pub play_rect: Option<[f32; 4]>,
    /// Motion frames shown since the page loaded.
    pub motion_frames: u32,
    /// The 3-D view: [left, top, width, height].
    pub view_rect: Option<[f32; 4]>,
    /// The last error shown, if any.
    pub error: Option<String>,
    /// Notes (e.g. why WebGPU was not used).
    pub notes: Vec<String>,
}

impl Status {
    /// The status as one JSON object (the browser test reads it).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("the status serialises")
    }
}

/// Milliseconds since the page's navigation started (0 natively).
pub fn page_time_ms() -> f64 {
    #[cfg(target_arch = "wasm32")]
    {
        web_sys::window()
            .and_then(|w| w.performance())
            .map_or(0.0, |p| p.now())
    }
    #[cfg(not(target_arch = "wasm32"))]
    {
        0.0
    }
}

/// Writes `text` into the element with id `id` (a no-op natively).
pub fn write_element(id: &str, text: &str) {
    #[cfg(target_arch = "wasm32")]
    if let Some(el) = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id(id))
    {
        el.set_text_content(Some(text));
    }
    #[cfg(not(target_arch = "wasm32"))]
    let _ = (id, text);
}
