// The UNIF union SDF for one pose, evaluated per (point, part) job and then
// soft-unioned per point. Mirrors `unif_core::model::PosedModel::evaluate`:
// world point x → part-local p = R_nᵀ(x − t_n) → APS x̄ (Competing Parts
// weights) → grouped MLP_n(x̄, z_n) = f_n → F = Σ softmax(−k f)·f, label =
// argmin f. Units: metres. Host structs: `crates/unif-gpu/src/layout.rs`.

const MAX_GROUPS: u32 = 8u;
// Widest activation (hidden width, or skip concatenation) a layer may have.
const MAX_WIDTH: u32 = 128u;
// Below this angle (radians) Rodrigues uses the first-order series, as in
// `unif_core::rotation::rodrigues`.
const SMALL_ANGLE: f32 = 1e-6;
// Value written for parts that a job list skipped (never read by the union).
const SKIPPED: f32 = 3.0e38;

struct Params {
    point_count: u32,
    job_count: u32,
    part_count: u32,
    latent_dim: u32,
    layer_count: u32,
    // Row length (in invocations) of the 2-D dispatch grid.
    dispatch_row: u32,
    union_k: f32,
    softplus_beta: f32,
}

// One APS group in its part's local frame; `.w` lanes carry the Competing
// Parts parameters: s.w = α_nm, c.w = β_nm, n.w = α_mn, phi.w = β_mn.
struct Group {
    s: vec4<f32>,
    c: vec4<f32>,
    n: vec4<f32>,
    phi: vec4<f32>,
}

// World-from-part frame (columns of R_n, t_n) and the part's APS groups.
struct PartPose {
    rot_x: vec4<f32>,
    rot_y: vec4<f32>,
    rot_z: vec4<f32>,
    translation: vec4<f32>,
    group_count: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    groups: array<Group, MAX_GROUPS>,
}

// One grouped linear layer: weights at `weight_offset + part·in·out + i·out + o`,
// biases at `bias_offset + part·out + o` in `weights`.
struct Layer {
    in_dim: u32,
    out_dim: u32,
    weight_offset: u32,
    bias_offset: u32,
    // 1 when the layer's input is cat(h, input)/√2.
    skip: u32,
    // 1 when Softplus(β) follows the layer.
    activation: u32,
    _pad0: u32,
    _pad1: u32,
}

struct PointResult {
    sdf: f32,
    label: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> part_poses: array<PartPose>;
@group(0) @binding(2) var<storage, read> layers: array<Layer>;
@group(0) @binding(3) var<storage, read> weights: array<f32>;
@group(0) @binding(4) var<storage, read> latents: array<f32>;
@group(0) @binding(5) var<storage, read> points: array<vec4<f32>>;
// (point << 5) | part
@group(0) @binding(6) var<storage, read> jobs: array<u32>;
// [point][part]
@group(0) @binding(7) var<storage, read_write> part_values: array<f32>;
// bit n set: part n was evaluated at this point
@group(0) @binding(8) var<storage, read> masks: array<u32>;
@group(0) @binding(9) var<storage, read_write> results: array<PointResult>;

fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        return 1.0 / (1.0 + exp(-x));
    }
    let e = exp(x);
    return e / (1.0 + e);
}

// ln(1 + x), accurate for small x (Goldberg's trick; WGSL has no log1p).
fn log1p(x: f32) -> f32 {
    let u = 1.0 + x;
    if u == 1.0 {
        return x;
    }
    return log(u) * x / (u - 1.0);
}

// Softplus(β) with the branches of `unif_core::mlp::softplus`.
fn softplus(x: f32, beta: f32) -> f32 {
    let bx = beta * x;
    if bx > 20.0 {
        return x;
    }
    if bx < -20.0 {
        return exp(bx) / beta;
    }
    return log1p(exp(bx)) / beta;
}

// Rot(aa)·v by Rodrigues' formula (radians).
fn rotate(aa: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    let angle = length(aa);
    if angle < SMALL_ANGLE {
        return v + cross(aa, v);
    }
    let k = aa / angle;
    let c = cos(angle);
    let s = sin(angle);
    return v * c + cross(k, v) * s + k * (dot(k, v) * (1.0 - c));
}

