//! CAPE/AMASS-style pose arrays in `.npz` files: `poses` (or `pose`) of
//! shape `[N, 72]` (24 SMPL joints) or `[N, D]` with D in [`SMPLH_WIDTHS`]
//! (66, 156, 165: body-only, SMPL-H, SMPL-X; the first 22 body joints are
//! kept and the two SMPL hand joints set to zero), or one frame `[72]`/`[D]`,
//! or per-joint rows `[N, 24, 3]` (also `[N, 22|52|55, 3]`); `trans` (or
//! `transl`) `[N, 3]`/`[3]` in metres; an
//! optional scalar `mocap_framerate` (frames per second, AMASS).

use std::path::Path;

use glam::Vec3;
use unif_core::Pose;
use unif_core::skeleton::{SMPL_JOINT_COUNT, SMPL_JOINT_NAMES, SMPL_PARENTS};

use crate::error::DataError;
use crate::input::limits::{MAX_FRAME_SECONDS, MIN_FRAME_SECONDS, frame_seconds_ok};
use crate::npz::{Array, open_npz};
use crate::pose_file::PoseSequence;

/// Frame duration (seconds) when the file does not say (30 fps).
pub const DEFAULT_FRAME_SECONDS: f32 = 1.0 / 30.0;

/// Body joints kept from the SMPL-H/X layouts.
const BODY_JOINTS: usize = 22;

/// Values per frame of the layouts whose first 22 joints are SMPL's body
/// joints: body only (22 joints), SMPL-H (52), SMPL-X (55).
pub const SMPLH_WIDTHS: [usize; 3] = [66, 156, 165];

/// Reads the poses of an npz file as a sequence on the 24 SMPL joints.
pub fn read_npz_poses(path: &Path) -> Result<PoseSequence, DataError> {
    let mut npz = open_npz(path)?;
    let names: Vec<String> = npz.array_names().map(str::to_string).collect();
    // One array of each kind: with two (AMASS's `poses` beside a `pose`)
    // which one is meant is not known, and the other would be dropped.
    let pick = |candidates: &[&'static str]| -> Result<&'static str, DataError> {
        let found: Vec<&'static str> = candidates
            .iter()
            .copied()
            .filter(|c| names.iter().any(|n| n == c))
            .collect();
        match found[..] {
            [one] => Ok(one),
            [] => Err(DataError::malformed(
                path,
                "npz",
                format!("has none of the arrays {candidates:?} (it holds {names:?})"),
            )),
            _ => Err(DataError::malformed(
                path,
                "npz",
                format!("has both arrays {found:?}: keep one of them"),
            )),
        }
    };
    let pose_name = pick(&["poses", "pose"])?;
    let trans_name = pick(&["trans", "transl"])?;
    let mut get = |name: &str| -> Result<Array, DataError> {
        npz.array(name)?
            .ok_or_else(|| DataError::malformed(path, "npz", format!("has no array '{name}'")))
    };
    let poses = as_rows(get(pose_name)?, path, pose_name)?;
    let trans = as_rows(get(trans_name)?, path, trans_name)?;
    let (frames, width) = (poses.shape[0], poses.shape[1]);
    let joints = if width == 3 * SMPL_JOINT_COUNT {
        SMPL_JOINT_COUNT
    } else if SMPLH_WIDTHS.contains(&width) {
        BODY_JOINTS
    } else {
        return Err(DataError::malformed(
            path,
            "npz",
            format!(
                "array '{pose_name}' has {width} values per frame; expected 72 (24 SMPL joints) \
                 or {SMPLH_WIDTHS:?} (22 body joints first: body only, SMPL-H, SMPL-X)"
            ),
        ));
    };
    if trans.shape[1] != 3 {
        return Err(DataError::malformed(
            path,
            "npz",
            format!(
                "array '{trans_name}' has {} values per frame, expected 3",
                trans.shape[1]
            ),
        ));
    }
    if trans.shape[0] != frames {
        return Err(DataError::malformed(
            path,
            "npz",
            format!(
                "{frames} frames in '{pose_name}' but {} in '{trans_name}'",
                trans.shape[0]
            ),
        ));
    }
    let frame_seconds = if names.iter().any(|n| n == "mocap_framerate") {
        let fps = get("mocap_framerate")?;
        match fps.data.as_slice() {
            // 1/f is NaN, infinite or negative for f ≤ 0 or NaN: refused too.
            [f] if frame_seconds_ok((1.0 / f) as f32) => (1.0 / f) as f32,
            other => {
                return Err(DataError::malformed(
                    path,
                    "npz",
                    format!(
                        "'mocap_framerate' must be one number of frames per second, one \
                         over a frame time in [{MIN_FRAME_SECONDS}, {MAX_FRAME_SECONDS}] s; \
                         got {other:?}"
                    ),
                ));
            }
        }
    } else {
        DEFAULT_FRAME_SECONDS
    };
    let poses = (0..frames)
        .map(|f| {
            let row = &poses.data[f * width..(f + 1) * width];
            let mut aa = vec![Vec3::ZERO; SMPL_JOINT_COUNT];
            for (j, a) in aa.iter_mut().enumerate().take(joints) {
                *a = Vec3::new(
                    row[3 * j] as f32,
                    row[3 * j + 1] as f32,
                    row[3 * j + 2] as f32,
                );
            }
            let t = &trans.data[3 * f..3 * f + 3];
            Pose {
                local_axis_angles: aa,
                root_translation: Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32),
            }
        })
        .collect();
    let seq = PoseSequence {
        joint_names: SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        joint_parents: Some(SMPL_PARENTS.to_vec()),
        frame_seconds,
        poses,
    };
    seq.validate(path)?;
    Ok(seq)
}

