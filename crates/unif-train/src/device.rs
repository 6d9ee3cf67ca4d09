//! Opening the compute device a run asked for (`run.device`, `--device`),
//! with a clear error instead of a panic when the build lacks the cargo
//! feature or the machine lacks the adapter or driver.
//!
//! burn's devices are lazy: `Device::wgpu(..)` only names an adapter, and the
//! first tensor operation panics deep inside cubecl when there is none. So the
//! wgpu runtime is initialised here, eagerly and fallibly
//! (`Device::wgpu_options().init()`), once per process; a CUDA device is
//! probed with one small operation.

use burn::tensor::Device;

use crate::config::DeviceChoice;

/// Makes burn's default device the CPU (`BURN_DEVICE=flex`) unless the
/// user set `BURN_DEVICE`. burn loads a checkpoint's optimizer state onto
/// its default device (and moves it to each parameter's device at the next
/// step), which in a build with `wgpu` is the GPU: every CPU run's resume
/// opened a Vulkan device for it (on a headless machine with errors on
/// stderr). Nothing else uses the default device: runs name theirs. The
/// training binaries call it first thing in `main`, before any thread
/// exists.
#[allow(unsafe_code)]
pub fn cpu_as_burn_default_device() {
    if std::env::var_os("BURN_DEVICE").is_none() {
        // SAFETY: `set_var` races with other threads reading the
        // environment; the callers run this at the start of `main`, before
        // any thread is spawned (no rayon pool, no tracing worker, no
        // device yet).
        unsafe { std::env::set_var("BURN_DEVICE", "flex") };
    }
}

/// Why the device a run asked for cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The binary was built without the cargo feature of that device.
    #[error(
        "device '{device}' was asked for, but unif-train was built without it: rebuild with `--features {device}`"
    )]
    NotBuilt {
        /// The device asked for (`"wgpu"`, `"cuda"`).
        device: &'static str,
    },

    /// The feature is built but the machine has no usable adapter/driver.
    #[error("device '{device}' was asked for, but it cannot be opened on this machine: {message}")]
    Unavailable {
        /// The device asked for (`"wgpu"`, `"cuda"`).
        device: &'static str,
        /// Why it cannot be opened (the backend's words).
        message: String,
    },
}

/// The lowercase name used on the command line and in configs.
pub fn device_name(choice: DeviceChoice) -> &'static str {
    match choice {
        DeviceChoice::Cpu => "cpu",
        DeviceChoice::Wgpu => "wgpu",
        DeviceChoice::Cuda => "cuda",
    }
}

/// Whether this binary was built with the device's backend.
pub fn is_built(choice: DeviceChoice) -> bool {
    match choice {
        DeviceChoice::Cpu => true,
        DeviceChoice::Wgpu => cfg!(feature = "wgpu"),
        DeviceChoice::Cuda => cfg!(feature = "cuda"),
    }
}

/// Whether `device` (with or without autodiff) is the pure-Rust CPU
/// backend (burn-flex), where the CPU-only fused ops run.
pub fn is_cpu(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// An opened device and what it is.
#[derive(Debug, Clone)]
pub struct OpenedDevice {
    /// The device, without autodiff (call `.autodiff()` to train).
    pub device: Device,
    /// e.g. "wgpu: llvmpipe (LLVM 19.1.7, 256 bits) (Vulkan, Cpu)".
    pub description: String,
    /// A GPU API served by the CPU (Mesa's lavapipe/llvmpipe, SwiftShader,
    /// WARP: wgpu's `DeviceType::Cpu`): right results, but its timings say
    /// nothing about a GPU (correctness-grade figures).
    pub software_adapter: bool,
}

/// The device (without autodiff) for `choice`, initialised and checked.
pub fn open(choice: DeviceChoice) -> Result<OpenedDevice, DeviceError> {
    let device = device_name(choice);
    if !is_built(choice) {
        return Err(DeviceError::NotBuilt { device });
    }
    match choice {
        DeviceChoice::Cpu => Ok(OpenedDevice {
            device: Device::flex(),
            description: format!("cpu: burn-flex, {} threads", rayon::current_num_threads()),
            software_adapter: false,
        }),
        DeviceChoice::Wgpu => open_wgpu(),
        DeviceChoice::Cuda => open_cuda(),
    }
}

#[cfg(feature = "wgpu")]
fn open_wgpu() -> Result<OpenedDevice, DeviceError> {
    use std::sync::OnceLock;
    // burn registers one runtime per adapter selector and refuses a second
    // `init`: keep the first outcome for the whole process.
    static WGPU: OnceLock<Result<OpenedDevice, String>> = OnceLock::new();
    WGPU.get_or_init(|| {
        let (device, setup) = Device::wgpu_options()
            .init_with_setup()
            .map_err(|e| e.to_string())?;
        let info = setup.adapter.get_info();
        Ok(OpenedDevice {
            device,
            description: format!(
                "wgpu: {} ({:?}, {:?})",
                info.name, info.backend, info.device_type
            ),
            software_adapter: info.device_type == burn::tensor::wgpu::wgpu::DeviceType::Cpu,
        })
    })
    .clone()
    .map_err(|message| DeviceError::Unavailable {
        device: "wgpu",
        message,
    })
}

#[cfg(not(feature = "wgpu"))]
fn open_wgpu() -> Result<OpenedDevice, DeviceError> {
    Err(DeviceError::NotBuilt { device: "wgpu" })
}

#[cfg(feature = "cuda")]
fn open_cuda() -> Result<OpenedDevice, DeviceError> {
    use burn::tensor::Tensor;
    // burn-cuda has no fallible initialiser: run one tiny operation and turn a
    // panic (no driver, no GPU) into an error, without the panic's message.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let probe = std::panic::catch_unwind(|| {
        let d = Device::cuda(0);
        let _ = Tensor::<1>::zeros([1], &d).into_data();
        d
    });
    std::panic::set_hook(hook);
    probe
        .map(|device| OpenedDevice {
            device,
            description: "cuda: device 0".into(),
            software_adapter: false,
        })
        .map_err(|p| DeviceError::Unavailable {
            device: "cuda",
            message: p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "CUDA initialisation panicked".into()),
        })
}

#[cfg(not(feature = "cuda"))]
fn open_cuda() -> Result<OpenedDevice, DeviceError> {
    Err(DeviceError::NotBuilt { device: "cuda" })
}
