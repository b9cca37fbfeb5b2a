//! The one-way house (docs/design.md §6, "Layering"): the workspace's crates depend on
//! each other in one order and the engine knows no gRPC; inside the engine every
//! `crate::<module>` reference points to a module of a lower layer than its own, and
//! the files of a module import each other without cycles. A new edge against the order
//! fails these tests. Known exceptions would be listed with their reason, and fail the
//! test when they disappear so the list stays true.
use std::collections::BTreeSet;
use std::path::Path;

/// Modules from the bottom layer up; a module may import only modules listed before it.
const LAYERS: &[&str] = &[
    "error",
    "cancel",
    "ms",
    "TestRng",
    "on_pool_worker",
    "trace",
    "features",
    "control",
    "rig",
    "scene",
    "export",
    "eval",
    "session",
    "shared_data",
    "scenarios",
];

/// Known edges against the order, with why they are still here (none: the role map
/// moved from `scene` into `rig`).
const KNOWN: &[(&str, &str, &str)] = &[];

/// The source without comment lines (doc links name modules without importing them).
fn code(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn rs_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn layering_engine_modules_import_only_lower_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rs_files(&src, &mut files);
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut edges = BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_str()
            .unwrap();
        // Binaries and the crate root may use everything.
        if first == "bin" || first == "main.rs" || first == "lib.rs" {
            continue;
        }
        let module = first.trim_end_matches(".rs");
        let Some(own) = rank(module) else {
            panic!(
                "{}: module '{module}' has no layer in LAYERS",
                rel.display()
            );
        };
        let text = code(&std::fs::read_to_string(f).unwrap());
        for (i, _) in text.match_indices("crate::") {
            let name: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let Some(theirs) = rank(&name) else {
                panic!("{}: crate::{name} has no layer in LAYERS", rel.display());
            };
            if theirs > own {
                edges.insert((module.to_string(), name));
            }
        }
    }
    let known: BTreeSet<(String, String)> = KNOWN
        .iter()
        .map(|(a, b, _)| (a.to_string(), b.to_string()))
        .collect();
    let new: Vec<_> = edges.difference(&known).collect();
    assert!(
        new.is_empty(),
        "imports against the layer order (importer → imported): {new:?}"
    );
    let gone: Vec<_> = known.difference(&edges).collect();
    assert!(gone.is_empty(), "fixed, remove from KNOWN: {gone:?}");
    println!(
        "{} files, layers {LAYERS:?}, known exceptions: {:?}",
        files.len(),
        KNOWN.iter().map(|k| k.2).collect::<Vec<_>>()
    );
}

/// Within each module directory, nested ones too, the files (its submodules; `mod.rs` is
/// the module's face and only re-exports) import each other without cycles.
#[test]
fn layering_submodules_form_no_cycles() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    fn dirs(d: &Path, out: &mut Vec<std::path::PathBuf>) {
        for entry in std::fs::read_dir(d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                out.push(p.clone());
                dirs(&p, out);
            }
        }
    }
    let mut all = Vec::new();
    dirs(&src, &mut all);
    let mut checked = 0;
    for dir in all {
        // `rig/roles` → `rig::roles`, the path `crate::…` imports name.
        let top = dir
            .strip_prefix(&src)
            .unwrap()
            .components()
            .map(|c| c.as_os_str().to_str().unwrap())
            .collect::<Vec<_>>()
            .join("::");
        let mut names = Vec::new();
        for f in std::fs::read_dir(&dir).unwrap() {
            let p = f.unwrap().path();
            let stem = p.file_stem().unwrap().to_str().unwrap().to_string();
            if p.extension().is_some_and(|e| e == "rs") && stem != "mod" {
                names.push(stem);
            }
        }
        let edges: Vec<Vec<usize>> = names
            .iter()
            .map(|n| {
                let text = code(&std::fs::read_to_string(dir.join(format!("{n}.rs"))).unwrap());
                names
                    .iter()
                    .enumerate()
                    .filter(|(_, m)| *m != n)
                    .filter(|(_, m)| {
                        [format!("super::{m}"), format!("crate::{top}::{m}")]
                            .iter()
                            .any(|pat| {
                                text.match_indices(pat.as_str()).any(|(i, _)| {
                                    let after = text[i + pat.len()..].chars().next();
                                    !after.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
                                })
                            })
                    })
                    .map(|(k, _)| k)
                    .collect()
            })
            .collect();
        // Depth-first search for a back edge.
        fn visit(k: usize, edges: &[Vec<usize>], state: &mut [u8], path: &mut Vec<usize>) -> bool {
            state[k] = 1;
            path.push(k);
            for &j in &edges[k] {
                if state[j] == 1 {
                    path.push(j);
                    return true;
                }
                if state[j] == 0 && visit(j, edges, state, path) {
                    return true;
                }
            }
            path.pop();
            state[k] = 2;
            false
        }
        let mut state = vec![0u8; names.len()];
        for k in 0..names.len() {
            let mut path = Vec::new();
            if state[k] == 0 && visit(k, &edges, &mut state, &mut path) {
                let cycle: Vec<&str> = path.iter().map(|&i| names[i].as_str()).collect();
                panic!("{top}: submodules import in a cycle: {}", cycle.join(" → "));
            }
        }
        checked += names.len();
    }
    assert!(checked > 20, "only {checked} submodules found");
}

