//! BVH import: any bytes give a clip asset or an error, never a panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;
use viswarp_engine::scene::library::{import_asset_with, AssetFormat, ImportOptions};

fuzz_target!(|data: &[u8]| {
    let _ = import_asset_with(
        "fuzz.bvh",
        data,
        false,
        AssetFormat::Bvh,
        ImportOptions::default(),
    );
});
