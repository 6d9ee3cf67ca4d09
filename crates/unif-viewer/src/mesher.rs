//! Meshing on a background thread so that the UI never waits: requests
//! are coalesced (only the newest pending request is meshed; older ones
//! are dropped unmeshed), results come back over a channel and a callback
//! (the UI's repaint) is called after each.
//!
//! The worker meshes with `unif_mesh::Mesher` on the field that
//! `unif_mesh::FieldChoice` picks (`unif_gpu::open_field`: `Auto` takes a
//! hardware GPU, else the CPU field; a software adapter such as lavapipe runs
//! the WGSL on the same cores more slowly than the CPU field — 32³ while
//! posing on a loaded 2-core machine: 16.3 s per mesh on lavapipe against
//! 0.9–1.2 s on the CPU field). An explicit choice that cannot be honoured
//! is reported as [`MesherEvent::Failed`], never replaced by another field.

use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use unif_core::{Pose, UnifModel};
use unif_mesh::{FieldChoice, Mesh, MeshConfig};

/// The extraction settings for a finest resolution (cells along the
/// body box's longest axis; a power of two from 8 to 512).
pub fn mesh_config(resolution: u32) -> MeshConfig {
    MeshConfig {
        resolution,
        coarse_resolution: resolution.min(if resolution >= 128 { 32 } else { 16 }),
        ..MeshConfig::default()
    }
}

/// One meshing job.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshRequest {
    /// Request id, increasing from 1 (what [`Mesher::request`] returned).
    pub id: u64,
    /// The pose to mesh.
    pub pose: Pose,
    /// Finest cells along the body box.
    pub resolution: u32,
}

/// A finished job.
#[derive(Debug, Clone)]
pub struct MeshResult {
    /// Id of the request this answers.
    pub id: u64,
    /// The pose meshed.
    pub pose: Pose,
    /// Finest cells along the body box.
    pub resolution: u32,
    /// The mesh, or what went wrong (the error and its causes).
    pub mesh: Result<Mesh, String>,
    /// Wall time of the extraction, seconds.
    pub seconds: f32,
    /// Points the field evaluated.
    pub points_evaluated: u64,
}

/// What the worker reports.
#[derive(Debug, Clone)]
pub enum MesherEvent {
    /// The worker chose its field: a description of the device.
    Ready(String),
    /// The field asked for cannot be opened (the error and its causes);
    /// the worker has stopped.
    Failed(String),
    /// A job finished.
    Mesh(MeshResult),
}

#[derive(Default)]
struct Slot {
    pending: Option<MeshRequest>,
    busy: bool,
    shutdown: bool,
    /// The field could not be opened and the worker has stopped: nothing
    /// queued will be meshed.
    failed: bool,
    /// Requests replaced before the worker took them.
    dropped: u64,
}

/// Handle to the meshing thread (told to stop on drop).
pub struct Mesher {
    shared: Arc<(Mutex<Slot>, Condvar)>,
    events: Receiver<MesherEvent>,
    thread: Option<JoinHandle<()>>,
    next_id: u64,
}

impl Mesher {
    /// Starts the worker for `model`; `notify` is called after each event.
    pub fn spawn(
        model: Arc<UnifModel>,
        backend: FieldChoice,
        notify: impl Fn() + Send + 'static,
    ) -> Self {
        let shared = Arc::new((Mutex::new(Slot::default()), Condvar::new()));
        let (tx, rx) = channel();
        let worker_shared = shared.clone();
        let thread = std::thread::Builder::new()
            .name("unif-mesher".into())
            .spawn(move || worker(model, backend, worker_shared, tx, notify))
            .expect("spawning the meshing thread");
        Self {
            shared,
            events: rx,
            thread: Some(thread),
            next_id: 1,
        }
    }

    /// Queues `pose` at `resolution`, replacing any request not yet taken.
    /// Returns the request id.
    pub fn request(&mut self, pose: Pose, resolution: u32) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().expect("mesher lock");
        if slot.pending.is_some() {
            slot.dropped += 1;
        }
        slot.pending = Some(MeshRequest {
            id,
            pose,
            resolution,
        });
        cv.notify_one();
        id
    }

    /// Whether a request is queued or being meshed (never after the
    /// worker has stopped on [`MesherEvent::Failed`]).
    pub fn is_busy(&self) -> bool {
        let slot = self.shared.0.lock().expect("mesher lock");
        !slot.failed && (slot.busy || slot.pending.is_some())
    }

    /// Requests replaced by newer ones before being meshed.
    pub fn dropped(&self) -> u64 {
        self.shared.0.lock().expect("mesher lock").dropped
    }

    /// Events that arrived since the last call.
    pub fn poll(&self) -> Vec<MesherEvent> {
        self.events.try_iter().collect()
    }

    /// Waits up to `timeout` for the next event (tests, screenshot mode).
    pub fn wait(&self, timeout: std::time::Duration) -> Option<MesherEvent> {
        self.events.recv_timeout(timeout).ok()
    }
}

