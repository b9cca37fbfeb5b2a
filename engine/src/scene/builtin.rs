//! The built-in assets, embedded in the binary so a fresh `cargo run` serves them.
//!
//! The files are made by `cargo run -p viswarp-assets` (deterministic; see assets/).

/// An embedded file.
pub struct BuiltinFile {
    pub name: &'static str,
    pub bytes: &'static [u8],
}

macro_rules! builtin {
    ($($name:literal),* $(,)?) => {
        &[$(BuiltinFile { name: $name, bytes: include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/builtin/", $name)) }),*]
    };
}

/// Every built-in asset file, in a fixed order.
pub const FILES: &[BuiltinFile] = builtin!(
    "character.glb",
    "tablet.glb",
    "env_open_room.glb",
    "env_pillar.glb",
    "env_fence.glb",
    "env_dim_room.glb",
    "env_office.glb",
);

/// The built-in scene descriptors (JSON array of `SceneDescriptor`).
pub const SCENES_JSON: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../assets/builtin/scenes.json"
));
