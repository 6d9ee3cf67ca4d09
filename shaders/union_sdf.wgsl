// The UNIF union SDF for one pose, in two passes. Mirrors
// `unif_core::model::PosedModel::evaluate`: world point x → part-local
// p = R_nᵀ(x − t_n) → APS x̄ (Competing Parts weights) → grouped
// MLP_n(x̄, z_n) = f_n → F = Σ softmax(−k f)·f, label = argmin f. Units:
// metres. Host structs: `crates/unif-gpu/src/layout.rs`.
//
// Pass 1 (`part_sdf`) is written the way GPU MLP inference is: one workgroup
// evaluates one part at a block of BLOCK points (one point per invocation),
// so the part — and every weight address — is the same across the workgroup.
// Each layer is a [BLOCK × in] · [in × out] product. The part's weights
// come from one of two places, fixed when the pipeline is made
// (`WEIGHTS_FROM_TEXTURE`, `unif_gpu::WeightSource`): staged tile by tile
// (rows of the layer) in workgroup memory — the GPU way — or read straight
// from a texture holding the same packed vec4s — the fast way on CPU
// rasterisers (lavapipe), whose workgroup and storage loads go lane by lane
// while a texel fetch is vector loads. Each invocation keeps a register tile
// of 4 points × 8 outputs while it runs down the rows, four inputs (one vec4)
// at a time. Pass 2 (`soft_union`) combines the parts per point.
//
// Host packing (`wgsl_field::pack_weights`): every layer's outputs are padded
// with zero columns to a multiple of 16 and its input rows to the layout of
// the activation vector (vec4 chunks: the previous layer's padded outputs,
// and for a skip layer the network input appended at a chunk boundary), with
// zero rows for the padding; so every sum runs over the same products in the
// same order as the reference, plus exact zeros.

// Limits and layout constants come from Rust, prepended by
// `unif_gpu::layout::wgsl_prelude` (defined once there and in
// `unif_core::limits`): MAX_GROUPS (APS groups per part), BLOCK (points per
// workgroup of `part_sdf`: 64 invocations, four points each), MAX_IN4 and
// MAX_OUT4 (vec4 chunks of a layer's input and output), TILE_VEC4 (vec4s of
// staged weights, 8 KiB of workgroup memory), SKIPPED (the value written for
// parts a job list skipped, never read by the union) and NO_POINT (a padding
// job of a block: evaluated, so that every invocation reaches the barriers,
// but not written).
// Below this angle (radians) Rodrigues uses the first-order series, as in
// `unif_core::rotation::rodrigues`.
const SMALL_ANGLE: f32 = 1e-6;

