//! The viswarp-assets test harness (one binary): byte-identical regeneration, glTF
//! facts of every file, and placement checks of poses, props and occluders.
mod gltf_facts;
mod placement;
mod regenerate;
