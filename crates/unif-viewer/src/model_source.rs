//! Which model the viewer shows: a file the user named, the project's demo
//! avatar, or (when neither exists) a freshly initialised model so that a
//! new user sees a body at once.

use std::path::{Path, PathBuf};

use unif_core::init::{InitConfig, init_model};
use unif_core::{PartTable, Skeleton, UnifModel};

use crate::ViewerError;

/// Where the shown model came from (shown in the UI).
#[derive(Debug, Clone, PartialEq)]
pub enum ModelSource {
    /// A `.unif` file the user opened.
    File(PathBuf),
    /// The demo avatar found at this path.
    Demo(PathBuf),
    /// No demo model found: bone-centred spheres from `init_model` (untrained).
    Initialised,
}

impl ModelSource {
    /// One line for the UI.
    pub fn describe(&self) -> String {
        match self {
            Self::File(p) => format!("model file {}", p.display()),
            Self::Demo(p) => format!("demo avatar {}", p.display()),
            Self::Initialised => {
                "untrained initial model (no demo .unif found: bone-centred spheres)".into()
            }
        }
    }
}

/// A model with its source and the metadata stored in its file.
pub struct LoadedModel {
    /// The model, validated.
    pub model: UnifModel,
    /// The metadata stored in the file (`null` for an initialised model).
    pub metadata: serde_json::Value,
    /// Where it came from.
    pub source: ModelSource,
}

/// Reads and validates a `.unif` model file.
pub fn load_model_file(path: &Path) -> Result<(UnifModel, serde_json::Value), ViewerError> {
    // Through unif-data's checks like every input: a FIFO or a device is
    // refused by kind, not read until it ends or fills the memory.
    let bytes = unif_data::input::read_bytes(
        path,
        unif_data::input::limits::MAX_MODEL_FILE_BYTES,
        "model",
    )?;
    unif_core::model_file::decode(&bytes).map_err(|source| ViewerError::ModelFile {
        path: path.to_path_buf(),
        source,
    })
}

/// Places the demo avatar is looked for, in order: `assets/demo.unif`, then
/// the demo training run's `runs/demo/demo.unif`, each relative to the
/// current directory and to the workspace this crate was built in.
pub fn demo_candidates() -> Vec<PathBuf> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = Vec::new();
    for rel in ["assets/demo.unif", "runs/demo/demo.unif"] {
        out.push(PathBuf::from(rel));
        out.push(workspace.join(rel));
    }
    out
}

/// The untrained model shown when no demo file exists: SMPL mean skeleton,
/// 20 parts, spheres of 7 cm around each bone.
pub fn initialised_model() -> UnifModel {
    let skeleton = Skeleton::smpl_mean();
    let table = PartTable::smpl(&skeleton).expect("the SMPL part table fits the SMPL skeleton");
    init_model(
        skeleton,
        table,
        &InitConfig {
            radius: 0.07,
            ..Default::default()
        },
    )
}

/// The model to show: `path` when given (an error if it cannot be read),
/// else the first readable demo candidate, else [`initialised_model`].
/// A demo candidate that exists but does not decode is reported in the
/// returned warnings, not silently skipped.
pub fn choose_model(path: Option<&Path>) -> Result<(LoadedModel, Vec<String>), ViewerError> {
    if let Some(p) = path {
        let (model, metadata) = load_model_file(p)?;
        let source = ModelSource::File(p.to_path_buf());
        return Ok((
            LoadedModel {
                model,
                metadata,
                source,
            },
            Vec::new(),
        ));
    }
    let mut warnings = Vec::new();
    for p in demo_candidates() {
        if !p.is_file() {
            continue;
        }
        match load_model_file(&p) {
            Ok((model, metadata)) => {
                let p = p.canonicalize().unwrap_or(p);
                return Ok((
                    LoadedModel {
                        model,
                        metadata,
                        source: ModelSource::Demo(p),
                    },
                    warnings,
                ));
            }
            Err(e) => warnings.push(format!("skipped demo candidate: {e}")),
        }
    }
    Ok((
        LoadedModel {
            model: initialised_model(),
            metadata: serde_json::Value::Null,
            source: ModelSource::Initialised,
        },
        warnings,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Devices and FIFOs are refused by kind before a read (a FIFO hung
    /// the viewer, /dev/zero filled the memory); so is a `.json` motion
    /// that is one.
    #[cfg(unix)]
    #[test]
    fn special_files_are_refused_before_reading() {
        let e = load_model_file(Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/dev/zero") && e.contains("not a regular file"),
            "{e}"
        );
        let dir = std::env::temp_dir().join(format!("unif-viewer-special-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let zero = dir.join("zero.json");
        let _ = std::fs::remove_file(&zero);
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        let skeleton = unif_core::Skeleton::smpl_mean();
        let e = match crate::motion::load_motion(&zero, &skeleton) {
            Ok(_) => panic!("/dev/zero read as a motion"),
            Err(e) => e.to_string(),
        };
        assert!(
            e.contains("zero.json") && e.contains("not a regular file"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = choose_model(Some(Path::new("/nonexistent/x.unif")))
            .err()
            .expect("a missing file is an error");
        assert!(err.to_string().contains("/nonexistent/x.unif"), "{err}");
    }

    #[test]
    fn truncated_file_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join("unif-viewer-model-test");
        std::fs::create_dir_all(&dir).unwrap();
        let m = initialised_model();
        let bytes = unif_core::model_file::encode(&m, serde_json::json!({"k": 1}));
        let good = dir.join("good.unif");
        std::fs::write(&good, &bytes).unwrap();
        let (back, meta) = load_model_file(&good).unwrap();
        assert_eq!(back.part_count(), m.part_count());
        assert_eq!(meta["k"], 1);
        let bad = dir.join("truncated.unif");
        std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        let err = load_model_file(&bad).err().unwrap();
        assert!(err.to_string().contains("truncated.unif"), "{err}");
    }
}
