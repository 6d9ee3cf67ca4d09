// Shaded, part-coloured mesh for headless pictures. Vertex colours are
// linear RGB; the target is an sRGB texture. Lighting: ambient, one key
// light (direction towards the light, world frame), a weak fill from the
// opposite side and a Blinn-Phong highlight; back faces are lit as front.

struct Camera {
    view_proj: mat4x4<f32>,
    // Camera position (world, metres).
    eye: vec4<f32>,
    // Direction towards the key light (world, unit).
    light: vec4<f32>,
}

@group(0) @binding(0) var<uniform> camera: Camera;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec3<f32>,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) colour: vec3<f32>,
    @location(2) world: vec3<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = camera.view_proj * vec4<f32>(v.position, 1.0);
    out.normal = v.normal;
    out.colour = v.colour;
    out.world = v.position;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    var n = normalize(in.normal);
    let view = normalize(camera.eye.xyz - in.world);
    if dot(n, view) < 0.0 {
        n = -n;
    }
    let l = normalize(camera.light.xyz);
    let key = max(dot(n, l), 0.0);
    let fill = 0.3 * max(dot(n, -l), 0.0);
    let half_vec = normalize(l + view);
    let spec = 0.12 * pow(max(dot(n, half_vec), 0.0), 40.0);
    let c = in.colour * (0.22 + 0.7 * key + fill) + vec3<f32>(spec);
    return vec4<f32>(c, 1.0);
}