/// The workspace's crates from the bottom up, each with the workspace crates it may
/// depend on (normal dependencies; tests and benches may use more).
const CRATES: &[(&str, &[&str])] = &[
    ("viswarp-assets", &[]),
    ("viswarp-proto", &[]),
    ("viswarp-engine", &["viswarp-assets"]),
    ("viswarp-server", &["viswarp-proto", "viswarp-engine"]),
    ("viswarp-client", &["viswarp-proto"]),
    ("viswarp-scenarios", &["viswarp-engine"]),
    (
        "viswarp-cli",
        &[
            "viswarp-proto",
            "viswarp-client",
            "viswarp-server",
            "viswarp-engine",
        ],
    ),
    (
        "viswarp-e2e",
        &[
            "viswarp-proto",
            "viswarp-client",
            "viswarp-server",
            "viswarp-engine",
        ],
    ),
    // cargo-fuzz targets (their own workspace, built with nightly).
    ("viswarp-fuzz", &["viswarp-engine", "viswarp-server"]),
];

/// What the engine must not depend on: it knows no requests, transports or runtimes.
const NOT_IN_ENGINE: &[&str] = &[
    "tonic",
    "prost",
    "tokio",
    "hyper",
    "tower",
    "http",
    "viswarp-proto",
];

/// The package name and `[dependencies]` names of a Cargo.toml (dev and build
/// dependencies excluded).
fn manifest(path: &Path) -> (String, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut section = String::new();
    let (mut name, mut deps) = (String::new(), Vec::new());
    for line in text.lines().map(str::trim) {
        if line.starts_with('[') {
            section = line.trim_matches(['[', ']']).to_string();
            continue;
        }
        let Some((key, value)) = line.split_once('=') else {
            continue;
        };
        let key = key.trim();
        if section == "package" && key == "name" {
            name = value.trim().trim_matches('"').to_string();
        } else if section == "dependencies" {
            deps.push(key.split('.').next().unwrap().trim().to_string());
        }
    }
    (name, deps)
}

#[test]
fn layering_crates_depend_one_way_and_the_engine_knows_no_grpc() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut seen = 0;
    for dir in std::fs::read_dir(&root).unwrap() {
        let toml = dir.unwrap().path().join("Cargo.toml");
        if !toml.is_file() {
            continue;
        }
        let (name, deps) = manifest(&toml);
        let Some((_, allowed)) = CRATES.iter().find(|(c, _)| *c == name) else {
            panic!("{}: crate '{name}' has no place in CRATES", toml.display());
        };
        for d in deps.iter().filter(|d| d.starts_with("viswarp-")) {
            assert!(
                allowed.contains(&d.as_str()),
                "{name} depends on {d}, against the crate order {CRATES:?}"
            );
        }
        if name == "viswarp-engine" {
            for d in &deps {
                assert!(
                    !NOT_IN_ENGINE
                        .iter()
                        .any(|bad| d == bad || d.starts_with(&format!("{bad}-"))),
                    "the engine depends on {d}: it must know no gRPC, transport or runtime"
                );
            }
            println!("viswarp-engine depends on {deps:?}");
        }
        seen += 1;
    }
    assert_eq!(seen, CRATES.len(), "every crate of CRATES was found");
}
