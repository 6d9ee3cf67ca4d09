//! One headless wgpu device and queue.

use std::future::Future;
use std::pin::pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Wake, Waker};

use crate::GpuError;

/// A device, its queue and what the adapter says about itself.
#[derive(Debug, Clone)]
pub struct GpuContext {
    /// The logical device buffers and pipelines are made on.
    pub device: wgpu::Device,
    /// Its command queue.
    pub queue: wgpu::Queue,
    /// Name, backend and driver of the adapter (shown in reports and errors).
    pub info: wgpu::AdapterInfo,
}

impl GpuContext {
    /// Opens the first high-performance adapter on a native backend
    /// (Vulkan, Metal, DX12), falling back to a software one (lavapipe).
    pub fn new() -> Result<Self, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::PRIMARY;
        let instance = wgpu::Instance::new(desc);
        let adapter = block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(GpuError::NoAdapter)?;
        let info = adapter.get_info();
        let supported = adapter.limits();
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: supported.max_storage_buffer_binding_size,
            max_buffer_size: supported.max_buffer_size,
            ..wgpu::Limits::default()
        };
        let (device, queue) = block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("unif-gpu"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|source| GpuError::Device {
            adapter: format!("{} ({:?})", info.name, info.backend),
            source,
        })?;
        Ok(Self {
            device,
            queue,
            info,
        })
    }

    /// "name (backend, device type)"; browsers' WebGPU adapters give no
    /// name: "Backend adapter, device type".
    pub fn describe(&self) -> String {
        let info = &self.info;
        if info.name.is_empty() {
            format!("{:?} adapter, {:?}", info.backend, info.device_type)
        } else {
            format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
        }
    }

    /// Copies `size` bytes of `buffer` (which must have MAP_READ) to host
    /// memory after all submitted work has finished. Natively the device is
    /// polled until then, so the future is ready when first polled; in a
    /// browser it resolves when the mapping callback runs.
    pub(crate) async fn read_buffer(
        &self,
        buffer: &wgpu::Buffer,
        size: u64,
    ) -> Result<Vec<u8>, GpuError> {
        let slice = buffer.slice(..size);
        let state = Arc::new(Mutex::new(MapState::default()));
        let callback_state = state.clone();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let mut s = callback_state.lock().unwrap_or_else(|e| e.into_inner());
            s.result = Some(r);
            if let Some(w) = s.waker.take() {
                w.wake();
            }
        });
        #[cfg(not(target_arch = "wasm32"))]
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Readback {
                what: "waiting for the device",
                source: Box::new(e),
            })?;
        MapFuture(state).await.map_err(|e| GpuError::Readback {
            what: "mapping the buffer",
            source: Box::new(e),
        })?;
        let bytes = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback {
                what: "reading the mapped range",
                source: Box::new(e),
            })?
            .to_vec();
        buffer.unmap();
        Ok(bytes)
    }
}

/// What a buffer-mapping callback reported, and who waits for it.
#[derive(Default)]
struct MapState {
    result: Option<Result<(), wgpu::BufferAsyncError>>,
    waker: Option<Waker>,
}

/// Resolves when the mapping callback of [`GpuContext::read_buffer`] ran.
struct MapFuture(Arc<Mutex<MapState>>);

impl Future for MapFuture {
    type Output = Result<(), wgpu::BufferAsyncError>;

    fn poll(self: std::pin::Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let mut s = self.0.lock().unwrap_or_else(|e| e.into_inner());
        match s.result.take() {
            Some(r) => Poll::Ready(r),
            None => {
                s.waker = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}

struct ThreadWaker(std::thread::Thread);

impl Wake for ThreadWaker {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// Runs a future to completion on this thread (wgpu's native futures are
/// ready at once or after a device poll).
pub fn block_on<F: Future>(future: F) -> F::Output {
    let waker = Waker::from(Arc::new(ThreadWaker(std::thread::current())));
    let mut cx = Context::from_waker(&waker);
    let mut future = pin!(future);
    loop {
        match future.as_mut().poll(&mut cx) {
            Poll::Ready(v) => return v,
            Poll::Pending => std::thread::park(),
        }
    }
}
