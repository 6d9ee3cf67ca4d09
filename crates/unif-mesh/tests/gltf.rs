//! GLB export parsed back with the `gltf` crate: structure, accessors,
//! data and the flip-book animation.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use glam::Vec3;
use unif_mesh::AnalyticField;
use unif_mesh::gltf::glb_bytes;
use unif_mesh::{Aabb, MeshConfig, extract_mesh};

fn sphere_mesh(centre: Vec3, r: f32) -> unif_mesh::Mesh {
    let mut field = AnalyticField {
        parts: vec![
            Box::new(move |x: Vec3| (x - centre).length() - r),
            Box::new(move |x: Vec3| (x - centre - Vec3::X * r).length() - 0.5 * r),
        ],
        union_k: 200.0,
    };
    let cfg = MeshConfig {
        resolution: 32,
        coarse_resolution: 8,
        ..Default::default()
    };
    extract_mesh(&mut field, Aabb::around(&[centre], 2.0 * r), &cfg)
        .unwrap()
        .0
}

#[test]
fn single_mesh_glb_round_trips() {
    let mesh = sphere_mesh(Vec3::new(0.0, 1.0, 0.0), 0.2);
    let bytes = glb_bytes(std::slice::from_ref(&mesh), 1.0).unwrap();
    let glb = gltf::Gltf::from_slice(&bytes).expect("valid GLB");
    assert_eq!(glb.meshes().count(), 1);
    assert_eq!(glb.nodes().count(), 1);
    assert_eq!(glb.animations().count(), 0);
    let blob = glb.blob.as_deref().expect("BIN chunk");
    let prim = glb.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|_| Some(blob));
    let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert_eq!(pos.len(), mesh.vertex_count());
    assert_eq!(pos[7], mesh.positions[7].to_array());
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(idx.len(), 3 * mesh.triangles.len());
    assert_eq!(&idx[..3], &mesh.triangles[0]);
    let colours: Vec<[f32; 3]> = reader.read_colors(0).unwrap().into_rgb_f32().collect();
    assert_eq!(colours.len(), pos.len());
    let labels: std::collections::BTreeSet<u32> =
        mesh.labels.as_ref().unwrap().iter().copied().collect();
    assert_eq!(labels.len(), 2, "both parts appear");
    assert_eq!(
        colours[0],
        unif_mesh::palette::part_colour_linear(mesh.labels.as_ref().unwrap()[0])
    );
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    assert!(
        normals
            .iter()
            .all(|n| (Vec3::from_array(*n).length() - 1.0).abs() < 1e-4)
    );
    // POSITION carries min/max (required by the spec).
    let acc = prim.get(&gltf::Semantic::Positions).unwrap();
    assert!(acc.min().is_some() && acc.max().is_some());
}

#[test]
fn sequence_glb_is_a_flip_book() {
    let frames: Vec<_> = (0..3)
        .map(|i| sphere_mesh(Vec3::new(0.1 * i as f32, 1.0, 0.0), 0.15))
        .collect();
    let bytes = glb_bytes(&frames, 0.5).unwrap();
    let glb = gltf::Gltf::from_slice(&bytes).unwrap();
    assert_eq!(glb.meshes().count(), 3);
    assert_eq!(glb.scenes().next().unwrap().nodes().count(), 3);
    let anim = glb.animations().next().expect("one animation");
    assert_eq!(anim.channels().count(), 3);
    let blob = glb.blob.as_deref().unwrap();
    for ch in anim.channels() {
        assert_eq!(ch.target().property(), gltf::animation::Property::Scale);
        assert_eq!(
            ch.sampler().interpolation(),
            gltf::animation::Interpolation::Step
        );
        let node = ch.target().node().index();
        let r = ch.reader(|_| Some(blob));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        assert_eq!(times, vec![0.0, 0.5, 1.0]);
        let gltf::animation::util::ReadOutputs::Scales(s) = r.read_outputs().unwrap() else {
            panic!("scale outputs");
        };
        let s: Vec<[f32; 3]> = s.collect();
        for (f, v) in s.iter().enumerate() {
            assert_eq!(v[0], if f == node { 1.0 } else { 0.0 });
        }
    }
    // Only frame 0 is visible at rest.
    let scales: Vec<[f32; 3]> = glb.nodes().map(|n| n.transform().decomposed().2).collect();
    assert_eq!(scales, vec![[1.0; 3], [0.0; 3], [0.0; 3]]);
    assert!(glb_bytes(&[], 1.0).is_err());
    assert!(glb_bytes(&frames, 0.0).is_err());
    assert!(glb_bytes(&[unif_mesh::Mesh::default()], 1.0).is_err());
    // A NaN vertex is invalid glTF (PLY and OBJ refuse it too).
    let mut nan = frames.clone();
    nan[1].positions[7].y = f32::NAN;
    let e = glb_bytes(&nan, 0.5).unwrap_err();
    let why = std::error::Error::source(&e).map(|s| s.to_string());
    assert_eq!(
        why.as_deref(),
        Some("frame 1: vertex 7 is not finite"),
        "{e}"
    );
    // Keyframe times must be finite and increasing (glTF): a duration whose
    // third frame overflows f32 is an error instead of a file with ∞ times
    // (and a `max` serialised as null).
    let e = match glb_bytes(&frames, 3e38) {
        Ok(_) => panic!("3e38 s a frame was written"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("finite and increasing"), "{e}");
    glb_bytes(&frames, 1e38).unwrap();
}
