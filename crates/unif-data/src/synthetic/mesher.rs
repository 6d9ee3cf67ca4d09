//! Naive surface nets: a watertight triangle mesh of the zero level set of
//! an SDF sampled on a regular grid (metres; faces counter-clockwise seen
//! from outside, i.e. from where the SDF is positive).

use glam::Vec3;
use rayon::prelude::*;

use unif_mesh::Mesh;

/// Meshes `{ f = 0 }` inside the box `[lo, hi]` with cells of `cell` metres.
/// `f` must be positive on the box's boundary for the mesh to be closed.
pub fn surface_nets(f: &(dyn Fn(Vec3) -> f32 + Sync), lo: Vec3, hi: Vec3, cell: f32) -> Mesh {
    let dims = ((hi - lo) / cell).ceil().as_uvec3() + 1; // grid points
    let (nx, ny, nz) = (dims.x as usize, dims.y as usize, dims.z as usize);
    let at = |i: usize, j: usize, k: usize| lo + Vec3::new(i as f32, j as f32, k as f32) * cell;
    let values: Vec<f32> = (0..nx * ny * nz)
        .into_par_iter()
        .map(|idx| {
            let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
            f(at(i, j, k))
        })
        .collect();
    let v = |i: usize, j: usize, k: usize| values[(k * ny + j) * nx + i];
    // One vertex per cell with a sign change: mean of edge crossings,
    // then one projection step onto the surface.
    let (cx, cy, cz) = (nx - 1, ny - 1, nz - 1);
    let cell_vertex: Vec<Option<Vec3>> = (0..cx * cy * cz)
        .into_par_iter()
        .map(|idx| {
            let (i, j, k) = (idx % cx, (idx / cx) % cy, idx / (cx * cy));
            let mut corners = [0f32; 8];
            for c in 0..8 {
                corners[c] = v(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
            }
            let inside = corners.iter().filter(|&&x| x < 0.0).count();
            if inside == 0 || inside == 8 {
                return None;
            }
            let mut sum = Vec3::ZERO;
            let mut n = 0.0;
            for c in 0..8 {
                for axis in 0..3 {
                    let d = 1 << axis;
                    if c & d != 0 {
                        continue;
                    }
                    let (a, b) = (corners[c], corners[c | d]);
                    if (a < 0.0) != (b < 0.0) {
                        let t = a / (a - b);
                        let pa =
                            Vec3::new((c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32);
                        let mut pb = pa;
                        pb[axis] += 1.0;
                        sum += pa + (pb - pa) * t;
                        n += 1.0;
                    }
                }
            }
            let mut p = at(i, j, k) + sum / n * cell;
            // Newton step towards the zero set (central differences).
            let e = cell * 0.25;
            let g = Vec3::new(
                f(p + Vec3::X * e) - f(p - Vec3::X * e),
                f(p + Vec3::Y * e) - f(p - Vec3::Y * e),
                f(p + Vec3::Z * e) - f(p - Vec3::Z * e),
            ) / (2.0 * e);
            if g.length_squared() > 1e-6 {
                let step = g * (f(p) / g.length_squared());
                if step.length() < cell {
                    p -= step;
                }
            }
            Some(p)
        })
        .collect();
    let mut index = vec![u32::MAX; cell_vertex.len()];
    let mut vertices = Vec::new();
    for (c, p) in cell_vertex.iter().enumerate() {
        if let Some(p) = p {
            index[c] = vertices.len() as u32;
            vertices.push(*p);
        }
    }
    let cid = |i: usize, j: usize, k: usize| (k * cy + j) * cx + i;
    let mut faces = Vec::new();
    // Each grid edge with a sign change gets a quad of the 4 cells around it.
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let a = v(i, j, k);
                for axis in 0..3 {
                    let (ii, jj, kk) = match axis {
                        0 => (i + 1, j, k),
                        1 => (i, j + 1, k),
                        _ => (i, j, k + 1),
                    };
                    if ii >= nx || jj >= ny || kk >= nz {
                        continue;
                    }
                    let b = v(ii, jj, kk);
                    if (a < 0.0) == (b < 0.0) {
                        continue;
                    }
                    // The two other axes; the 4 cells share this edge.
                    let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                    let base = [i as i64, j as i64, k as i64];
                    let mut quad = [0u32; 4];
                    let mut ok = true;
                    for (q, (du, dw)) in
                        [(-1, -1), (0, -1), (0, 0), (-1, 0)].into_iter().enumerate()
                    {
                        let mut c = base;
                        c[u] += du;
                        c[w] += dw;
                        if c.iter().any(|&x| x < 0)
                            || c[0] as usize >= cx
                            || c[1] as usize >= cy
                            || c[2] as usize >= cz
                        {
                            ok = false;
                            break;
                        }
                        let id = index[cid(c[0] as usize, c[1] as usize, c[2] as usize)];
                        if id == u32::MAX {
                            ok = false;
                            break;
                        }
                        quad[q] = id;
                    }
                    if !ok {
                        continue;
                    }
                    // The cells go anticlockwise around +axis (u × w = axis),
                    // so the quad faces +axis. Outward is from inside
                    // (negative) to outside along the edge: +axis when the
                    // edge's low end is inside, else reverse. Decided from
                    // the sign change alone, never from the projected
                    // vertices (a distorted quad's geometric normal can
                    // point the other way, which flips it against its
                    // neighbours).
                    let low_end_inside = a < 0.0; // as in the sign test above
                    if !low_end_inside {
                        quad.reverse();
                    }
                    // Split along the shorter diagonal.
                    let [q0, q1, q2, q3] = quad;
                    let d02 = (vertices[q0 as usize] - vertices[q2 as usize]).length_squared();
                    let d13 = (vertices[q1 as usize] - vertices[q3 as usize]).length_squared();
                    if d02 <= d13 {
                        faces.push([q0, q1, q2]);
                        faces.push([q0, q2, q3]);
                    } else {
                        faces.push([q0, q1, q3]);
                        faces.push([q1, q2, q3]);
                    }
                }
            }
        }
    }
    Mesh::new(vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn sphere_mesh_is_closed_outward_and_on_the_surface() {
        let r = 0.3;
        let f = move |p: Vec3| p.length() - r;
        let m = surface_nets(&f, Vec3::splat(-0.4), Vec3::splat(0.4), 0.02);
        assert!(m.validate().is_ok());
        for v in &m.positions {
            assert!((v.length() - r).abs() < 0.002, "{}", v.length());
        }
        // Area close to 4πr².
        let area = 4.0 * std::f64::consts::PI * f64::from(r * r);
        assert!(
            (m.area() - area).abs() / area < 0.02,
            "{} vs {area}",
            m.area()
        );
        // Watertight: every edge is shared by exactly two faces, in opposite directions.
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for f in &m.triangles {
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
            }
        }
        assert!(
            edges.values().all(|&c| c == 0),
            "an edge is not shared by two opposite faces"
        );
        // Outward normals.
        for (v, n) in m.positions.iter().zip(m.vertex_normals()) {
            assert!(n.dot(v.normalize()) > 0.9);
        }
    }

    /// Directed edges used other than once, or whose reverse is unused
    /// (zero for a closed, consistently oriented, edge-manifold mesh).
    fn misoriented_edges(m: &Mesh) -> usize {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for f in &m.triangles {
            for e in 0..3 {
                *directed.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        directed
            .iter()
            .filter(|&(&(a, b), &n)| n != 1 || !directed.contains_key(&(b, a)))
            .count()
    }

    /// The posed clothed body (folds, sleeves, skirt: distorted quads after
    /// the projection step) is consistently oriented: every edge is used
    /// once in each direction, and it encloses a positive volume. Deciding
    /// a quad's winding from its projected vertices flipped some quads (60
    /// edges used twice in one direction in the demo's first walk frame).
    #[test]
    fn posed_body_meshes_are_consistently_oriented_outward() {
        use crate::synthetic::body::{Bottom, Outfit, Top, build_rest_avatar};
        use crate::synthetic::{animate::pose_avatar, motion};
        let skeleton = unif_core::Skeleton::smpl_mean();
        let short_skirt = Outfit {
            top: Top::ShortSleeves,
            bottom: Bottom::Skirt,
            ..Outfit::default()
        };
        for (outfit, cell, m, t) in [
            (Outfit::default(), 0.011, motion::Motion::Walk, 0.0),
            (short_skirt, 0.009, motion::Motion::Squat, 0.3),
        ] {
            let avatar = build_rest_avatar(&skeleton, outfit, cell);
            let posed = pose_avatar(&skeleton, &avatar, &motion::pose_at(m, t, 1.0));
            for (what, mesh) in [("rest", &avatar.mesh), ("posed", &posed)] {
                assert!(mesh.validate().is_ok());
                assert!(mesh.triangles.len() > 10_000);
                assert_eq!(
                    misoriented_edges(mesh),
                    0,
                    "{what} mesh at cell {cell}: edges not used once in each direction"
                );
                let v = mesh.volume();
                assert!(
                    v > 0.05 && v < 0.2,
                    "{what} mesh at cell {cell}: volume {v} m³"
                );
            }
        }
    }
}
