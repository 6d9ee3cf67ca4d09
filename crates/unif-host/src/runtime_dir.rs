//! A private `XDG_RUNTIME_DIR` for a process started without one.
//!
//! Why: on Linux, opening wgpu's Vulkan instance loads Mesa's
//! `VK_LAYER_MESA_device_select` implicit layer (shipped with lavapipe and
//! the Mesa drivers), which looks for the default GPU of a Wayland session
//! by calling libwayland-client's `wl_display_connect(NULL)`. libwayland
//! prints `error: XDG_RUNTIME_DIR is invalid or not set in the
//! environment.` to stderr whenever that variable is unset or not an
//! absolute path, before failing as it should (there is no Wayland
//! session) — once per Vulkan instance, so several times a run, although
//! the run succeeds. A headless shell (ssh without a login session, a
//! container, CI) has no runtime dir.
//!
//! The fix sets the variable only where that applies: on Linux, when it is
//! unset, empty or relative (exactly libwayland's test), to a directory of
//! ours, `$TMPDIR/unif-runtime-<uid>` with mode 0700 as the XDG spec
//! asks; an existing one is reused only when it is a directory we own that
//! no one else can enter. Nothing connects to it: without a Wayland socket
//! in it the probe fails quietly and the X11 (or headless) path goes on.
//! A valid variable from the user's session is never touched.

use std::path::PathBuf;

/// Sets `XDG_RUNTIME_DIR` to a private directory when it is unset or
/// invalid (see the module docs); returns the directory set, `None` when
/// nothing was changed (a valid variable, not Linux, or no safe directory).
///
/// # Safety
///
/// Changes the process environment: call it at the start of `main`,
/// before any thread exists (see [`std::env::set_var`]).
// Unsafe because it changes the process environment (`std::env::set_var`).
#[allow(unsafe_code)]
pub unsafe fn ensure_xdg_runtime_dir() -> Option<PathBuf> {
    if runtime_dir_is_valid(std::env::var_os("XDG_RUNTIME_DIR").as_deref()) {
        return None;
    }
    let dir = private_dir()?;
    // SAFETY: the caller guarantees no other thread exists.
    unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    Some(dir)
}

/// libwayland's test: set and an absolute path.
pub fn runtime_dir_is_valid(value: Option<&std::ffi::OsStr>) -> bool {
    value.is_some_and(|v| std::path::Path::new(v).is_absolute())
}

#[cfg(target_os = "linux")]
fn private_dir() -> Option<PathBuf> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    // /proc/self belongs to the process's user.
    let uid = std::fs::metadata("/proc/self").ok()?.uid();
    let dir = std::env::temp_dir().join(format!("unif-runtime-{uid}"));
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(_) => return None,
    }
    let m = std::fs::symlink_metadata(&dir).ok()?;
    (m.is_dir() && m.uid() == uid && m.mode() & 0o077 == 0).then_some(dir)
}

#[cfg(not(target_os = "linux"))]
fn private_dir() -> Option<PathBuf> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsStr;

    #[test]
    fn only_an_absolute_path_is_valid() {
        assert!(!runtime_dir_is_valid(None));
        assert!(!runtime_dir_is_valid(Some(OsStr::new(""))));
        assert!(!runtime_dir_is_valid(Some(OsStr::new("run/user/0"))));
        assert!(runtime_dir_is_valid(Some(OsStr::new("/run/user/1000"))));
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn the_private_dir_is_ours_and_closed() {
        use std::os::unix::fs::MetadataExt;
        let d = private_dir().expect("a private runtime dir under the temp dir");
        let m = std::fs::metadata(&d).unwrap();
        assert!(m.is_dir());
        assert_eq!(m.mode() & 0o777, 0o700);
        assert_eq!(m.uid(), std::fs::metadata("/proc/self").unwrap().uid());
        // A second call reuses it.
        assert_eq!(private_dir(), Some(d));
    }
}