// APS: x̄ = p + Σ_g [Rot(−w φ)(p − C) + C − p], w the neighbour's weight.
fn aps(part: u32, p: vec3<f32>) -> vec3<f32> {
    var x = p;
    let count = part_poses[part].group_count;
    for (var gi = 0u; gi < count; gi++) {
        let g = part_poses[part].groups[gi];
        let s = g.s.xyz;
        let c = g.c.xyz;
        let n = g.n.xyz;
        let ls = length(s - c);
        let ln = length(n - c);
        let q = s + (n - s) * (ls / (ls + ln));
        let qs = s - q;
        let qn = n - q;
        let rho_s = dot(p - q, qs / dot(qs, qs));
        let rho_n = dot(p - q, qn / dot(qn, qn));
        let logit = (g.n.w * rho_n + g.phi.w) - (g.s.w * rho_s + g.c.w);
        let w = sigmoid(logit);
        let v = rotate(g.phi.xyz * (-w), p - c);
        x += v + c - p;
    }
    return x;
}

// f_n of the grouped MLP at input cat(x̄, z_n).
fn part_mlp(part: u32, xbar: vec3<f32>) -> f32 {
    var input: array<f32, MAX_WIDTH>;
    var h: array<f32, MAX_WIDTH>;
    var y: array<f32, MAX_WIDTH>;
    let latent = params.latent_dim;
    input[0] = xbar.x;
    input[1] = xbar.y;
    input[2] = xbar.z;
    for (var i = 0u; i < latent; i++) {
        input[3u + i] = latents[part * latent + i];
    }
    let input_dim = 3u + latent;
    for (var i = 0u; i < input_dim; i++) {
        h[i] = input[i];
    }
    let beta = params.softplus_beta;
    let inv_sqrt2 = 0.70710678118654752;
    for (var l = 0u; l < params.layer_count; l++) {
        let layer = layers[l];
        if layer.skip != 0u {
            let prev = layer.in_dim - input_dim;
            for (var i = 0u; i < input_dim; i++) {
                h[prev + i] = input[i];
            }
            for (var i = 0u; i < layer.in_dim; i++) {
                h[i] = h[i] * inv_sqrt2;
            }
        }
        let in_dim = layer.in_dim;
        let out_dim = layer.out_dim;
        let w0 = layer.weight_offset + part * in_dim * out_dim;
        let b0 = layer.bias_offset + part * out_dim;
        for (var o = 0u; o < out_dim; o++) {
            y[o] = weights[b0 + o];
        }
        for (var i = 0u; i < in_dim; i++) {
            let hi = h[i];
            let row = w0 + i * out_dim;
            for (var o = 0u; o < out_dim; o++) {
                y[o] += hi * weights[row + o];
            }
        }
        for (var o = 0u; o < out_dim; o++) {
            if layer.activation != 0u {
                h[o] = softplus(y[o], beta);
            } else {
                h[o] = y[o];
            }
        }
    }
    return h[0];
}

fn job_index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * params.dispatch_row;
}

// One (point, part) job: f_n at the point.
@compute @workgroup_size(64)
fn part_sdf(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = job_index(gid);
    if j >= params.job_count {
        return;
    }
    let job = jobs[j];
    let point = job >> 5u;
    let part = job & 31u;
    let pose = part_poses[part];
    let rot = mat3x3<f32>(pose.rot_x.xyz, pose.rot_y.xyz, pose.rot_z.xyz);
    let p = transpose(rot) * (points[point].xyz - pose.translation.xyz);
    let xbar = aps(part, p);
    part_values[point * params.part_count + part] = part_mlp(part, xbar);
}

// Soft union over the parts set in the point's mask, and the argmin label
// (first minimum, as `unif_core::union::soft_union`).
@compute @workgroup_size(64)
fn soft_union(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = job_index(gid);
    if i >= params.point_count {
        return;
    }
    let mask = masks[i];
    let base = i * params.part_count;
    var min_value = SKIPPED;
    var label = 0u;
    for (var n = 0u; n < params.part_count; n++) {
        if (mask & (1u << n)) != 0u {
            let f = part_values[base + n];
            if f < min_value {
                min_value = f;
                label = n;
            }
        }
    }
    let k = params.union_k;
    var total = 0.0;
    var weighted = 0.0;
    for (var n = 0u; n < params.part_count; n++) {
        if (mask & (1u << n)) != 0u {
            let f = part_values[base + n];
            let s = exp(-k * (f - min_value));
            total += s;
            weighted += s * f;
        }
    }
    results[i] = PointResult(weighted / total, label);
}