impl Drop for Mesher {
    fn drop(&mut self) {
        {
            let (lock, cv) = &*self.shared;
            if let Ok(mut slot) = lock.lock() {
                slot.shutdown = true;
                slot.pending = None;
            }
            cv.notify_one();
        }
        // Detached, not joined: the worker ends after its current job, and
        // the UI (which drops a mesher when it opens another model) must
        // not wait for that.
        drop(self.thread.take());
    }
}

fn worker(
    model: Arc<UnifModel>,
    backend: FieldChoice,
    shared: Arc<(Mutex<Slot>, Condvar)>,
    tx: Sender<MesherEvent>,
    notify: impl Fn(),
) {
    let opened = unif_gpu::open_field(&model, backend)
        .and_then(|(field, _)| unif_mesh::Mesher::new(&model, field, mesh_config(32)));
    let mut mesher = match opened {
        Ok(m) => m,
        Err(e) => {
            let message = unif_core::report::error_report(&e);
            tracing::error!("{message}");
            if let Ok(mut slot) = shared.0.lock() {
                slot.failed = true;
                slot.pending = None;
            }
            let _ = tx.send(MesherEvent::Failed(message));
            notify();
            return;
        }
    };
    let _ = tx.send(MesherEvent::Ready(mesher.describe()));
    notify();
    let (lock, cv) = &*shared;
    loop {
        let req = {
            let mut slot = lock.lock().expect("mesher lock");
            loop {
                if slot.shutdown {
                    return;
                }
                if let Some(r) = slot.pending.take() {
                    slot.busy = true;
                    break r;
                }
                slot = cv.wait(slot).expect("mesher lock");
            }
        };
        let t0 = Instant::now();
        mesher.config = mesh_config(req.resolution);
        let (mesh, points_evaluated) = match mesher.mesh(&req.pose) {
            Ok((m, stats)) => (Ok(m), stats.points_evaluated),
            Err(e) => (Err(unif_core::report::error_report(&e)), 0),
        };
        lock.lock().expect("mesher lock").busy = false;
        let result = MeshResult {
            id: req.id,
            pose: req.pose,
            resolution: req.resolution,
            mesh,
            seconds: t0.elapsed().as_secs_f32(),
            points_evaluated,
        };
        if tx.send(MesherEvent::Mesh(result)).is_err() {
            return;
        }
        notify();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn requests_are_coalesced_and_meshed() {
        let model = Arc::new(crate::model_source::initialised_model());
        let mut m = Mesher::spawn(model, FieldChoice::Cpu, || {});
        match m.wait(Duration::from_secs(30)) {
            Some(MesherEvent::Ready(name)) => assert!(name.contains("CPU"), "{name}"),
            other => panic!("expected Ready, got {other:?}"),
        }
        // Many requests in a burst: the last is always meshed, the ones
        // between are dropped, and every result is a closed body mesh.
        let mut last = 0;
        for i in 0..5 {
            let mut pose = Pose::rest(24);
            pose.local_axis_angles[16].z = -0.2 * i as f32;
            last = m.request(pose, 16);
        }
        let mut got = Vec::new();
        while got.last() != Some(&last) {
            match m.wait(Duration::from_secs(60)) {
                Some(MesherEvent::Mesh(r)) => {
                    let mesh = r.mesh.expect("meshing succeeds");
                    assert!(
                        mesh.triangles.len() > 100,
                        "{} triangles",
                        mesh.triangles.len()
                    );
                    assert_eq!(
                        mesh.labels.as_ref().map(Vec::len),
                        Some(mesh.positions.len())
                    );
                    got.push(r.id);
                }
                other => panic!("expected a mesh, got {other:?}"),
            }
        }
        assert!(got.len() < 5, "meshed {got:?}: nothing was coalesced");
        assert_eq!(got.len() as u64 + m.dropped(), 5);
        assert!(!m.is_busy());
    }

    /// A field that cannot be opened (here: a network wider than the
    /// shader takes, on the GPU field asked for explicitly, or no adapter)
    /// ends the worker: the mesher says so and is not busy for ever with
    /// requests nobody will mesh.
    #[test]
    fn a_field_that_cannot_open_leaves_the_mesher_idle() {
        let mut model = crate::model_source::initialised_model();
        model.sdf = unif_core::mlp::GroupedMlp::zeros(
            unif_core::mlp::MlpArchitecture::igr(7, 200),
            model.part_count(),
        );
        let mut m = Mesher::spawn(Arc::new(model), FieldChoice::Gpu, || {});
        match m.wait(Duration::from_secs(60)) {
            Some(MesherEvent::Failed(why)) => assert!(!why.is_empty()),
            other => panic!("expected Failed, got {other:?}"),
        }
        m.request(Pose::rest(24), 16);
        assert!(!m.is_busy(), "busy after the worker stopped");
    }
}
