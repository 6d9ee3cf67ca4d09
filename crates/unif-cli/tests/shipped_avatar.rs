//! The shipped demo avatar (`assets/demo.unif`) is one piece: meshed at 128³
//! by the CPU field in every frame of `unif check` (rest, the walk at four
//! phases, the deepest squat, arms overhead at two phases), each mesh has
//! one outer shell (nothing detached), no closed internal cavity larger
//! than [`MAX_SPECK_CM3`], and no part reaches more than [`MAX_GROWTH_CM`]
//! farther from its posed bone than it does in the rest pose (a sheet or
//! spike where the bone cannot put it).
//!
//! Specks: bubbles of a few triangles around a grid node whose walls are
//! the two parts that meet at a joint (hip, knee, shoulder, elbow, wrist;
//! measured 0.002–0.13 cm³ on the shipped model, against (1.6 cm)³ ≈ 4 cm³
//! for one 128³ cell here, so the threshold is an eighth of a cell, and
//! 13–200 cm³ for the torso cavities of models trained without the
//! interior term). The likely
//! cause is the bone limit loss (paper Eq. 10): it asks f_n = 0 at a joint
//! for both parts that meet there, so the soft union is ≈ 0 at the joint
//! centre, inside the limb. They are counted and printed; a cavity above
//! the threshold fails.

use std::path::Path;

use unif_cli::check::{CheckError, check_model};
use unif_mesh::{CpuModelField, MeshConfig, Mesher};

/// Largest growth of a part's reach over the rest pose, cm.
const MAX_GROWTH_CM: f32 = 3.0;
/// Largest closed cavity tolerated as a marching-cubes speck, cm³.
const MAX_SPECK_CM3: f64 = 0.5;

#[test]
fn the_shipped_demo_avatar_is_one_shell_without_cavities_in_every_check_frame() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo.unif");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let model = unif_core::model_file::decode_file(&bytes)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .model;
    let field = Box::new(CpuModelField::new(&model));
    let mut mesher = Mesher::new(&model, field, MeshConfig::with_resolution(128)).unwrap();
    let report = check_model(&model, &mut mesher, |_, c, _| {
        eprintln!("{}", c.summary());
        Ok::<(), CheckError>(())
    })
    .unwrap();
    assert_eq!(report.frames.len(), 8);
    let mut failures = Vec::new();
    let mut specks = 0;
    for f in &report.frames {
        if f.outer_shells != 1 {
            failures.push(format!(
                "{}: {} shells, {} outer ({:.0} cm² detached: {:?})",
                f.frame,
                f.shells,
                f.outer_shells,
                f.detached_area_cm2,
                f.detached.iter().map(|d| &d.parts).collect::<Vec<_>>()
            ));
        }
        // Every cavity above the speck threshold fails the frame.
        let large: Vec<_> = f
            .cavity_list
            .iter()
            .filter(|c| c.volume_cm3 > MAX_SPECK_CM3)
            .collect();
        if !large.is_empty() {
            failures.push(format!(
                "{}: {} cavities, {:.2} cm³ in all ({})",
                f.frame,
                f.cavities,
                f.cavity_volume_cm3,
                large
                    .iter()
                    .map(|c| format!(
                        "{:.2} cm³ at {:?} in {:?}",
                        c.volume_cm3,
                        c.centre_m,
                        c.parts.iter().map(|p| &p.name).collect::<Vec<_>>()
                    ))
                    .collect::<Vec<_>>()
                    .join("; ")
            ));
        }
        specks += f.cavities;
        for r in &f.part_reach {
            if let Some(g) = r.growth_over_rest_cm.filter(|&g| g > MAX_GROWTH_CM) {
                failures.push(format!(
                    "{}: {} reaches {:.1} cm from its bone, {g:.1} cm more than at rest",
                    f.frame, r.name, r.reach_cm
                ));
            }
        }
    }
    eprintln!("{specks} cavity specks ≤ {MAX_SPECK_CM3} cm³ over the 8 frames");
    assert!(
        failures.is_empty(),
        "assets/demo.unif:\n{}",
        failures.join("\n")
    );
}
