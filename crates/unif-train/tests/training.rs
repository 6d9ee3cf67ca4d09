//! Training behaviour: spatial gradients against finite differences (initial
//! and trained model), the loss falls, a killed run resumes exactly, a
//! non-finite loss stops the run with a clear error.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use burn::tensor::{Device, Tensor, TensorData};
use glam::Vec3;
use unif_core::{PartTable, Skeleton};
use unif_data::SamplingConfig;
use unif_train::config::{DataConfig, ModelConfig, RunConfig, ScheduleConfig, TrainConfig};
use unif_train::frame::FrameTensors;
use unif_train::losses::LossConfig;
use unif_train::net::FrameInput;
use unif_train::toy::capsule_frames;
use unif_train::trainer::{TrainData, TrainError, Trainer};

fn small_config(seed: u64) -> TrainConfig {
    TrainConfig {
        data: DataConfig::Sequence {
            manifest: "toy".into(),
        },
        split: None,
        sampling: SamplingConfig {
            surface_points: 300,
            near_points: 200,
            uniform_points: 100,
            ..Default::default()
        },
        model: ModelConfig {
            width: 16,
            ..Default::default()
        },
        loss: LossConfig::default(),
        schedule: ScheduleConfig {
            epochs: 4,
            frames_per_batch: 2,
            lr: 3e-3,
            ..Default::default()
        },
        run: RunConfig {
            seed,
            ..Default::default()
        },
    }
}

