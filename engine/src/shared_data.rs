//! The third-party test assets of `../shared/data` (CesiumMan, RobotExpressive, CMU
//! 13_26 and 131_01): where they are, and their bytes checked by SHA-256.
//!
//! Enters: a directory (or `$VISWARP_SHARED_DATA`, or `../shared/data` beside the
//! workspace) and a [`SharedFile`]. Leaves: the verified bytes, or an error that names
//! the file and what is wrong (missing, or other bytes). One loader for the mocap suite,
//! the engine tests and the end-to-end tests; the files are never copied into the
//! repository.
use crate::error::{EngineError, Input, Result};
use crate::scene::library::sha256_hex;
use std::path::{Path, PathBuf};

/// A third-party file of `../shared/data`, with its SHA-256.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SharedFile {
    pub path: &'static str,
    pub sha256: &'static str,
}

impl SharedFile {
    /// Every file, in a fixed order.
    pub const ALL: [SharedFile; 4] = [CESIUM_MAN, ROBOT_EXPRESSIVE, CMU_13_26, CMU_131_01];

    /// The file at this path below the directory (e.g. `cesiumman-khronos-ccby/CesiumMan.glb`).
    pub fn by_path(path: &str) -> Option<SharedFile> {
        SharedFile::ALL.into_iter().find(|f| f.path == path)
    }

    /// Its file name.
    pub fn name(&self) -> &'static str {
        self.path.rsplit('/').next().unwrap_or(self.path)
    }
}

pub const CESIUM_MAN: SharedFile = SharedFile {
    path: "cesiumman-khronos-ccby/CesiumMan.glb",
    sha256: "b7001eaeea8254bd44773bcd247e78696d94169388fbb2a1800fc69434e777d9",
};
pub const ROBOT_EXPRESSIVE: SharedFile = SharedFile {
    path: "robotexpressive-quaternius-cc0/RobotExpressive.glb",
    sha256: "ce53b38691f9da866ffc99235ae7d6d38ed0e53c7244a9cab7fd14c8b187c840",
};
pub const CMU_13_26: SharedFile = SharedFile {
    path: "cmu-mocap-13_26-via-gz-common/13_26.bvh",
    sha256: "73ac49cfdb65ac0c85a4a931c2c408720ec7e125f2753a68d64e5f0322c3cab4",
};
pub const CMU_131_01: SharedFile = SharedFile {
    path: "cmu-mocap-131_01-via-bvh11/131_01.bvh",
    sha256: "525a261b085d44ea302205f7bbdf824c20ca8256b9e0797aeae43183326fce27",
};

/// The `../shared/data` directory.
#[derive(Clone, Debug)]
pub struct SharedData {
    pub dir: PathBuf,
}

impl SharedData {
    /// `dir`, else `$VISWARP_SHARED_DATA`, else `../shared/data` beside the workspace.
    pub fn locate(dir: Option<&Path>) -> SharedData {
        let dir = dir.map(Path::to_path_buf).unwrap_or_else(|| {
            std::env::var_os("VISWARP_SHARED_DATA")
                .map(PathBuf::from)
                .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
        });
        SharedData { dir }
    }

    /// The file's bytes, checked against its SHA-256.
    pub fn read(&self, file: SharedFile) -> Result<Vec<u8>> {
        let path = self.dir.join(file.path);
        let bytes = std::fs::read(&path).map_err(|e| {
            EngineError::not_found(Input::SharedData, format!("{}: {e}", path.display()))
        })?;
        let got = sha256_hex(&bytes);
        if got != file.sha256 {
            return Err(EngineError::invalid(
                Input::SharedData,
                format!(
                    "{}: SHA-256 {got}, expected {} (a different file)",
                    path.display(),
                    file.sha256
                ),
            ));
        }
        Ok(bytes)
    }

    /// For tests: the located directory when every one of `files` is there. A missing
    /// file fails (panics) under `CI`, which has them all; elsewhere this is `None`,
    /// with the reason printed, and the caller skips.
    pub fn for_tests(files: &[SharedFile]) -> Option<SharedData> {
        let data = SharedData::locate(None);
        if let Some(f) = files.iter().find(|f| !data.dir.join(f.path).is_file()) {
            let full = data.dir.join(f.path);
            assert!(
                std::env::var_os("CI").is_none(),
                "{} is missing; CI must have it",
                full.display()
            );
            println!("skipping: {} not found", full.display());
            return None;
        }
        Some(data)
    }

    /// Whether every file is present (not checked).
    pub fn present(&self) -> bool {
        SharedFile::ALL
            .iter()
            .all(|f| self.dir.join(f.path).is_file())
    }
}

/// For tests: the verified bytes of the shared file at `path` (its path below the
/// directory), or `None` where [`SharedData::for_tests`] skips. Other bytes always fail.
pub fn test_bytes(path: &str) -> Option<Vec<u8>> {
    let file = SharedFile::by_path(path).unwrap_or_else(|| panic!("{path}: not a shared file"));
    let data = SharedData::for_tests(&[file])?;
    Some(data.read(file).unwrap_or_else(|e| panic!("{e}")))
}