struct Params {
    point_count: u32,
    // Blocks of `part_sdf` (workgroups with work).
    block_count: u32,
    part_count: u32,
    latent_dim: u32,
    layer_count: u32,
    // Row length of the 2-D dispatch grid: workgroups for `part_sdf`,
    // invocations for `soft_union`.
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

// One grouped linear layer, packed (see the header): part n's weights are
// `in4·4` rows of `out4` vec4s at `weight_offset + n·in4·4·out4`, its biases
// `out4` vec4s at `bias_offset + n·out4` (offsets in vec4s).
struct Layer {
    in4: u32,
    out4: u32,
    weight_offset: u32,
    bias_offset: u32,
    // 1 when the layer's input is cat(h, input)/√2; then in4 = (previous
    // out4) + (input chunks).
    skip: u32,
    // 1 when Softplus(β) follows the layer.
    activation: u32,
    // Input chunks (4 rows each) staged per tile: tile4·4·out4 ≤ TILE_VEC4.
    tile4: u32,
    _pad0: u32,
}

struct PointResult {
    sdf: f32,
    label: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> part_poses: array<PartPose>;
@group(0) @binding(2) var<storage, read> layers: array<Layer>;
@group(0) @binding(3) var<storage, read> weights: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> latents: array<f32>;
@group(0) @binding(5) var<storage, read> points: array<vec4<f32>>;
// Point index of each job, BLOCK per block; NO_POINT pads a part's last block.
@group(0) @binding(6) var<storage, read> jobs: array<u32>;
// The part of each block.
@group(0) @binding(10) var<storage, read> block_parts: array<u32>;
// The packed weights again, as Rgba32Float texels: vec4 i at
// (i mod 2^WEIGHT_TEX_SHIFT, i >> WEIGHT_TEX_SHIFT). Read when
// WEIGHTS_FROM_TEXTURE; bound either way.
@group(0) @binding(11) var weight_tex: texture_2d<f32>;

// true: the weights are read from `weight_tex`; false: staged in `w_tile`.
override WEIGHTS_FROM_TEXTURE: bool = false;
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

// Softplus(β) = (max(βx, 0) + ln(1 + e^(−|βx|)))/β, and x itself where
// βx > 20, as `unif_core::mlp::softplus` (whose other branch, βx < −20,
// differs from this by < 1e-9 relative). Without that branch βx overflows
// to ∞ for |x| > 3.4e38/β, and the next layer's products make NaN.
fn softplus4(x: vec4<f32>, beta: f32) -> vec4<f32> {
    let bx = beta * x;
    let e = exp(-abs(bx));
    // ln(1 + e), accurate for small e (Goldberg's trick; WGSL has no log1p).
    let u = vec4<f32>(1.0) + e;
    let l = select(log(u) * e / (u - vec4<f32>(1.0)), e, u == vec4<f32>(1.0));
    return select((max(bx, vec4<f32>(0.0)) + l) / beta, x, bx > vec4<f32>(20.0));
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

var<workgroup> w_tile: array<vec4<f32>, TILE_VEC4>;

// Vec4 `r` of the current tile, whose first vec4 is `src` of `weights`.
fn tile_weight(src: u32, r: u32) -> vec4<f32> {
    if WEIGHTS_FROM_TEXTURE {
        return texel(src + r);
    }
    return w_tile[r];
}

// Vec4 `i` of `weights`, not staged (biases).
fn weight_vec4(i: u32) -> vec4<f32> {
    if WEIGHTS_FROM_TEXTURE {
        return texel(i);
    }
    return weights[i];
}

// Vec4 `i` of the packed weights, from the texture.
fn texel(i: u32) -> vec4<f32> {
    let mask = (1u << WEIGHT_TEX_SHIFT) - 1u;
    return textureLoad(weight_tex, vec2<u32>(i & mask, i >> WEIGHT_TEX_SHIFT), 0);
}

fn block_index(wid: vec3<u32>) -> u32 {
    return wid.x + wid.y * params.dispatch_row;
}

// One block: part n (the same for the whole workgroup) at BLOCK points, four
// per invocation (points lid, lid + 64, lid + 128, lid + 192 of the block).
// Activations are kept per chunk and point: h[4·k + q] is chunk k of the
// invocation's q-th point.
@compute @workgroup_size(64)
fn part_sdf(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let block = block_index(wid);
    // Uniform: every invocation of the workgroup leaves here or none does.
    if block >= params.block_count {
        return;
    }
    let part = block_parts[block];
    let pose = part_poses[part];
    let rot = mat3x3<f32>(pose.rot_x.xyz, pose.rot_y.xyz, pose.rot_z.xyz);
    let latent = params.latent_dim;
    let input_dim = 3u + latent;
    let input4 = (input_dim + 3u) / 4u;
    // The network input cat(x̄, z_n) in vec4 chunks, zero-padded.
    var input: array<vec4<f32>, 4 * MAX_OUT4>;
    var h: array<vec4<f32>, 4 * MAX_IN4>;
    var jobs_q: array<u32, 4>;
    for (var q = 0u; q < 4u; q++) {
        let job = jobs[block * BLOCK + q * 64u + lid];
        jobs_q[q] = job;
        let point = select(job, 0u, job == NO_POINT);
        let p = transpose(rot) * (points[point].xyz - pose.translation.xyz);
        let xbar = aps(part, p);
        for (var k = 0u; k < input4; k++) {
            var c = vec4<f32>(0.0);
            for (var e = 0u; e < 4u; e++) {
                let i = 4u * k + e;
                if i < 3u {
                    c[e] = xbar[i];
                } else if i < input_dim {
                    c[e] = latents[part * latent + i - 3u];
                }
            }
            input[4u * k + q] = c;
            h[4u * k + q] = c;
        }
    }
    var y: array<vec4<f32>, 4 * MAX_OUT4>;
    let beta = params.softplus_beta;
    let inv_sqrt2 = 0.70710678118654752;
    var prev4 = input4;
    for (var l = 0u; l < params.layer_count; l++) {
        let layer = layers[l];
        let in4 = layer.in4;
        let out4 = layer.out4;
        if layer.skip != 0u {
            for (var k = 0u; k < 4u * prev4; k++) {
                h[k] = h[k] * inv_sqrt2;
            }
            for (var k = 0u; k < 4u * input4; k++) {
                h[4u * prev4 + k] = input[k] * inv_sqrt2;
            }
        }
        let w0 = layer.weight_offset + part * in4 * 4u * out4;
        let b0 = layer.bias_offset + part * out4;
        // With the weights in a texture nothing is staged, so the whole layer
        // is one tile: the accumulators go through `y` once per layer.
        let tile4 = select(layer.tile4, in4, WEIGHTS_FROM_TEXTURE);
        for (var t = 0u; t < in4; t += tile4) {
            let rows4 = min(tile4, in4 - t);
            let count = rows4 * 4u * out4;
            let src = w0 + t * 4u * out4;
            if !WEIGHTS_FROM_TEXTURE {
                workgroupBarrier();
                for (var k = lid; k < count; k += 64u) {
                    w_tile[k] = weights[src + k];
                }
                workgroupBarrier();
            }
            // Register tile: 4 points × outputs 4j..4j+8 over the tile's
            // rows, in order; each weight loaded serves four points.
            for (var j = 0u; j < out4; j += 2u) {
                // The first tile starts from the biases, later ones from
                // the sums so far (the reference's order: bias, then rows).
                var a00: vec4<f32>;
                var a01: vec4<f32>;
                var a10: vec4<f32>;
                var a11: vec4<f32>;
                var a20: vec4<f32>;
                var a21: vec4<f32>;
                var a30: vec4<f32>;
                var a31: vec4<f32>;
                if t == 0u {
                    let ba = weight_vec4(b0 + j);
                    let bb = weight_vec4(b0 + j + 1u);
                    a00 = ba;
                    a10 = ba;
                    a20 = ba;
                    a30 = ba;
                    a01 = bb;
                    a11 = bb;
                    a21 = bb;
                    a31 = bb;
                } else {
                    a00 = y[4u * j + 0u];
                    a01 = y[4u * (j + 1u) + 0u];
                    a10 = y[4u * j + 1u];
                    a11 = y[4u * (j + 1u) + 1u];
                    a20 = y[4u * j + 2u];
                    a21 = y[4u * (j + 1u) + 2u];
                    a30 = y[4u * j + 3u];
                    a31 = y[4u * (j + 1u) + 3u];
                }
                var wa: vec4<f32>;
                var wb: vec4<f32>;
                for (var c = 0u; c < rows4; c++) {
                    let h0 = h[4u * (t + c) + 0u];
                    let h1 = h[4u * (t + c) + 1u];
                    let h2 = h[4u * (t + c) + 2u];
                    let h3 = h[4u * (t + c) + 3u];
                    var r = 4u * c * out4 + j;
                    wa = tile_weight(src, r);
                    wb = tile_weight(src, r + 1u);
                    a00 = a00 + h0.x * wa;
                    a01 = a01 + h0.x * wb;
                    a10 = a10 + h1.x * wa;
                    a11 = a11 + h1.x * wb;
                    a20 = a20 + h2.x * wa;
                    a21 = a21 + h2.x * wb;
                    a30 = a30 + h3.x * wa;
                    a31 = a31 + h3.x * wb;
                    r += out4;
                    wa = tile_weight(src, r);
                    wb = tile_weight(src, r + 1u);
                    a00 = a00 + h0.y * wa;
                    a01 = a01 + h0.y * wb;
                    a10 = a10 + h1.y * wa;
                    a11 = a11 + h1.y * wb;
                    a20 = a20 + h2.y * wa;
                    a21 = a21 + h2.y * wb;
                    a30 = a30 + h3.y * wa;
                    a31 = a31 + h3.y * wb;
                    r += out4;
                    wa = tile_weight(src, r);
                    wb = tile_weight(src, r + 1u);
                    a00 = a00 + h0.z * wa;
                    a01 = a01 + h0.z * wb;
                    a10 = a10 + h1.z * wa;
                    a11 = a11 + h1.z * wb;
                    a20 = a20 + h2.z * wa;
                    a21 = a21 + h2.z * wb;
                    a30 = a30 + h3.z * wa;
                    a31 = a31 + h3.z * wb;
                    r += out4;
                    wa = tile_weight(src, r);
                    wb = tile_weight(src, r + 1u);
                    a00 = a00 + h0.w * wa;
                    a01 = a01 + h0.w * wb;
                    a10 = a10 + h1.w * wa;
                    a11 = a11 + h1.w * wb;
                    a20 = a20 + h2.w * wa;
                    a21 = a21 + h2.w * wb;
                    a30 = a30 + h3.w * wa;
                    a31 = a31 + h3.w * wb;
                    r += out4;
                }
                y[4u * j + 0u] = a00;
                y[4u * (j + 1u) + 0u] = a01;
                y[4u * j + 1u] = a10;
                y[4u * (j + 1u) + 1u] = a11;
                y[4u * j + 2u] = a20;
                y[4u * (j + 1u) + 2u] = a21;
                y[4u * j + 3u] = a30;
                y[4u * (j + 1u) + 3u] = a31;
            }
        }
        if layer.activation != 0u {
            for (var k = 0u; k < 4u * out4; k++) {
                h[k] = softplus4(y[k], beta);
            }
        } else {
            for (var k = 0u; k < 4u * out4; k++) {
                h[k] = y[k];
            }
        }
        prev4 = out4;
    }
    for (var q = 0u; q < 4u; q++) {
        let job = jobs_q[q];
        if job != NO_POINT {
            part_values[job * params.part_count + part] = h[q].x;
        }
    }
}

fn job_index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * params.dispatch_row;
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