fn trainer(seed: u64, device: Device) -> Trainer {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let frames = capsule_frames(&s, 4, 2000, 3);
    Trainer::new(
        small_config(seed),
        TrainData::new(s, t, frames).unwrap(),
        device,
    )
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// Max |tangent − central difference| of F and every f_n at points near the body.
fn gradient_error(t: &Trainer) -> f32 {
    let device = t.device.clone();
    let c = FrameTensors::new(&t.data.constants[0], &device);
    let base: Vec<Vec3> = t.data.frames[0]
        .points
        .iter()
        .step_by(97)
        .take(12)
        .copied()
        .collect();
    let h = 1e-3f32;
    let mut pts = base.clone();
    for k in 0..3 {
        for s in [1.0, -1.0] {
            pts.extend(base.iter().map(|p| *p + Vec3::AXES[k] * (s * h)));
        }
    }
    let flat: Vec<f32> = pts.iter().flat_map(|p| p.to_array()).collect();
    let out = t.net.forward(
        &t.spec,
        &[FrameInput {
            constants: c,
            points: Tensor::from_data(TensorData::new(flat, [pts.len(), 3]), &device),
        }],
    );
    let o = &out[0];
    let n = base.len();
    let f = to_vec(o.sdf.clone());
    let g = [
        to_vec(o.grad.x.clone()),
        to_vec(o.grad.y.clone()),
        to_vec(o.grad.z.clone()),
    ];
    let pf = to_vec(o.part_sdf.clone());
    let pg = [
        to_vec(o.part_grad.x.clone()),
        to_vec(o.part_grad.y.clone()),
        to_vec(o.part_grad.z.clone()),
    ];
    let b = pts.len();
    let mut worst = 0.0f32;
    for i in 0..n {
        for k in 0..3 {
            let (ip, im) = (n * (1 + 2 * k) + i, n * (2 + 2 * k) + i);
            let fd = (f[ip] - f[im]) / (2.0 * h);
            worst = worst.max((fd - g[k][i]).abs() / (1.0 + fd.abs()));
            for part in 0..20 {
                let fd = (pf[part * b + ip] - pf[part * b + im]) / (2.0 * h);
                worst = worst.max((fd - pg[k][part * b + i]).abs() / (1.0 + fd.abs()));
            }
        }
    }
    worst
}

#[test]
fn spatial_gradients_match_finite_differences_before_and_after_training() {
    let mut t = trainer(1, Device::flex().autodiff());
    let before = gradient_error(&t);
    for _ in 0..3 {
        t.run_epoch(|_, _| {}).unwrap();
    }
    let after = gradient_error(&t);
    println!("relative gradient error: initial {before:.2e}, trained {after:.2e}");
    // f32 central differences at h = 1 mm on Softplus(100) nets.
    assert!(before < 2e-2, "initial model: {before}");
    assert!(after < 2e-2, "trained model: {after}");
}

#[test]
fn loss_falls_and_resume_is_exact() {
    let device = Device::flex().autodiff();
    let mut straight = trainer(7, device.clone());
    for _ in 0..4 {
        straight.run_epoch(|_, _| {}).unwrap();
    }
    let first = straight.log[0].terms[0];
    let last = straight.log[3].terms[0];
    println!("total loss: epoch 0 {first:.4}, epoch 3 {last:.4}");
    assert!(last < first, "loss did not fall: {first} -> {last}");

    let dir = std::env::temp_dir().join(format!("unif-train-resume-{}", std::process::id()));
    let ckpt = dir.join("checkpoint.ckpt");
    let mut killed = trainer(7, device.clone());
    killed.run_epoch(|_, _| {}).unwrap();
    killed.run_epoch(|_, _| {}).unwrap();
    killed.save_checkpoint(&ckpt).unwrap();
    drop(killed); // the process "dies" here
    let mut resumed = trainer(7, device);
    resumed.resume(&ckpt).unwrap();
    assert_eq!(resumed.epoch, 2);
    resumed.run_epoch(|_, _| {}).unwrap();
    resumed.run_epoch(|_, _| {}).unwrap();
    for (a, b) in straight
        .named_params()
        .unwrap()
        .iter()
        .zip(resumed.named_params().unwrap())
    {
        assert_eq!(a.name, b.name);
        let worst = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-6, "{}: resumed run differs by {worst}", a.name);
    }
    for (a, b) in straight.log.iter().zip(&resumed.log) {
        assert!((a.terms[0] - b.terms[0]).abs() < 1e-6);
    }
    // A checkpoint from another seed is refused.
    let mut other = trainer(8, Device::flex().autodiff());
    let e = other.resume(&ckpt).unwrap_err().to_string();
    assert!(e.contains("another model or seed"), "{e}");
    // Garbage optimizer bytes under a valid checksum: burn's error in
    // words (it printed as `Io("Invalid magic number")`).
    let mut c = unif_train::checkpoint::Checkpoint::load(&ckpt).unwrap();
    c.optimizer = b"not an optimizer record".to_vec();
    let bad = dir.join("bad.ckpt");
    c.save(&bad).unwrap();
    let e = trainer(7, Device::flex().autodiff())
        .resume(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("optimizer state: Record I/O error"), "{e}");
    assert!(!e.contains("Io(\""), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn non_finite_loss_stops_with_a_clear_error() {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let mut frames = capsule_frames(&s, 2, 500, 4);
    frames[1].normals[0] = Vec3::new(f32::NAN, 0.0, 0.0);
    frames[1]
        .normals
        .iter_mut()
        .for_each(|n| *n = Vec3::new(f32::NAN, 0.0, 0.0));
    let mut tr = Trainer::new(
        small_config(1),
        TrainData::new(s, t, frames).unwrap(),
        Device::flex().autodiff(),
    );
    let err = tr.run_epoch(|_, _| {}).unwrap_err();
    assert!(matches!(err, TrainError::NonFinite { .. }), "{err}");
    assert!(err.to_string().contains("last good checkpoint"), "{err}");
}

#[test]
fn bad_frames_are_rejected() {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let mut frames = capsule_frames(&s, 2, 100, 5);
    frames[1].points[3].y = f32::INFINITY;
    let e = TrainData::new(s.clone(), t.clone(), frames)
        .unwrap_err()
        .to_string();
    assert!(e.contains("toy_001") && e.contains("point 3"), "{e}");
    let mut frames = capsule_frames(&s, 1, 100, 5);
    frames[0].normals.pop();
    let e = TrainData::new(s, t, frames).unwrap_err().to_string();
    assert!(e.contains("normals"), "{e}");
}

#[test]
fn bone_centred_init_already_follows_the_bones() {
    // At init every part is a small sphere at its bone centre, so labels
    // follow the skeleton far better than chance (1/20). A model in which
    // one part swallows everything (its SDF lowered by 1 m) scores only the
    // share of points nearest to that part's bone.
    let t = trainer(2, Device::flex());
    let m = t.export();
    let a = unif_train::partition::nearest_bone_agreement(&m, &t.data.frames[0], 400);
    println!("init agreement {a:.3}");
    assert!(a > 0.3, "init agreement {a}");
    let mut greedy = m.clone();
    let last = greedy.sdf.layers.len() - 1;
    greedy.sdf.layers[last].bias[0] -= 1.0;
    let b = unif_train::partition::nearest_bone_agreement(&greedy, &t.data.frames[0], 400);
    println!("one-part agreement {b:.3}");
    assert!(b < 0.25 && b < a, "one part everywhere scored {b}");
}

#[test]
fn trains_from_a_sequence_manifest_through_the_config() {
    use unif_data::SequenceWriter;
    use unif_data::manifest::ClipRole;
    use unif_mesh::Mesh;
    let dir = std::env::temp_dir().join(format!("unif-train-seq-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let s = Skeleton::smpl_mean();
    let mut w = SequenceWriter::new(&dir, "toy", &s).unwrap();
    for (clip, role) in [("a", ClipRole::Train), ("b", ClipRole::Extrapolation)] {
        w.begin_clip(clip, Some(role));
        for (i, f) in capsule_frames(&s, 3, 600, clip.len() as u64 + 10)
            .into_iter()
            .enumerate()
        {
            let scan = Mesh {
                positions: f.points.clone(),
                triangles: vec![],
                normals: Some(f.normals.clone()),
                colors: None,
                labels: None,
            };
            w.add_frame(&format!("{clip}_{i}"), &scan, &f.pose, None)
                .unwrap();
        }
    }
    let manifest = w.finish().unwrap();
    let mut cfg = small_config(3);
    cfg.data = DataConfig::Sequence {
        manifest: manifest.clone(),
    };
    cfg.schedule.epochs = 1;
    let loaded = unif_train::data::load(&cfg).unwrap();
    // Clip roles decide the split: only clip "a" trains.
    assert!(!loaded.train.is_empty());
    assert!(
        loaded
            .train
            .iter()
            .all(|&i| loaded.sequence.frame_info[i].clip == 0)
    );
    let data = loaded.train_data().unwrap();
    let mut t = Trainer::new(cfg, data, Device::flex().autodiff());
    t.run_epoch(|_, _| {}).unwrap();
    let model = dir.join("m.unif");
    t.write_model(&model).unwrap();
    let (back, meta) = unif_core::model_file::decode(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(back.part_count(), 20);
    assert_eq!(meta["epochs"], 1);
    std::fs::remove_dir_all(&dir).ok();
}
