//! The paper's train / interpolation / extrapolation splits.
//!
//! CAPE protocol: clips are shuffled with a fixed seed, 80 % of them train
//! and the rest form the extrapolation test; in training clips frames 0, 10,
//! 20, … train and frames 5, 15, 25, … are the interpolation test. ClothSeq
//! protocol: the first 80 % of frames train (stride 10; the frames half-way
//! between are the interpolation test), the rest are extrapolation. A
//! sequence whose clips all carry a [`ClipRole`] uses those roles instead of
//! the shuffle. All indices are global frame indices into the sequence.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::manifest::ClipRole;
use crate::rng::Rng;

/// Split settings; `Default` is the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Every `stride`-th frame of a training clip trains.
    pub stride: usize,
    /// Interpolation frames are `offset, offset + stride, …` (paper: 5).
    pub interpolation_offset: usize,
    /// Share of clips (CAPE) or frames (ClothSeq) used for training.
    pub train_fraction: f64,
    /// Seed of the clip shuffle.
    pub seed: u64,
    /// Keep every `extrapolation_stride`-th frame of the extrapolation set.
    pub extrapolation_stride: usize,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            stride: 10,
            interpolation_offset: 5,
            train_fraction: 0.8,
            seed: 0,
            extrapolation_stride: 1,
        }
    }
}

impl SplitConfig {
    /// Checks strides and fractions; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if self.stride == 0 || self.extrapolation_stride == 0 {
            return Err("split strides must be at least 1".into());
        }
        if !(self.train_fraction > 0.0 && self.train_fraction <= 1.0) {
            return Err(format!(
                "train_fraction {} is not in (0, 1]",
                self.train_fraction
            ));
        }
        Ok(())
    }
}

/// Global frame indices of the three sets (sorted, disjoint).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    /// Training frames.
    pub train: Vec<usize>,
    /// Interpolation test frames (between training frames of training clips).
    pub interpolation: Vec<usize>,
    /// Extrapolation test frames (held-out clips or the tail of the sequence).
    pub extrapolation: Vec<usize>,
}

/// A clip as the splitter sees it: its global frame range and optional role.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipSpan {
    /// Clip name.
    pub name: String,
    /// Global frame indices of the clip.
    pub frames: Range<usize>,
    /// Role in the split, if the clip has one.
    pub role: Option<ClipRole>,
}

/// CAPE protocol over clips (roles win when every clip has one).
pub fn clip_split(clips: &[ClipSpan], cfg: &SplitConfig) -> Split {
    let n = clips.len();
    let train_clip: Vec<bool> = if n > 0 && clips.iter().all(|c| c.role.is_some()) {
        clips
            .iter()
            .map(|c| c.role == Some(ClipRole::Train))
            .collect()
    } else {
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(cfg.seed);
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let mut k = (cfg.train_fraction * n as f64).round() as usize;
        k = k.clamp(1.min(n), n);
        if n >= 2 && k == n && cfg.train_fraction < 1.0 {
            k = n - 1;
        }
        let mut t = vec![false; n];
        for &i in &order[..k] {
            t[i] = true;
        }
        t
    };
    let mut split = Split::default();
    for (clip, &train) in clips.iter().zip(&train_clip) {
        let len = clip.frames.len();
        if train {
            split
                .train
                .extend((0..len).step_by(cfg.stride).map(|i| clip.frames.start + i));
            split.interpolation.extend(
                (cfg.interpolation_offset..len)
                    .step_by(cfg.stride)
                    .filter(|i| i % cfg.stride != 0)
                    .map(|i| clip.frames.start + i),
            );
        } else {
            split
                .extrapolation
                .extend(clip.frames.clone().step_by(cfg.extrapolation_stride));
        }
    }
    split.train.sort_unstable();
    split.interpolation.sort_unstable();
    split.extrapolation.sort_unstable();
    split
}

/// ClothSeq protocol: first `train_fraction` of the frames train (stride),
/// the rest are extrapolation.
pub fn clothseq_split(frame_count: usize, cfg: &SplitConfig) -> Split {
    let cut = ((cfg.train_fraction * frame_count as f64).round() as usize).min(frame_count);
    Split {
        train: (0..cut).step_by(cfg.stride).collect(),
        interpolation: (cfg.interpolation_offset..cut)
            .step_by(cfg.stride)
            .filter(|i| i % cfg.stride != 0)
            .collect(),
        extrapolation: (cut..frame_count)
            .step_by(cfg.extrapolation_stride)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clips(lens: &[usize]) -> Vec<ClipSpan> {
        let mut start = 0;
        lens.iter()
            .enumerate()
            .map(|(i, &l)| {
                let c = ClipSpan {
                    name: format!("c{i}"),
                    frames: start..start + l,
                    role: None,
                };
                start += l;
                c
            })
            .collect()
    }

    #[test]
    fn cape_protocol_holds_out_a_fifth_of_clips_and_strides_frames() {
        let cs = clips(&[30, 25, 40, 12, 33]);
        let s = clip_split(&cs, &SplitConfig::default());
        // 4 of 5 clips train.
        let train_clips: Vec<usize> = (0..5)
            .filter(|&c| s.train.contains(&cs[c].frames.start))
            .collect();
        assert_eq!(train_clips.len(), 4);
        let held = (0..5).find(|c| !train_clips.contains(c)).unwrap();
        assert_eq!(s.extrapolation, cs[held].frames.clone().collect::<Vec<_>>());
        for &c in &train_clips {
            let f = &cs[c].frames;
            for i in f.clone() {
                let local = i - f.start;
                assert_eq!(s.train.contains(&i), local.is_multiple_of(10));
                assert_eq!(s.interpolation.contains(&i), local % 10 == 5);
            }
        }
        // Same seed, same split; another seed shuffles differently for some seed.
        assert_eq!(clip_split(&cs, &SplitConfig::default()), s);
        let differs = (1..20).any(|seed| {
            clip_split(
                &cs,
                &SplitConfig {
                    seed,
                    ..Default::default()
                },
            ) != s
        });
        assert!(differs);
    }

    #[test]
    fn roles_override_the_shuffle() {
        let mut cs = clips(&[10, 10, 10]);
        cs[0].role = Some(ClipRole::Extrapolation);
        cs[1].role = Some(ClipRole::Train);
        cs[2].role = Some(ClipRole::Train);
        let cfg = SplitConfig {
            stride: 2,
            interpolation_offset: 1,
            ..Default::default()
        };
        let s = clip_split(&cs, &cfg);
        assert_eq!(s.extrapolation, (0..10).collect::<Vec<_>>());
        assert_eq!(s.train, vec![10, 12, 14, 16, 18, 20, 22, 24, 26, 28]);
        assert_eq!(
            s.interpolation,
            vec![11, 13, 15, 17, 19, 21, 23, 25, 27, 29]
        );
    }

    #[test]
    fn clothseq_protocol_cuts_at_eighty_percent() {
        let s = clothseq_split(100, &SplitConfig::default());
        assert_eq!(s.train, vec![0, 10, 20, 30, 40, 50, 60, 70]);
        assert_eq!(s.interpolation, vec![5, 15, 25, 35, 45, 55, 65, 75]);
        assert_eq!(s.extrapolation, (80..100).collect::<Vec<_>>());
    }

    #[test]
    fn config_rejects_unknown_keys_and_bad_values() {
        assert!(toml::from_str::<SplitConfig>("strid = 3").is_err());
        let c: SplitConfig = toml::from_str("stride = 3").unwrap();
        assert_eq!(c.interpolation_offset, 5);
        assert!(
            SplitConfig {
                stride: 0,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
