//! glTF / GLB import: any bytes give an asset or an error, never a panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;
use viswarp_engine::scene::library::{import_asset_with, AssetFormat, ImportOptions};

fuzz_target!(|data: &[u8]| {
    let format = if data.starts_with(b"glTF") {
        AssetFormat::Glb
    } else {
        AssetFormat::Gltf
    };
    let _ = import_asset_with("fuzz", data, false, format, ImportOptions::default());
});
