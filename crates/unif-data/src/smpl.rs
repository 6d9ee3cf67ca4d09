//! The user-supplied SMPL model (`.npz` converted from the official `.pkl`):
//! `v_template` (V×3), `shapedirs` (V×3×B), `J_regressor` (J×V),
//! `kintree_table` (2×J). Only the rest joints are needed:
//! `J = J_regressor · (v_template + shapedirs · betas)`, metres.

use std::path::Path;

use glam::Vec3;
use unif_core::Skeleton;
use unif_core::skeleton::SMPL_JOINT_NAMES;

use crate::error::DataError;
use crate::npz::read_npz_array;

/// The parts of an SMPL model this crate uses.
#[derive(Debug, Clone)]
pub struct SmplModel {
    /// Template vertices (`v_template`, V × 3), metres.
    pub v_template: Vec<Vec3>,
    /// `[vertex][axis][beta]` flattened row-major.
    shapedirs: Vec<f64>,
    betas: usize,
    /// `[joint][vertex]` row-major.
    j_regressor: Vec<f64>,
    /// Parent per joint from `kintree_table` (`None` for the root).
    pub parents: Vec<Option<usize>>,
}

impl SmplModel {
    /// Reads the `.npz` and checks its arrays' shapes against each other.
    pub fn load(path: &Path) -> Result<Self, DataError> {
        let vt = read_npz_array(path, "v_template")?;
        vt.expect_shape(&[None, Some(3)], path, "v_template")?;
        let v = vt.shape[0];
        let sd = read_npz_array(path, "shapedirs")?;
        sd.expect_shape(&[Some(v), Some(3), None], path, "shapedirs")?;
        let kt = read_npz_array(path, "kintree_table")?;
        kt.expect_shape(&[Some(2), None], path, "kintree_table")?;
        let j = kt.shape[1];
        let jr = read_npz_array(path, "J_regressor")?;
        jr.expect_shape(&[Some(j), Some(v)], path, "J_regressor")?;
        // kintree_table row 0: parents (the root's is −1 or 2³²−1), row 1: ids.
        let mut parents = vec![None; j];
        for k in 0..j {
            let id = kt.data[j + k] as usize;
            let p = kt.data[k];
            if id >= j {
                return Err(DataError::malformed(
                    path,
                    "SMPL npz",
                    format!("kintree_table names joint {id}, there are {j}"),
                ));
            }
            parents[id] = if p < 0.0 || p >= j as f64 {
                None
            } else {
                Some(p as usize)
            };
        }
        Ok(Self {
            v_template: vt
                .data
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
                .collect(),
            betas: sd.shape[2],
            shapedirs: sd.data,
            j_regressor: jr.data,
            parents,
        })
    }

    /// Rest joints for `betas` (missing betas count as 0, extra are ignored).
    pub fn rest_joints(&self, betas: &[f32]) -> Vec<Vec3> {
        let v = self.v_template.len();
        let nb = betas.len().min(self.betas);
        let shaped: Vec<[f64; 3]> = (0..v)
            .map(|i| {
                let mut p = [
                    self.v_template[i].x as f64,
                    self.v_template[i].y as f64,
                    self.v_template[i].z as f64,
                ];
                for (a, pa) in p.iter_mut().enumerate() {
                    for (b, &beta) in betas.iter().enumerate().take(nb) {
                        *pa += self.shapedirs[(i * 3 + a) * self.betas + b] * beta as f64;
                    }
                }
                p
            })
            .collect();
        (0..self.parents.len())
            .map(|j| {
                let mut acc = [0f64; 3];
                for (i, s) in shaped.iter().enumerate() {
                    let w = self.j_regressor[j * v + i];
                    if w != 0.0 {
                        for a in 0..3 {
                            acc[a] += w * s[a];
                        }
                    }
                }
                Vec3::new(acc[0] as f32, acc[1] as f32, acc[2] as f32)
            })
            .collect()
    }

    /// The skeleton for `betas` (SMPL joint names when there are 24 joints).
    pub fn skeleton(&self, betas: &[f32], path: &Path) -> Result<Skeleton, DataError> {
        let j = self.parents.len();
        let names = if j == SMPL_JOINT_NAMES.len() {
            SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect()
        } else {
            (0..j).map(|i| format!("joint_{i}")).collect()
        };
        Skeleton::new(names, self.parents.clone(), self.rest_joints(betas)).map_err(|source| {
            DataError::Skeleton {
                path: path.to_path_buf(),
                source,
            }
        })
    }
}

/// Reads betas from a `.npy` file or an `.npz` with an array `betas`.
pub fn read_betas(path: &Path) -> Result<Vec<f32>, DataError> {
    let a = if path.extension().is_some_and(|e| e == "npy") {
        crate::npz::read_npy(path)?
    } else {
        read_npz_array(path, "betas")?
    };
    a.expect_shape(&vec![None; a.shape.len()], path, "betas")?;
    Ok(a.data.iter().map(|&x| x as f32).collect())
}
