//! The viswarp-server test harness (one binary): exact-answer engine tests and the
//! in-process `serve` lifecycle.
mod bvh;
mod control;
mod exact;
mod export;
mod features;
mod import;
mod layering;
mod malformed;
mod mocap;
mod retarget;
mod roles;
mod scenarios;
mod serve;
mod step;
mod units;

/// A third-party asset of `../shared/data` by its path there, checked by SHA-256.
/// Missing: a failure under `CI` (which has the files), elsewhere `None` with the reason
/// printed, and the caller skips. Present with other bytes: always a failure.
pub fn shared(path: &str) -> Option<Vec<u8>> {
    use viswarp_server::shared_data::{SharedData, SharedFile};
    let file = SharedFile::by_path(path).unwrap_or_else(|| panic!("{path}: not a shared file"));
    let data = SharedData::locate(None);
    let full = data.dir.join(file.path);
    if !full.is_file() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{} is missing; CI must have it",
            full.display()
        );
        println!("skipping: {} not found", full.display());
        return None;
    }
    Some(data.read(file).unwrap_or_else(|e| panic!("{e}")))
}
