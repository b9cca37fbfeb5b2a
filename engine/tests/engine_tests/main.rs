//! The viswarp-engine test harness (one binary): exact-answer engine tests, malformed
//! input, the layering rule, and the real-mocap scenarios.
mod bvh;
mod cancel;
mod control;
mod exact;
mod export;
mod features;
mod fuzz_corpus;
mod import;
mod layering;
mod malformed;
mod mocap;
mod morph;
mod retarget;
mod roles;
mod scenarios;
mod scene;
mod step;
mod subset;
mod units;

/// A third-party asset of `../shared/data` by its path there, checked by SHA-256: a
/// failure under `CI` when missing, else `None` and the caller skips.
pub use viswarp_engine::shared_data::test_bytes as shared;