/// A 1-D array becomes one row; a 2-D array stays; a 3-D array of
/// per-joint rows `[frames, joints, 3]` becomes `[frames, 3·joints]`;
/// values must be finite.
fn as_rows(mut a: Array, path: &Path, name: &str) -> Result<Array, DataError> {
    match a.shape.len() {
        1 => a.shape.insert(0, 1),
        2 => {}
        3 if a.shape[2] == 3 => a.shape = vec![a.shape[0], 3 * a.shape[1]],
        _ => {
            return Err(DataError::malformed(
                path,
                "npz",
                format!(
                    "array '{name}' has shape {:?}, expected [frames, values] or [frames, joints, 3]",
                    a.shape
                ),
            ));
        }
    }
    a.expect_shape(&[None, None], path, name)?;
    if a.shape[0] == 0 {
        return Err(DataError::malformed(
            path,
            "npz",
            format!("array '{name}' has no frames"),
        ));
    }
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_npz(path: &std::path::Path, arrays: &[crate::npz::NpzArray<'_>]) {
        crate::npz::write_npz(path, arrays).unwrap();
    }

    #[test]
    fn frame_rates_outside_the_frame_time_limits_are_errors() {
        let dir = crate::test_dir("pose-npz-fps");
        let path = dir.join("fps.npz");
        for (fps, ok) in [
            (1e9, false),
            (1e-9, false),
            (0.0, false),
            (1e4, true),
            (120.0, true),
        ] {
            write_npz(
                &path,
                &[
                    ("poses", vec![1, 72], vec![0.0; 72]),
                    ("trans", vec![1, 3], vec![0.0; 3]),
                    ("mocap_framerate", vec![], vec![fps]),
                ],
            );
            match read_npz_poses(&path) {
                Ok(s) => assert!(ok && s.frame_seconds == (1.0 / fps) as f32, "{fps}"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        !ok && e.contains("fps.npz") && e.contains("'mocap_framerate'"),
                        "{e}"
                    );
                }
            }
        }
    }

    /// Both `poses` and `pose` (or `trans` and `transl`): the first was
    /// read and the other dropped without a word.
    #[test]
    fn two_arrays_of_one_kind_are_refused() {
        let dir = crate::test_dir("pose-npz-both");
        let path = dir.join("both.npz");
        let poses = ("poses", vec![1, 72], vec![0.0; 72]);
        let trans = ("trans", vec![1, 3], vec![0.0; 3]);
        for (extra, says) in [
            (("pose", vec![72], vec![0.1; 72]), r#"["poses", "pose"]"#),
            (
                ("transl", vec![1, 3], vec![0.0; 3]),
                r#"["trans", "transl"]"#,
            ),
        ] {
            write_npz(&path, &[poses.clone(), trans.clone(), extra]);
            let e = read_npz_poses(&path).unwrap_err().to_string();
            assert!(
                e.contains("both.npz") && e.contains(&format!("has both arrays {says}")),
                "{e}"
            );
        }
    }

    /// npz poses are rotations of SMPL's joints under SMPL's parents: a
    /// model whose joints have SMPL's names on another tree is refused.
    #[test]
    fn poses_are_refused_for_a_model_on_another_tree() {
        use unif_core::Skeleton;
        let dir = crate::test_dir("pose-npz-tree");
        let path = dir.join("walk.npz");
        write_npz(
            &path,
            &[
                ("poses", vec![1, 72], vec![0.1; 72]),
                ("trans", vec![1, 3], vec![0.0; 3]),
            ],
        );
        let s = read_npz_poses(&path).unwrap();
        let smpl = Skeleton::smpl_mean();
        assert_eq!(s.poses_for(&smpl, &path).unwrap(), s.poses);
        let mut parents = smpl.parents().to_vec();
        parents[15] = Some(9); // head under spine3 instead of neck
        let other =
            Skeleton::new(smpl.names().to_vec(), parents, smpl.rest_joints().to_vec()).unwrap();
        let e = s.poses_for(&other, &path).unwrap_err().to_string();
        assert!(
            e.contains("walk.npz")
                && e.contains("npz poses")
                && e.contains(
                    "the parent of 'head' is 'neck' in the file, the model's is 'spine3'"
                ),
            "{e}"
        );
    }

    #[test]
    fn amass_and_cape_layouts() {
        let dir = crate::test_dir("pose-npz");
        // AMASS-like: 2 frames of 156 values, 60 fps.
        let amass = dir.join("amass.npz");
        let poses: Vec<f64> = (0..2 * 156).map(|i| i as f64 * 1e-3).collect();
        let trans = vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        write_npz(
            &amass,
            &[
                ("poses", vec![2, 156], poses),
                ("trans", vec![2, 3], trans),
                ("mocap_framerate", vec![], vec![60.0]),
            ],
        );
        let s = read_npz_poses(&amass).unwrap();
        assert_eq!(s.poses.len(), 2);
        assert!((s.frame_seconds - 1.0 / 60.0).abs() < 1e-7);
        let p = &s.poses[1];
        assert_eq!(p.local_axis_angles.len(), 24);
        // Frame 1, joint 21 starts at flat index 156 + 63.
        assert!((p.local_axis_angles[21].x - 0.219).abs() < 1e-6);
        assert_eq!(p.local_axis_angles[22], Vec3::ZERO);
        assert!((p.root_translation - Vec3::new(0.4, 0.5, 0.6)).length() < 1e-6);
        // CAPE-like: one frame, `pose` [72] and `transl` [3]; all 24 kept.
        let cape = dir.join("cape.npz");
        let pose: Vec<f64> = (0..72).map(|i| i as f64 * 1e-2).collect();
        write_npz(
            &cape,
            &[
                ("pose", vec![72], pose),
                ("transl", vec![3], vec![0.0, 1.0, 2.0]),
            ],
        );
        let s = read_npz_poses(&cape).unwrap();
        assert_eq!(s.poses.len(), 1);
        assert!((s.poses[0].local_axis_angles[23].z - 0.71).abs() < 1e-6);
        assert_eq!(s.frame_seconds, DEFAULT_FRAME_SECONDS);
        // Per-joint rows [F, 24, 3] read as the flat [F, 72] layout.
        let flat = dir.join("flat.npz");
        let joints = dir.join("joints.npz");
        let pose: Vec<f64> = (0..2 * 72).map(|i| (i as f64 * 0.37).sin()).collect();
        let trans = vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        write_npz(
            &flat,
            &[
                ("poses", vec![2, 72], pose.clone()),
                ("trans", vec![2, 3], trans.clone()),
            ],
        );
        write_npz(
            &joints,
            &[
                ("poses", vec![2, 24, 3], pose),
                ("trans", vec![2, 3], trans),
            ],
        );
        assert_eq!(
            read_npz_poses(&flat).unwrap(),
            read_npz_poses(&joints).unwrap()
        );
        // Rows of another width are refused with the shape named.
        let bad = dir.join("bad.npz");
        write_npz(
            &bad,
            &[
                ("poses", vec![2, 24, 4], vec![0.0; 192]),
                ("trans", vec![2, 3], vec![0.0; 6]),
            ],
        );
        let e = read_npz_poses(&bad).unwrap_err().to_string();
        assert!(e.contains("[2, 24, 4]") && e.contains("bad.npz"), "{e}");
    }

    #[test]
    fn bad_arrays_are_named() {
        let dir = crate::test_dir("pose-npz-bad");
        let cases: Vec<(&str, Vec<crate::npz::NpzArray<'static>>, &str)> = vec![
            (
                "joints.npz",
                vec![
                    ("poses", vec![1, 69], vec![0.0; 69]),
                    ("trans", vec![1, 3], vec![0.0; 3]),
                ],
                "69 values per frame",
            ),
            (
                "frames.npz",
                vec![
                    ("poses", vec![2, 72], vec![0.0; 144]),
                    ("trans", vec![3, 3], vec![0.0; 9]),
                ],
                "2 frames in 'poses' but 3 in 'trans'",
            ),
            (
                "nan.npz",
                vec![
                    ("poses", vec![1, 72], {
                        let mut v = vec![0.0; 72];
                        v[5] = f64::NAN;
                        v
                    }),
                    ("trans", vec![1, 3], vec![0.0; 3]),
                ],
                "non-finite value at flat index 5",
            ),
            (
                "notrans.npz",
                vec![("poses", vec![1, 72], vec![0.0; 72])],
                "has none of the arrays [\"trans\", \"transl\"]",
            ),
        ];
        for (name, arrays, want) in cases {
            let path = dir.join(name);
            write_npz(&path, &arrays);
            let err = read_npz_poses(&path).unwrap_err().to_string();
            assert!(err.contains(name) && err.contains(want), "{name}: {err}");
        }
        let err = read_npz_poses(&dir.join("missing.npz"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.npz"), "{err}");
    }
}
