//! Malformed glTF/GLB uploads through the full import path (`import_asset_with`): every
//! case must come back as an `Err` whose message names what is wrong — never a panic,
//! a hang or a silently accepted file. Inputs are built programmatically: a small
//! hand-made skinned rig (as `.gltf` with a base64 `data:` buffer, or as `.glb`) and the
//! built-in `tablet.glb` / `character.glb`, edited through their JSON and BIN chunks.
use serde_json::{json, Value};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};
use viswarp_engine::scene::builtin::FILES;
use viswarp_engine::scene::library::{import_asset_with, AssetFormat, AssetRecord, ImportOptions};

// ---------------------------------------------------------------------------------
// GLB / glTF building blocks
// ---------------------------------------------------------------------------------

/// A glTF document as JSON plus the bytes of buffer 0.
#[derive(Clone)]
struct Doc {
    json: Value,
    bin: Vec<u8>,
}

const F32: u32 = 5126;
const U16: u32 = 5123;
const U32: u32 = 5125;

fn builtin(name: &str) -> &'static [u8] {
    FILES
        .iter()
        .find(|f| f.name == name)
        .unwrap_or_else(|| panic!("no built-in {name}"))
        .bytes
}

fn u32_at(b: &[u8], o: usize) -> usize {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize
}

/// Splits a GLB into its JSON chunk (parsed) and BIN chunk (without padding beyond
/// what the chunk holds).
fn split_glb(bytes: &[u8]) -> Doc {
    assert_eq!(&bytes[..4], b"glTF", "not a GLB");
    assert_eq!(u32_at(bytes, 4), 2, "GLB version");
    assert_eq!(u32_at(bytes, 8), bytes.len(), "GLB header length");
    let json_len = u32_at(bytes, 12);
    assert_eq!(&bytes[16..20], b"JSON");
    let json = serde_json::from_slice(&bytes[20..20 + json_len]).expect("GLB JSON chunk");
    let o = 20 + json_len;
    let bin = if bytes.len() >= o + 8 {
        assert_eq!(&bytes[o + 4..o + 8], b"BIN\0");
        let n = u32_at(bytes, o);
        bytes[o + 8..o + 8 + n].to_vec()
    } else {
        Vec::new()
    };
    Doc { json, bin }
}

fn base64(data: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(A[(n >> (18 - 6 * k)) as usize & 63] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn components(ty: &str) -> usize {
    match ty {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" => 4,
        "MAT4" => 16,
        _ => panic!("type {ty}"),
    }
}

impl Doc {
    fn empty() -> Doc {
        Doc {
            json: json!({
                "asset": {"version": "2.0"},
                "buffers": [{"byteLength": 0}],
                "bufferViews": [],
                "accessors": [],
            }),
            bin: Vec::new(),
        }
    }

    /// Reassembles a GLB: chunk lengths padded to 4 (JSON with spaces, BIN with zeros),
    /// header length = file length.
    fn glb(&self) -> Vec<u8> {
        let mut json = serde_json::to_vec(&self.json).unwrap();
        while !json.len().is_multiple_of(4) {
            json.push(b' ');
        }
        let mut bin = self.bin.clone();
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let total = 12 + 8 + json.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&json);
        if !bin.is_empty() {
            out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
            out.extend_from_slice(b"BIN\0");
            out.extend_from_slice(&bin);
        }
        assert_eq!(out.len(), total);
        out
    }

    /// A self-contained `.gltf`: buffer 0 becomes a base64 `data:` URI (unless it already
    /// has a URI).
    fn gltf(&self) -> Vec<u8> {
        let mut j = self.json.clone();
        if let Some(b0) = j["buffers"].get_mut(0) {
            if b0.get("uri").is_none() && !self.bin.is_empty() {
                b0["uri"] = json!(format!(
                    "data:application/octet-stream;base64,{}",
                    base64(&self.bin)
                ));
            }
        }
        serde_json::to_vec_pretty(&j).unwrap()
    }

    fn push(&mut self, key: &str, v: Value) -> usize {
        if self.json.get(key).is_none() {
            self.json[key] = json!([]);
        }
        let a = self.json[key].as_array_mut().unwrap();
        a.push(v);
        a.len() - 1
    }

    /// Appends bytes (4-aligned) to buffer 0 as a new buffer view.
    fn add_view(&mut self, data: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(data);
        self.json["buffers"][0]["byteLength"] = json!(self.bin.len());
        self.push(
            "bufferViews",
            json!({"buffer": 0, "byteOffset": offset, "byteLength": data.len()}),
        )
    }

    fn add_accessor(&mut self, data: &[u8], component: u32, ty: &str, count: usize) -> usize {
        let view = self.add_view(data);
        self.push(
            "accessors",
            json!({"bufferView": view, "componentType": component, "count": count, "type": ty}),
        )
    }

    fn f32s(&mut self, vals: &[f32], ty: &str) -> usize {
        let n = components(ty);
        assert_eq!(vals.len() % n, 0);
        let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = self.add_accessor(&bytes, F32, ty, vals.len() / n);
        if ty == "VEC3" {
            // POSITION needs min/max; JSON cannot hold non-finite numbers, so those are 0.
            let fin = |v: f32| if v.is_finite() { v } else { 0.0 };
            let mut lo = [f32::MAX; 3];
            let mut hi = [f32::MIN; 3];
            for p in vals.chunks(3) {
                for k in 0..3 {
                    lo[k] = lo[k].min(fin(p[k]));
                    hi[k] = hi[k].max(fin(p[k]));
                }
            }
            self.json["accessors"][a]["min"] = json!(lo);
            self.json["accessors"][a]["max"] = json!(hi);
        }
        if ty == "SCALAR" {
            let lo = vals
                .iter()
                .copied()
                .map(|v| if v.is_finite() { v } else { 0.0 });
            let hi = lo.clone();
            self.json["accessors"][a]["min"] = json!([lo.fold(f32::MAX, f32::min)]);
            self.json["accessors"][a]["max"] = json!([hi.fold(f32::MIN, f32::max)]);
        }
        a
    }

    fn u16s(&mut self, vals: &[u16], ty: &str) -> usize {
        let n = components(ty);
        let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.add_accessor(&bytes, U16, ty, vals.len() / n)
    }

    /// Byte offset in `bin` of accessor `a`'s first element.
    fn data_offset(&self, a: usize) -> usize {
        let acc = &self.json["accessors"][a];
        let view = &self.json["bufferViews"][acc["bufferView"].as_u64().unwrap() as usize];
        view["byteOffset"].as_u64().unwrap_or(0) as usize
            + acc["byteOffset"].as_u64().unwrap_or(0) as usize
    }

    /// Overwrites float component `k` (counted over the whole accessor) of accessor `a`.
    fn set_f32(&mut self, a: usize, k: usize, v: f32) {
        let o = self.data_offset(a) + 4 * k;
        self.bin[o..o + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn set_u16(&mut self, a: usize, k: usize, v: u16) {
        let o = self.data_offset(a) + 2 * k;
        self.bin[o..o + 2].copy_from_slice(&v.to_le_bytes());
    }

    fn set_u32(&mut self, a: usize, k: usize, v: u32) {
        let o = self.data_offset(a) + 4 * k;
        self.bin[o..o + 4].copy_from_slice(&v.to_le_bytes());
    }

    /// The first accessor index that `pick` selects from the named JSON path.
    fn acc(&self, pointer: &str) -> usize {
        self.json
            .pointer(pointer)
            .and_then(Value::as_u64)
            .unwrap_or_else(|| panic!("no accessor at {pointer}")) as usize
    }
}

// Accessors of the rig, in creation order.
const POS: usize = 0;
const IDX: usize = 1;
const JNT: usize = 2;
const WGT: usize = 3;
const IBM: usize = 4;
const TIMES: usize = 5;
const ROT: usize = 6;
const TRA: usize = 7;

/// A small valid skinned rig:
/// node 0 `root` → [1 `bone_a` → [2 `bone_b`], 3 `skinned` (mesh 0, skin 0)];
/// skin 0 joints [1, 2]; mesh 0 `blade` is a 4-vertex quad (2 triangles) whose lower
/// vertices follow bone_a and upper ones blend both bones; animation 0 `bend` rotates
/// bone_b and translates bone_a over 3 keys.
fn rig() -> Doc {
    let mut d = Doc::empty();
    let pos = d.f32s(&[0., 0., 0., 1., 0., 0., 1., 2., 0., 0., 2., 0.], "VEC3");
    let idx = d.u16s(&[0, 1, 2, 0, 2, 3], "SCALAR");
    let jnt = d.u16s(&[0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0], "VEC4");
    let wgt = d.f32s(
        &[
            1., 0., 0., 0., 1., 0., 0., 0., 0.5, 0.5, 0., 0., 0.5, 0.5, 0., 0.,
        ],
        "VEC4",
    );
    let mut ibm = Vec::new();
    for y in [-1.0f32, -2.0] {
        ibm.extend_from_slice(&[
            1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., y, 0., 1.,
        ]);
    }
    let ibm = d.f32s(&ibm, "MAT4");
    let times = d.f32s(&[0.0, 0.5, 1.0], "SCALAR");
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let rot = d.f32s(&[0., 0., 0., 1., 0., 0., h, h, 0., 0., 0., 1.], "VEC4");
    let tra = d.f32s(&[0., 1., 0., 0., 1.5, 0., 0., 1., 0.], "VEC3");
    assert_eq!(
        [pos, idx, jnt, wgt, ibm, times, rot, tra],
        [POS, IDX, JNT, WGT, IBM, TIMES, ROT, TRA]
    );
    d.json["nodes"] = json!([
        {"name": "root", "children": [1, 3]},
        {"name": "bone_a", "translation": [0.0, 1.0, 0.0], "children": [2]},
        {"name": "bone_b", "translation": [0.0, 1.0, 0.0]},
        {"name": "skinned", "mesh": 0, "skin": 0},
    ]);
    d.json["skins"] = json!([{"joints": [1, 2], "inverseBindMatrices": IBM}]);
    d.json["materials"] =
        json!([{"name": "mat", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1.0]}}]);
    d.json["meshes"] = json!([{"name": "blade", "primitives": [{
        "attributes": {"POSITION": POS, "JOINTS_0": JNT, "WEIGHTS_0": WGT},
        "indices": IDX, "material": 0, "mode": 4
    }]}]);
    d.json["animations"] = json!([{
        "name": "bend",
        "samplers": [
            {"input": TIMES, "output": ROT, "interpolation": "LINEAR"},
            {"input": TIMES, "output": TRA, "interpolation": "LINEAR"},
        ],
        "channels": [
            {"sampler": 0, "target": {"node": 2, "path": "rotation"}},
            {"sampler": 1, "target": {"node": 1, "path": "translation"}},
        ],
    }]);
    d.json["scenes"] = json!([{"name": "rig", "nodes": [0]}]);
    d.json["scene"] = json!(0);
    d
}

// ---------------------------------------------------------------------------------
// The harness
// ---------------------------------------------------------------------------------

type Check = Box<dyn Fn(&AssetRecord) -> Result<(), String>>;

enum Expect {
    /// `Err` whose message contains, case-insensitively, at least one word of every group.
    Err(Vec<Vec<&'static str>>),
    /// `Ok`, and the check passes.
    Ok(Check),
}

struct Case {
    name: String,
    bytes: Vec<u8>,
    format: AssetFormat,
    expect: Expect,
}

/// `err(&["accessor", "bufferView|buffer view"])`: every entry is a group of
/// `|`-separated alternatives.
fn err(groups: &[&'static str]) -> Expect {
    Expect::Err(groups.iter().map(|g| g.split('|').collect()).collect())
}

fn ok(check: impl Fn(&AssetRecord) -> Result<(), String> + 'static) -> Expect {
    Expect::Ok(Box::new(check))
}

fn gltf_case(name: &str, doc: &Doc, expect: Expect) -> Case {
    Case {
        name: format!("{name} (.gltf)"),
        bytes: doc.gltf(),
        format: AssetFormat::Gltf,
        expect,
    }
}

fn glb_case(name: &str, bytes: Vec<u8>, expect: Expect) -> Case {
    Case {
        name: format!("{name} (.glb)"),
        bytes,
        format: AssetFormat::Glb,
        expect,
    }
}

/// The rig edited by `edit`, as `.gltf`.
fn rig_case(name: &str, edit: impl FnOnce(&mut Doc), expect: Expect) -> Case {
    let mut d = rig();
    edit(&mut d);
    gltf_case(name, &d, expect)
}

/// The rig edited by `edit`, both as `.gltf` and as `.glb`.
fn rig_cases(name: &str, edit: impl FnOnce(&mut Doc), expect: &[&'static str]) -> [Case; 2] {
    let mut d = rig();
    edit(&mut d);
    [
        gltf_case(name, &d, err(expect)),
        glb_case(name, d.glb(), err(expect)),
    ]
}

const SLOW: Duration = Duration::from_secs(5);

/// Runs every case under `catch_unwind`; reports all failures (panics by case name) at once.
fn run(cases: impl IntoIterator<Item = Case>) {
    let mut failures = Vec::new();
    let mut n = 0;
    for case in cases {
        n += 1;
        let t0 = Instant::now();
        let result = catch_unwind(AssertUnwindSafe(|| {
            import_asset_with(
                &case.name,
                &case.bytes,
                false,
                case.format,
                ImportOptions::default(),
            )
        }));
        let dt = t0.elapsed();
        let outcome = match result {
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                Err(format!("PANICKED: {msg}"))
            }
            Ok(Ok(rec)) => match &case.expect {
                Expect::Ok(check) => check(&rec).map(|()| "ok".to_owned()),
                Expect::Err(_) => Err(format!(
                    "imported without error ({} joints, {} meshes, {} triangles)",
                    rec.imported.skeleton.len(),
                    rec.imported.meshes.len(),
                    rec.triangle_count()
                )),
            },
            Ok(Err(e)) => {
                let msg = e.to_string();
                match &case.expect {
                    Expect::Ok(_) => Err(format!("unexpected error: {msg}")),
                    Expect::Err(groups) => {
                        let lower = msg.to_lowercase();
                        let missing: Vec<String> = groups
                            .iter()
                            .filter(|g| !g.iter().any(|w| lower.contains(&w.to_lowercase())))
                            .map(|g| g.join("|"))
                            .collect();
                        if matches!(e, viswarp_engine::error::EngineError::Import(_))
                            && missing.is_empty()
                        {
                            Ok(format!("Err: {msg}"))
                        } else {
                            Err(format!(
                                "error {msg:?} ({e:?}) lacks {missing:?} or is not an import error"
                            ))
                        }
                    }
                }
            }
        };
        let outcome = match outcome {
            Ok(_) if dt > SLOW => Err(format!("took {dt:?}")),
            o => o,
        };
        match outcome {
            Ok(s) => println!("[pass] {}: {s}", case.name),
            Err(s) => {
                println!("[FAIL] {}: {s}", case.name);
                failures.push(format!("{}: {s}", case.name));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {n} malformed-input cases failed:\n  {}",
        failures.len(),
        failures.join("\n  ")
    );
}

// ---------------------------------------------------------------------------------
// The cases
// ---------------------------------------------------------------------------------

#[test]
fn malformed_base_rig_is_valid() {
    let check = |rec: &AssetRecord| {
        let a = &rec.imported;
        if a.skeleton.names != ["root", "bone_a", "bone_b", "skinned"] {
            return Err(format!("skeleton {:?}", a.skeleton.names));
        }
        if a.meshes.len() != 1 || a.meshes[0].triangles.len() != 2 {
            return Err("mesh".into());
        }
        if a.clips.len() != 1 || a.clips[0].tracks.len() != 2 || a.clips[0].duration != 1.0 {
            return Err("clip".into());
        }
        if a.skin_joints != [1, 2] {
            return Err(format!("skin joints {:?}", a.skin_joints));
        }
        if rec.character.is_none() {
            return Err("no character".into());
        }
        Ok(())
    };
    let d = rig();
    let check2 = check;
    run([
        gltf_case("base rig", &d, ok(check)),
        glb_case("base rig", d.glb(), ok(check2)),
        glb_case(
            "built-in tablet",
            builtin("tablet.glb").to_vec(),
            ok(|_| Ok(())),
        ),
        glb_case(
            "built-in character round trip",
            split_glb(builtin("character.glb")).glb(),
            ok(|r| match r.character {
                Some(_) => Ok(()),
                None => Err("no character".into()),
            }),
        ),
    ]);
}

#[test]
fn malformed_truncated_files() {
    let mut cases = Vec::new();
    for name in ["tablet.glb", "character.glb"] {
        let full = builtin(name);
        let json_len = u32_at(full, 12);
        let bin_start = 20 + json_len + 8;
        let cuts = [
            ("empty", 0),
            ("inside magic", 3),
            ("inside header", 8),
            ("header only", 12),
            ("inside JSON chunk header", 16),
            ("JSON chunk header only", 20),
            ("inside JSON", 20 + json_len / 2),
            ("JSON without BIN", 20 + json_len),
            ("inside BIN chunk header", 20 + json_len + 4),
            ("BIN chunk header only", bin_start),
            ("inside BIN", bin_start + (full.len() - bin_start) / 2),
            ("last byte missing", full.len() - 1),
        ];
        for (what, at) in cuts {
            let expect = if at < 4 {
                // Not even the magic: parsed as (broken) JSON.
                err(&["EOF|expected"])
            } else {
                err(&["truncated", "bytes"])
            };
            cases.push(glb_case(
                &format!("{name} cut {what} at {at}"),
                full[..at].to_vec(),
                expect,
            ));
        }
        // The header declares fewer bytes than a header; and more than the file.
        for (what, len) in [("0", 0u32), ("11", 11), ("file + 4", full.len() as u32 + 4)] {
            let mut b = full.to_vec();
            b[8..12].copy_from_slice(&len.to_le_bytes());
            cases.push(glb_case(
                &format!("{name} header length {what}"),
                b,
                err(&["GLB", "length|truncated"]),
            ));
        }
        // Chunk lengths beyond the file.
        let mut b = full.to_vec();
        b[12..16].copy_from_slice(&(full.len() as u32).to_le_bytes());
        cases.push(glb_case(
            &format!("{name} JSON chunk length too large"),
            b,
            err(&["JSON"]),
        ));
        let mut b = full.to_vec();
        let o = 20 + json_len;
        b[o..o + 4].copy_from_slice(&(full.len() as u32).to_le_bytes());
        cases.push(glb_case(
            &format!("{name} BIN chunk length too large"),
            b,
            err(&["BIN"]),
        ));
        // A consistent GLB whose BIN chunk is shorter than the buffer it holds.
        let mut d = split_glb(full);
        d.bin.truncate(d.bin.len() / 2);
        cases.push(glb_case(
            &format!("{name} BIN chunk shorter than buffer 0"),
            d.glb(),
            err(&["buffer 0|buffer"]),
        ));
        // Wrong version, wrong chunk type.
        let mut b = full.to_vec();
        b[4] = 1;
        cases.push(glb_case(&format!("{name} version 1"), b, err(&["version"])));
        let mut b = full.to_vec();
        b[16..20].copy_from_slice(b"BIN\0");
        cases.push(glb_case(
            &format!("{name} first chunk is BIN"),
            b,
            err(&["chunk"]),
        ));
        // Garbage JSON inside a well-formed container.
        let mut b = full.to_vec();
        for x in &mut b[20..20 + json_len.min(40)] {
            *x = b'#';
        }
        cases.push(glb_case(
            &format!("{name} JSON chunk is not JSON"),
            b,
            err(&["expected|JSON|invalid|syntax|at line"]),
        ));
    }
    // The .gltf text cut short.
    let text = rig().gltf();
    for at in [1, text.len() / 3, text.len() - 2] {
        cases.push(Case {
            name: format!("rig .gltf cut at {at}"),
            bytes: text[..at].to_vec(),
            format: AssetFormat::Gltf,
            expect: err(&["EOF|expected|JSON|line"]),
        });
    }
    run(cases);
}

#[test]
fn malformed_wrong_counts() {
    let mut cases = Vec::new();
    cases.extend(rig_cases(
        "POSITION count larger than its buffer view",
        |d| d.json["accessors"][POS]["count"] = json!(5),
        &["accessor 0", "POSITION", "buffer view|bufferView"],
    ));
    cases.extend(rig_cases(
        "POSITION byteOffset past its buffer view",
        |d| d.json["accessors"][POS]["byteOffset"] = json!(40),
        &["accessor 0", "buffer view|bufferView"],
    ));
    cases.extend(rig_cases(
        "index accessor count larger than its buffer view",
        |d| d.json["accessors"][IDX]["count"] = json!(9),
        &["accessor 1", "indices", "buffer view|bufferView"],
    ));
    cases.extend(rig_cases(
        "index past the vertex count",
        |d| d.set_u16(IDX, 4, 4),
        &["blade", "index 4", "vertex count 4"],
    ));
    cases.extend(rig_cases(
        "index count not a multiple of 3",
        |d| d.json["accessors"][IDX]["count"] = json!(5),
        &["blade", "multiple of 3"],
    ));
    cases.extend(rig_cases(
        "JOINTS_0 count differs from POSITION",
        |d| d.json["accessors"][JNT]["count"] = json!(3),
        &["blade", "JOINTS_0"],
    ));
    cases.extend(rig_cases(
        "WEIGHTS_0 count differs from POSITION",
        |d| d.json["accessors"][WGT]["count"] = json!(2),
        &["blade", "WEIGHTS_0"],
    ));
    cases.extend(rig_cases(
        "animation sampler input and output counts differ",
        |d| d.json["accessors"][ROT]["count"] = json!(2),
        &["animation 0", "3 keys but 2 values"],
    ));
    cases.extend(rig_cases(
        "animation output with more values than keys",
        |d| d.json["accessors"][TIMES]["count"] = json!(2),
        &["animation 0", "2 keys but 3 values"],
    ));
    cases.extend(rig_cases(
        "skin with fewer inverse bind matrices than joints",
        |d| d.json["accessors"][IBM]["count"] = json!(1),
        &["skin 0", "fewer inverse bind matrices"],
    ));
    cases.extend(rig_cases(
        "accessor count 0",
        |d| d.json["accessors"][POS]["count"] = json!(0),
        &["accessor 0", "count 0|no elements|empty"],
    ));
    cases.extend(rig_cases(
        "animation input count 0",
        |d| d.json["accessors"][TIMES]["count"] = json!(0),
        &["accessor 5", "count 0|no elements|empty"],
    ));
    cases.extend(rig_cases(
        "byteStride smaller than a POSITION element",
        |d| d.json["bufferViews"][0]["byteStride"] = json!(4),
        &["accessor 0", "stride"],
    ));
    cases.extend(rig_cases(
        "buffer view past the end of its buffer",
        |d| d.json["bufferViews"][0]["byteLength"] = json!(100_000),
        &["buffer view 0|bufferView 0|bufferViews[0]", "buffer"],
    ));
    cases.extend(rig_cases(
        "buffer view offset past the end of its buffer",
        |d| d.json["bufferViews"][2]["byteOffset"] = json!(1 << 20),
        &["buffer view 2|bufferView 2|bufferViews[2]", "buffer"],
    ));
    // Wrong accessor types where the reader expects one layout.
    cases.extend(rig_cases(
        "POSITION declared VEC2",
        |d| d.json["accessors"][POS]["type"] = json!("VEC2"),
        &["accessor 0", "POSITION", "VEC2|Vec2"],
    ));
    cases.extend(rig_cases(
        "POSITION declared UNSIGNED_SHORT",
        |d| d.json["accessors"][POS]["componentType"] = json!(U16),
        &["accessor 0", "POSITION", "U16|UNSIGNED_SHORT|component"],
    ));
    cases.extend(rig_cases(
        "indices declared FLOAT",
        |d| d.json["accessors"][IDX]["componentType"] = json!(F32),
        &["accessor 1", "indices", "F32|FLOAT|component"],
    ));
    cases.extend(rig_cases(
        "indices declared VEC3",
        |d| d.json["accessors"][IDX]["type"] = json!("VEC3"),
        &["accessor 1", "indices", "VEC3|Vec3"],
    ));
    cases.extend(rig_cases(
        "JOINTS_0 declared FLOAT",
        |d| d.json["accessors"][JNT]["componentType"] = json!(F32),
        &["accessor 2", "JOINTS_0", "F32|FLOAT|component"],
    ));
    cases.extend(rig_cases(
        "WEIGHTS_0 declared UNSIGNED_INT",
        |d| d.json["accessors"][WGT]["componentType"] = json!(U32),
        &["accessor 3", "WEIGHTS_0", "U32|UNSIGNED_INT|component"],
    ));
    cases.extend(rig_cases(
        "inverse bind matrices declared VEC4",
        |d| d.json["accessors"][IBM]["type"] = json!("VEC4"),
        &["accessor 4", "inverse bind", "VEC4|Vec4"],
    ));
    cases.extend(rig_cases(
        "animation rotation output declared VEC3",
        |d| d.json["accessors"][ROT]["type"] = json!("VEC3"),
        &["accessor 6", "rotation", "VEC3|Vec3"],
    ));
    cases.extend(rig_cases(
        "animation rotation output declared UNSIGNED_INT",
        |d| d.json["accessors"][ROT]["componentType"] = json!(U32),
        &["accessor 6", "rotation", "U32|UNSIGNED_INT|component"],
    ));
    cases.extend(rig_cases(
        "animation translation output declared VEC4",
        |d| d.json["accessors"][TRA]["type"] = json!("VEC4"),
        &["accessor 7", "translation", "VEC4|Vec4"],
    ));
    cases.extend(rig_cases(
        "animation input declared VEC2",
        |d| d.json["accessors"][TIMES]["type"] = json!("VEC2"),
        &["accessor 5", "input|times", "VEC2|Vec2"],
    ));
    // Morph weights are read now: on a node without morph targets they are an error
    // (once skipped, when no morph weights were read).
    cases.extend(rig_cases(
        "morph weights channel on a node without morph targets",
        |d| {
            d.json["accessors"][TRA]["componentType"] = json!(U32);
            d.json["accessors"][TRA]["type"] = json!("SCALAR");
            d.json["animations"][0]["channels"][1]["target"]["path"] = json!("weights");
        },
        &["animation 0 channel 1", "node 1", "morph targets"],
    ));
    // Sparse accessors.
    cases.extend(rig_cases(
        "sparse accessor with count 0",
        |d| {
            let view = d.add_view(&[0; 16]);
            d.json["accessors"][TRA]["sparse"] = json!({
                "count": 0,
                "indices": {"bufferView": view, "componentType": U16},
                "values": {"bufferView": view},
            });
        },
        &["accessor 7", "sparse"],
    ));
    cases.extend(rig_cases(
        "sparse values past their buffer view",
        |d| {
            let iv = d.add_view(&[1, 0, 0, 0]);
            let vv = d.add_view(&[0; 4]);
            d.json["accessors"][TRA]["sparse"] = json!({
                "count": 1,
                "indices": {"bufferView": iv, "componentType": U16},
                "values": {"bufferView": vv},
            });
        },
        &["accessor 7", "sparse"],
    ));
    cases.push(rig_case(
        "valid sparse translation output",
        |d| {
            let iv = d.add_view(&1u16.to_le_bytes());
            let vals: Vec<u8> = [0.0f32, 3.0, 0.0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let vv = d.add_view(&vals);
            d.json["accessors"][TRA]["sparse"] = json!({
                "count": 1,
                "indices": {"bufferView": iv, "componentType": U16},
                "values": {"bufferView": vv},
            });
        },
        ok(|r| {
            let t = &r.imported.clips[0].tracks[1];
            match &t.values {
                viswarp_engine::rig::TrackValues::Translation(v) if v[1].y == 3.0 => Ok(()),
                v => Err(format!("{v:?}")),
            }
        }),
    ));
    // Huge declared counts: rejected at once, without allocating for them.
    for (what, acc, count) in [
        ("POSITION", POS, 1u64 << 31),
        ("POSITION", POS, 1u64 << 62),
        ("POSITION", POS, u64::MAX / 2),
        ("indices", IDX, 1u64 << 31),
        ("JOINTS_0", JNT, 1u64 << 31),
        ("inverse bind matrices", IBM, 1u64 << 31),
        ("animation input", TIMES, 1u64 << 31),
        ("animation output", ROT, 1u64 << 40),
    ] {
        cases.extend(rig_cases(
            &format!("{what} accessor count {count}"),
            |d| d.json["accessors"][acc]["count"] = json!(count),
            &["accessor", "buffer view|bufferView|count"],
        ));
    }
    run(cases);
}

#[test]
fn malformed_non_finite_values() {
    let mut cases = Vec::new();
    for (what, v) in [
        ("NaN", f32::NAN),
        ("+Inf", f32::INFINITY),
        ("-Inf", f32::NEG_INFINITY),
    ] {
        cases.extend(rig_cases(
            &format!("{what} in POSITION"),
            |d| d.set_f32(POS, 7, v),
            &["blade", "non-finite|finite", "position"],
        ));
        cases.extend(rig_cases(
            &format!("{what} in animation key times"),
            |d| d.set_f32(TIMES, 1, v),
            &["animation 0", "finite"],
        ));
        cases.extend(rig_cases(
            &format!("{what} in animation rotation values"),
            |d| d.set_f32(ROT, 5, v),
            &["animation 0", "finite"],
        ));
        cases.extend(rig_cases(
            &format!("{what} in animation translation values"),
            |d| d.set_f32(TRA, 4, v),
            &["animation 0", "finite"],
        ));
        cases.extend(rig_cases(
            &format!("{what} in an inverse bind matrix"),
            |d| d.set_f32(IBM, 16 + 13, v),
            &["skin 0", "inverse bind", "finite"],
        ));
        cases.extend(rig_cases(
            &format!("{what} in WEIGHTS_0"),
            |d| d.set_f32(WGT, 9, v),
            &["blade", "weight"],
        ));
    }
    // JSON cannot hold NaN, but 1e39 overflows f32 to +Inf.
    for (field, value) in [
        ("translation", json!([0.0, 1e39, 0.0])),
        ("rotation", json!([0.0, 0.0, 1e39, 1.0])),
        ("scale", json!([1.0, -1e39, 1.0])),
        (
            "matrix",
            json!([1e39, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]),
        ),
    ] {
        cases.extend(rig_cases(
            &format!("infinite node {field}"),
            |d| {
                if field == "matrix" {
                    d.json["nodes"][2]
                        .as_object_mut()
                        .unwrap()
                        .remove("translation");
                }
                d.json["nodes"][2][field] = value;
            },
            &["node 2", "non-finite|finite"],
        ));
    }
    cases.extend(rig_cases(
        "zero node rotation quaternion",
        |d| d.json["nodes"][2]["rotation"] = json!([0.0, 0.0, 0.0, 0.0]),
        &["node 2", "rotation"],
    ));
    cases.extend(rig_cases(
        "zero quaternion in animation rotation values",
        |d| {
            for k in 4..8 {
                d.set_f32(ROT, k, 0.0);
            }
        },
        &["animation 0", "rotation|quaternion"],
    ));
    cases.extend(rig_cases(
        "decreasing animation key times",
        |d| {
            d.set_f32(TIMES, 1, 0.75);
            d.set_f32(TIMES, 2, 0.25);
        },
        &["animation 0", "increasing"],
    ));
    cases.extend(rig_cases(
        "negative animation key time after zero",
        |d| d.set_f32(TIMES, 1, -0.5),
        &["animation 0", "increasing"],
    ));
    // A repeated key time is tolerated (zero-length span samples the earlier key).
    cases.push(rig_case(
        "repeated animation key time is accepted",
        |d| d.set_f32(TIMES, 2, 0.5),
        ok(|r| match r.imported.clips[0].duration {
            0.5 => Ok(()),
            t => Err(format!("duration {t}")),
        }),
    ));
    // NaN inverse bind matrix in the built-in character, edited in its BIN chunk.
    let mut d = split_glb(builtin("character.glb"));
    let ibm = d.acc("/skins/0/inverseBindMatrices");
    d.set_f32(ibm, 16 * 3 + 12, f32::NAN);
    cases.push(glb_case(
        "character.glb: NaN in an inverse bind matrix",
        d.glb(),
        err(&["skin 0", "inverse bind", "finite"]),
    ));
    let mut d = split_glb(builtin("character.glb"));
    let pos = d.acc("/meshes/1/primitives/0/attributes/POSITION");
    d.set_f32(pos, 100, f32::INFINITY);
    cases.push(glb_case(
        "character.glb: Inf in torso POSITION",
        d.glb(),
        err(&["torso", "finite"]),
    ));
    let mut d = split_glb(builtin("character.glb"));
    let times = d.acc("/animations/0/samplers/0/input");
    d.set_f32(times, 3, f32::NAN);
    cases.push(glb_case(
        "character.glb: NaN key time",
        d.glb(),
        err(&["animation 0", "finite"]),
    ));
    run(cases);
}

#[test]
fn malformed_node_hierarchy() {
    let mut cases = Vec::new();
    cases.extend(rig_cases(
        "node that is its own child",
        |d| d.json["nodes"][2]["children"] = json!([2]),
        &["node 2", "cycle|twice"],
    ));
    cases.extend(rig_cases(
        "A -> B -> A cycle",
        |d| d.json["nodes"][2]["children"] = json!([1]),
        &["node 1", "cycle|twice"],
    ));
    cases.extend(rig_cases(
        "cycle through the scene root",
        |d| d.json["nodes"][2]["children"] = json!([0]),
        &["node 0", "cycle|twice"],
    ));
    cases.extend(rig_cases(
        "node with two parents",
        |d| d.json["nodes"][3]["children"] = json!([2]),
        &["node 2", "twice|shared"],
    ));
    cases.extend(rig_cases(
        "scene lists a root twice",
        |d| d.json["scenes"][0]["nodes"] = json!([0, 0]),
        &["node 0", "twice"],
    ));
    cases.extend(rig_cases(
        "scene root that is also a child",
        |d| d.json["scenes"][0]["nodes"] = json!([0, 2]),
        &["node 2", "twice"],
    ));
    cases.extend(rig_cases(
        "skin joint not in the scene",
        |d| {
            d.json["nodes"][1]["children"] = json!([]);
        },
        &["skin 0", "joint 2", "not in the scene"],
    ));
    // A cycle outside the scene is never visited: the file imports (nodes 4 <-> 5 unused).
    cases.push(rig_case(
        "cycle among nodes outside the scene",
        |d| {
            d.push("nodes", json!({"name": "x", "children": [5]}));
            d.push("nodes", json!({"name": "y", "children": [4]}));
        },
        ok(|r| match r.imported.skeleton.len() {
            4 => Ok(()),
            n => Err(format!("{n} joints")),
        }),
    ));
    // Deep chains (valid up to the 1024-node limit): each level lifts by 0.01, the mesh
    // at the tip; 5000 levels are refused by the limit (no stack is at risk either way).
    for depth in [100usize, 1024, 5000] {
        let mut d = Doc::empty();
        let pos = d.f32s(&[0., 0., 0., 1., 0., 0., 0., 1., 0.], "VEC3");
        d.json["meshes"] =
            json!([{"name": "tip", "primitives": [{"attributes": {"POSITION": pos}}]}]);
        let mut nodes = Vec::new();
        for i in 0..depth {
            let mut n = json!({"name": format!("n{i}"), "translation": [0.0, 0.01, 0.0]});
            if i + 1 < depth {
                n["children"] = json!([i + 1]);
            } else {
                n["mesh"] = json!(0);
            }
            nodes.push(n);
        }
        d.json["nodes"] = Value::Array(nodes);
        d.json["scenes"] = json!([{"nodes": [0]}]);
        if depth > 1024 {
            cases.push(gltf_case(
                &format!("{depth}-level-deep node chain"),
                &d,
                err(&["more than 1024 nodes"]),
            ));
            continue;
        }
        cases.push(gltf_case(
            &format!("{depth}-level-deep node chain"),
            &d,
            ok(move |r| {
                let a = &r.imported;
                if a.skeleton.len() != depth || a.skeleton.parents[depth - 1] != Some(depth - 2) {
                    return Err(format!("skeleton of {}", a.skeleton.len()));
                }
                let y = r.rigid.positions[0].y;
                let want = 0.01 * depth as f32;
                if (y - want).abs() > 1e-3 * want.max(1.0) {
                    return Err(format!("tip vertex at y={y}, want {want}"));
                }
                Ok(())
            }),
        ));
    }
    run(cases);
}

#[test]
fn malformed_out_of_range_indices() {
    let mut cases = Vec::new();
    let oor = "out of bounds|out of range|does not exist";
    for (what, pointer, value, words) in [
        ("node.mesh", "/nodes/3/mesh", 9, "mesh"),
        ("node.skin", "/nodes/3/skin", 9, "skin"),
        ("node.children[k]", "/nodes/1/children/0", 99, "children"),
        ("skin.joints[k]", "/skins/0/joints/1", 99, "joints"),
        (
            "skin.inverseBindMatrices",
            "/skins/0/inverseBindMatrices",
            99,
            "inverseBindMatrices",
        ),
        ("scene.nodes[k]", "/scenes/0/nodes/0", 99, "nodes"),
        ("default scene", "/scene", 3, "scene"),
        (
            "accessor.bufferView",
            "/accessors/0/bufferView",
            99,
            "bufferView",
        ),
        ("bufferView.buffer", "/bufferViews/0/buffer", 5, "buffer"),
        (
            "primitive.material",
            "/meshes/0/primitives/0/material",
            7,
            "material",
        ),
        (
            "primitive.indices",
            "/meshes/0/primitives/0/indices",
            99,
            "indices",
        ),
        (
            "POSITION accessor",
            "/meshes/0/primitives/0/attributes/POSITION",
            99,
            "POSITION",
        ),
        (
            "JOINTS_0 accessor",
            "/meshes/0/primitives/0/attributes/JOINTS_0",
            99,
            "JOINTS_0",
        ),
        (
            "animation sampler input",
            "/animations/0/samplers/0/input",
            99,
            "input",
        ),
        (
            "animation sampler output",
            "/animations/0/samplers/1/output",
            99,
            "output",
        ),
        (
            "animation channel sampler",
            "/animations/0/channels/0/sampler",
            5,
            "sampler",
        ),
        (
            "animation channel target node",
            "/animations/0/channels/1/target/node",
            42,
            "node",
        ),
    ] {
        cases.extend(rig_cases(
            &format!("{what} out of range"),
            |d| *d.json.pointer_mut(pointer).unwrap() = json!(value),
            &[words, oor],
        ));
    }
    cases.extend(rig_cases(
        "texture index out of range",
        |d| {
            d.json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] =
                json!({"index": 3});
        },
        &["texture|baseColorTexture", oor],
    ));
    cases.extend(rig_cases(
        "texture source image out of range",
        |d| {
            d.json["textures"] = json!([{"source": 4}]);
            d.json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] =
                json!({"index": 0});
        },
        &["source|image", oor],
    ));
    cases.extend(rig_cases(
        "light index out of range",
        |d| {
            d.json["extensionsUsed"] = json!(["KHR_lights_punctual"]);
            d.json["nodes"][2]["extensions"] = json!({"KHR_lights_punctual": {"light": 2}});
        },
        &["light", oor],
    ));
    cases.extend(rig_cases(
        "more lights than a scene holds",
        |d| {
            d.json["extensionsUsed"] = json!(["KHR_lights_punctual"]);
            d.json["extensions"] =
                json!({"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 1.0}]}});
            let nodes = d.json["nodes"].as_array_mut().unwrap();
            let first = nodes.len();
            for k in 0..33 {
                nodes.push(json!({
                    "name": format!("lamp{k}"),
                    "extensions": {"KHR_lights_punctual": {"light": 0}}
                }));
            }
            let roots = d.json["scenes"][0]["nodes"].as_array_mut().unwrap();
            roots.extend((first..first + 33).map(|k| json!(k)));
        },
        &["33 lights", "at most 32"],
    ));
    cases.extend(rig_cases(
        "JOINTS_0 value >= the skin's joint count",
        |d| d.set_u16(JNT, 9, 2),
        &["blade", "joint slot 2", "skin has 2"],
    ));
    cases.extend(rig_cases(
        "JOINTS_0 value 65535",
        |d| d.set_u16(JNT, 0, u16::MAX),
        &["blade", "joint slot 65535"],
    ));
    // An unused influence slot (weight 0) may hold any joint index.
    cases.push(rig_case(
        "out-of-range JOINTS_0 value with zero weight is ignored",
        |d| d.set_u16(JNT, 3, 50),
        ok(|_| Ok(())),
    ));
    // The same index edits on the built-in tablet GLB.
    let tablet = split_glb(builtin("tablet.glb"));
    for (what, pointer, value, words) in [
        ("node.mesh", "/nodes/0/mesh", 4, "mesh"),
        ("scene.nodes[0]", "/scenes/0/nodes/0", 4, "nodes"),
        ("material", "/meshes/0/primitives/0/material", 4, "material"),
        (
            "POSITION",
            "/meshes/0/primitives/0/attributes/POSITION",
            40,
            "POSITION",
        ),
        (
            "accessor.bufferView",
            "/accessors/2/bufferView",
            40,
            "bufferView",
        ),
    ] {
        let mut d = tablet.clone();
        *d.json.pointer_mut(pointer).unwrap() = json!(value);
        cases.push(glb_case(
            &format!("tablet.glb: {what} out of range"),
            d.glb(),
            err(&[words, oor]),
        ));
    }
    let mut d = tablet.clone();
    d.set_u32(2, 5, 24);
    cases.push(glb_case(
        "tablet.glb: index past the vertex count",
        d.glb(),
        err(&["tablet", "index 24", "vertex count 24"]),
    ));
    run(cases);
}

#[test]
fn malformed_sources_modes_and_structure() {
    let mut cases = Vec::new();
    let ext = "external|not embedded|self-contained";
    cases.push(rig_case(
        "buffer with an external URI",
        |d| d.json["buffers"][0]["uri"] = json!("missing.bin"),
        err(&["buffer 0", "missing.bin", ext]),
    ));
    cases.push(rig_case(
        "buffer with a file: URI",
        |d| d.json["buffers"][0]["uri"] = json!("file:///etc/passwd"),
        err(&["buffer 0", ext]),
    ));
    cases.push(rig_case(
        "buffer URI with bad percent-encoding",
        |d| d.json["buffers"][0]["uri"] = json!("%ff%fe.bin"),
        err(&["buffer 0", ext]),
    ));
    cases.push(rig_case(
        "buffer with an http URI",
        |d| d.json["buffers"][0]["uri"] = json!("https://example.com/a.bin"),
        err(&["buffer 0", ext]),
    ));
    cases.push(rig_case(
        "buffer data: URI that is not base64",
        |d| d.json["buffers"][0]["uri"] = json!("data:application/octet-stream;base64,@@@@"),
        err(&["base64|invalid|symbol|byte"]),
    ));
    let mut d = split_glb(builtin("tablet.glb"));
    d.json["buffers"][0]["uri"] = json!("missing.bin");
    cases.push(glb_case(
        "tablet.glb: buffer 0 points at an external file",
        d.glb(),
        err(&["buffer 0", "missing.bin", ext]),
    ));
    cases.push(rig_case(
        "image with an external URI",
        |d| d.json["images"] = json!([{"uri": "missing.png"}]),
        err(&["image 0", "missing.png", ext]),
    ));
    cases.extend(rig_cases(
        "image buffer view past the end of the buffer",
        |d| {
            let v = d.push(
                "bufferViews",
                json!({"buffer": 0, "byteOffset": 16, "byteLength": 1 << 20}),
            );
            d.json["images"] = json!([{"bufferView": v, "mimeType": "image/png"}]);
        },
        &["buffer view|bufferView", "buffer 0|exceeds|past"],
    ));
    cases.extend(rig_cases(
        "image buffer view that is not a PNG",
        |d| {
            let v = d.add_view(b"definitely not a png file");
            d.json["images"] = json!([{"bufferView": v, "mimeType": "image/png"}]);
        },
        &["png|image|signature|format"],
    ));
    for (mode, name) in [
        (0, "POINTS"),
        (1, "LINES"),
        (3, "LINE_STRIP"),
        (5, "TRIANGLE_STRIP"),
    ] {
        cases.extend(rig_cases(
            &format!("primitive mode {name}"),
            |d| d.json["meshes"][0]["primitives"][0]["mode"] = json!(mode),
            &["blade", "mode", "not supported|unsupported"],
        ));
    }
    cases.extend(rig_cases(
        "animation channel with an unknown target path",
        |d| d.json["animations"][0]["channels"][0]["target"]["path"] = json!("colour"),
        &["animation 0 channel 0", "path"],
    ));
    cases.extend(rig_cases(
        "primitive mode 9 (invalid)",
        |d| d.json["meshes"][0]["primitives"][0]["mode"] = json!(9),
        &["mode"],
    ));
    cases.extend(rig_cases(
        "mesh primitive without POSITION",
        |d| {
            d.json["meshes"][0]["primitives"][0]["attributes"]
                .as_object_mut()
                .unwrap()
                .remove("POSITION");
        },
        &["POSITION", "missing|no POSITION"],
    ));
    cases.extend(rig_cases(
        "POSITION accessor without min/max",
        |d| {
            d.json["accessors"][POS]
                .as_object_mut()
                .unwrap()
                .remove("min");
        },
        &["POSITION", "min"],
    ));
    // glTF asks for at least one primitive; an empty list draws nothing, so the asset
    // imports with its skeleton and no triangles.
    cases.push(rig_case(
        "mesh with no primitives",
        |d| d.json["meshes"][0]["primitives"] = json!([]),
        Expect::Ok(Box::new(|r| {
            if r.triangle_count() == 0 && r.imported.skeleton.len() > 1 {
                Ok(())
            } else {
                Err(format!(
                    "{} triangles, {} joints",
                    r.triangle_count(),
                    r.imported.skeleton.len()
                ))
            }
        })),
    ));
    // Zero-length buffers: the data is gone but the views still point into it.
    cases.push(rig_case(
        "zero-length buffer (.gltf, no URI)",
        |d| {
            d.json["buffers"][0]["byteLength"] = json!(0);
            d.bin.clear();
        },
        err(&["buffer view|bufferView|buffer 0", "buffer"]),
    ));
    let mut d = rig();
    d.json["buffers"][0]["byteLength"] = json!(0);
    d.bin.clear();
    cases.push(glb_case(
        "zero-length buffer without a BIN chunk",
        d.glb(),
        err(&["buffer|binary|blob"]),
    ));
    let mut d = rig();
    d.json["buffers"][0]["byteLength"] = json!(0);
    cases.push(glb_case(
        "buffer declared zero-length with the BIN chunk present",
        d.glb(),
        err(&["buffer view|bufferView|buffer 0", "buffer"]),
    ));
    cases.push(rig_case(
        "empty data: URI",
        |d| {
            d.json["buffers"][0]["uri"] = json!("data:application/octet-stream;base64,");
        },
        err(&["buffer 0|buffer"]),
    ));
    // No scenes.
    cases.extend(rig_cases(
        "no scenes",
        |d| {
            let o = d.json.as_object_mut().unwrap();
            o.remove("scenes");
            o.remove("scene");
        },
        &["no scene"],
    ));
    cases.extend(rig_cases(
        "empty scenes array",
        |d| {
            d.json["scenes"] = json!([]);
            d.json.as_object_mut().unwrap().remove("scene");
        },
        &["no scene"],
    ));
    // The skin's joints are then outside the scene.
    cases.push(rig_case(
        "scene with no nodes",
        |d| d.json["scenes"][0]["nodes"] = json!([]),
        err(&["not in the scene"]),
    ));
    cases.push(Case {
        name: "JSON that is not a glTF object".into(),
        bytes: b"[1, 2, 3]".to_vec(),
        format: AssetFormat::Gltf,
        expect: err(&["expected|invalid|struct|map"]),
    });
    cases.push(Case {
        name: "JSON without asset".into(),
        bytes: br#"{"scenes": [{"nodes": []}]}"#.to_vec(),
        format: AssetFormat::Gltf,
        expect: err(&["asset"]),
    });
    cases.push(Case {
        name: "random bytes".into(),
        bytes: (0..4096u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect(),
        format: AssetFormat::Glb,
        expect: err(&["expected|invalid|JSON|line"]),
    });
    run(cases);
}

/// A 2×2 RGB PNG.
fn tiny_png() -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, 2, 2);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255])
            .unwrap();
    }
    out
}

/// The rig with a base colour texture (a PNG in a buffer view) sampled at TEXCOORD_0.
fn textured_rig() -> (Doc, usize) {
    let mut d = rig();
    let uv = d.f32s(&[0., 0., 1., 0., 1., 1., 0., 1.], "VEC2");
    let png = tiny_png();
    let view = d.add_view(&png);
    d.json["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
    d.json["textures"] = json!([{"source": 0}]);
    d.json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});
    d.json["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = json!(uv);
    (d, uv)
}

#[test]
fn malformed_texture_coordinates() {
    let mut cases = Vec::new();
    let (d, uv) = textured_rig();
    cases.push(glb_case(
        "valid textured rig",
        d.glb(),
        ok(|r| match &r.imported.meshes[0].texture {
            Some(t) if t.uvs.len() == 4 => Ok(()),
            t => Err(format!("texture {t:?}")),
        }),
    ));
    let edits: [(&str, Value, &str, &'static [&'static str]); 4] = [
        (
            "TEXCOORD_0 declared VEC3",
            json!("VEC3"),
            "type",
            &["TEXCOORD_0", "Vec3|VEC3"],
        ),
        (
            "TEXCOORD_0 declared UNSIGNED_INT",
            json!(U32),
            "componentType",
            &["TEXCOORD_0", "U32|UNSIGNED_INT"],
        ),
        (
            "TEXCOORD_0 count 2^31",
            json!(1u64 << 31),
            "count",
            &["TEXCOORD_0", "buffer view"],
        ),
        (
            "TEXCOORD_0 count 0",
            json!(0),
            "count",
            &["TEXCOORD_0", "count 0"],
        ),
    ];
    for (what, value, field, words) in edits {
        let mut e = d.clone();
        e.json["accessors"][uv][field] = value;
        cases.push(glb_case(what, e.glb(), err(words)));
    }
    let mut e = d.clone();
    let view = e.json["images"][0]["bufferView"].as_u64().unwrap() as usize;
    let o = e.json["bufferViews"][view]["byteOffset"].as_u64().unwrap() as usize;
    e.bin[o + 20] ^= 0xff; // inside IHDR: CRC mismatch
    cases.push(glb_case(
        "corrupt PNG in a buffer view",
        e.glb(),
        err(&["png|crc|checksum|format"]),
    ));
    let mut e = d.clone();
    e.json["images"][0] = json!({"uri": format!("data:image/png;base64,{}", base64(&tiny_png()))});
    cases.push(glb_case(
        "image as a data: URI",
        e.glb(),
        err(&["image 0", "data: URI"]),
    ));
    run(cases);
}

#[test]
fn malformed_skin_weights() {
    let mut cases = Vec::new();
    cases.extend(rig_cases(
        "all skin weights zero on a vertex",
        |d| {
            for k in 8..12 {
                d.set_f32(WGT, k, 0.0);
            }
        },
        &["blade", "weight"],
    ));
    cases.extend(rig_cases(
        "negative skin weight on a vertex",
        |d| {
            d.set_f32(WGT, 8, 1.5);
            d.set_f32(WGT, 9, -0.5);
        },
        &["blade", "weight"],
    ));
    cases.extend(rig_cases(
        "all skin weights negative on a vertex",
        |d| {
            d.set_f32(WGT, 0, -1.0);
        },
        &["blade", "weight"],
    ));
    // Weights that do not sum to one are renormalised, not rejected.
    cases.push(rig_case(
        "unnormalised weights are renormalised",
        |d| {
            d.set_f32(WGT, 0, 4.0);
        },
        ok(|r| match &r.imported.meshes[0].binding {
            viswarp_engine::scene::import::Binding::Skinned { weights, .. }
                if (weights[0][0] - 1.0).abs() < 1e-6 =>
            {
                Ok(())
            }
            b => Err(format!("{b:?}")),
        }),
    ));
    run(cases);
}

// ---------------------------------------------------------------------------------
// Morph targets
// ---------------------------------------------------------------------------------

// Accessors `morph_rig` adds to the rig's.
const MORPH: usize = 8;
const MW: usize = 9;

/// The rig with one morph target on `blade` (its top vertices up by 0.5) and a third
/// channel in `bend` animating its weight 0 → 1 → 0.5 over the three keys.
fn morph_rig() -> Doc {
    let mut d = rig();
    let delta = d.f32s(&[0., 0., 0., 0., 0., 0., 0., 0.5, 0., 0., 0.5, 0.], "VEC3");
    let w = d.f32s(&[0.0, 1.0, 0.5], "SCALAR");
    assert_eq!([delta, w], [MORPH, MW]);
    d.json["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": MORPH}]);
    let anim = &mut d.json["animations"][0];
    anim["samplers"]
        .as_array_mut()
        .unwrap()
        .push(json!({"input": TIMES, "output": MW, "interpolation": "LINEAR"}));
    anim["channels"]
        .as_array_mut()
        .unwrap()
        .push(json!({"sampler": 2, "target": {"node": 3, "path": "weights"}}));
    d
}

/// The morph rig edited by `edit`, both as `.gltf` and as `.glb`.
fn morph_cases(name: &str, edit: impl FnOnce(&mut Doc), expect: &[&'static str]) -> [Case; 2] {
    let mut d = morph_rig();
    edit(&mut d);
    [
        gltf_case(name, &d, err(expect)),
        glb_case(name, d.glb(), err(expect)),
    ]
}

#[test]
fn malformed_morph_targets() {
    use viswarp_engine::rig::TrackValues;
    use viswarp_engine::scene::import::{MAX_IMPORT_MORPH_DISPLACEMENTS, MAX_MORPH_TARGETS};
    let mut cases = vec![gltf_case(
        "valid morph target and weights channel",
        &morph_rig(),
        ok(|r| {
            let m = r.imported.meshes[0]
                .morph
                .as_ref()
                .ok_or("no morph targets")?;
            let tracks = &r.imported.clips[0].tracks;
            match (&m.defaults[..], &tracks[2].values) {
                ([w], TrackValues::Weights(v)) if *w == 0.0 && v == &[0.0, 1.0, 0.5] => Ok(()),
                (d, v) => Err(format!("defaults {d:?}, track {v:?}")),
            }
        }),
    )];
    cases.extend(morph_cases(
        "morph target POSITION count differs from the vertices",
        |d| d.json["accessors"][MORPH]["count"] = json!(3),
        &[
            "blade",
            "morph target 0",
            "3 position displacements for 4 vertices",
        ],
    ));
    cases.extend(morph_cases(
        "morph target POSITION declared UNSIGNED_SHORT",
        |d| d.json["accessors"][MORPH]["componentType"] = json!(U16),
        &["accessor 8", "morph target 0", "U16|UNSIGNED_SHORT"],
    ));
    cases.extend(morph_cases(
        "morph target POSITION declared VEC2",
        |d| d.json["accessors"][MORPH]["type"] = json!("VEC2"),
        &["accessor 8", "morph target 0", "VEC2|Vec2"],
    ));
    cases.extend(morph_cases(
        "morph target POSITION past its buffer view",
        |d| d.json["accessors"][MORPH]["byteOffset"] = json!(8),
        &["accessor 8", "morph target 0", "does not fit|buffer view"],
    ));
    cases.extend(morph_cases(
        "NaN in a morph target displacement",
        |d| d.set_f32(MORPH, 7, f32::NAN),
        &["blade", "morph target 0", "non-finite"],
    ));
    cases.extend(morph_cases(
        "too many morph targets",
        |d| {
            let t = vec![json!({"POSITION": MORPH}); MAX_MORPH_TARGETS + 1];
            d.json["meshes"][0]["primitives"][0]["targets"] = json!(t);
        },
        &["blade", "65 morph targets", "at most 64"],
    ));
    cases.extend(morph_cases(
        "primitives with different morph targets",
        |d| {
            let mut other = d.json["meshes"][0]["primitives"][0].clone();
            other.as_object_mut().unwrap().remove("targets");
            d.json["meshes"][0]["primitives"]
                .as_array_mut()
                .unwrap()
                .push(other);
        },
        &[
            "blade",
            "primitive 1 has 0 morph targets",
            "primitive 0 has 1",
        ],
    ));
    cases.extend(morph_cases(
        "two default weights for one morph target",
        |d| d.json["meshes"][0]["weights"] = json!([0.5, 0.5]),
        &["mesh 'blade'", "2 default morph weights", "1 morph target"],
    ));
    cases.extend(morph_cases(
        "node weights of the wrong length",
        |d| d.json["nodes"][3]["weights"] = json!([]),
        &["node 'skinned'", "0 default morph weights"],
    ));
    cases.extend(morph_cases(
        "weights channel with 2 outputs for 3 keys × 1 target",
        |d| d.json["accessors"][MW]["count"] = json!(2),
        &["animation 0 channel 2", "need 3 weights", "has 2"],
    ));
    cases.extend(morph_cases(
        "weights channel with 3 keys × 1 target read as 2 targets",
        |d| {
            let t = json!([{"POSITION": MORPH}, {"POSITION": MORPH}]);
            d.json["meshes"][0]["primitives"][0]["targets"] = t;
        },
        &["animation 0 channel 2", "need 6 weights", "has 3"],
    ));
    cases.extend(morph_cases(
        "weights channel output declared UNSIGNED_INT",
        |d| d.json["accessors"][MW]["componentType"] = json!(U32),
        &["accessor 9", "MorphTargetWeights", "U32|UNSIGNED_INT"],
    ));
    cases.extend(morph_cases(
        "weights channel output declared VEC3",
        |d| d.json["accessors"][MW]["type"] = json!("VEC3"),
        &["accessor 9", "MorphTargetWeights", "VEC3|Vec3"],
    ));
    cases.extend(morph_cases(
        "NaN in a weights channel",
        |d| d.set_f32(MW, 1, f32::NAN),
        &["animation 0 channel 2", "finite"],
    ));
    // Amplification: 1000 nodes instancing a 63-vertex mesh of 64 targets ask for
    // 1000 × 63 × 64 = 4 032 000 displacements from a file of a few KB.
    let mut d = Doc::empty();
    let pts: Vec<f32> = (0..63 * 3).map(|k| (k % 7) as f32).collect();
    let pos = d.f32s(&pts, "VEC3");
    let delta = d.f32s(&vec![0.0; 63 * 3], "VEC3");
    let targets = vec![json!({"POSITION": delta}); MAX_MORPH_TARGETS];
    d.json["meshes"] = json!([{"name": "many", "primitives": [{
        "attributes": {"POSITION": pos}, "mode": 4, "targets": targets,
    }]}]);
    d.json["nodes"] = json!((0..1000).map(|_| json!({"mesh": 0})).collect::<Vec<_>>());
    d.json["scenes"] = json!([{"nodes": (0..1000).collect::<Vec<_>>()}]);
    const { assert!(1000 * 63 * MAX_MORPH_TARGETS > MAX_IMPORT_MORPH_DISPLACEMENTS) };
    cases.push(gltf_case(
        "a thousand instances of 64 morph targets",
        &d,
        err(&["4000000 morph target displacements", "mesh 'many'"]),
    ));
    run(cases);
}

/// A PNG that is only its header: signature, IHDR (8-bit grey, `w` × `h`), an IDAT with
/// an empty zlib stream, IEND; enough for the dimensions, far too little for the pixels.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let body = [kind, data].concat();
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc32(&body).to_be_bytes());
    };
    let ihdr = [&w.to_be_bytes()[..], &h.to_be_bytes(), &[8, 0, 0, 0, 0]].concat();
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

/// An 8192² texture is refused from its header, whether its buffer view lies in the
/// GLB's BIN chunk or in a `data:` URI buffer of a `.gltf` (which once skipped the
/// check and decoded the whole zero-filled image).
#[test]
fn malformed_texture_over_the_pixel_limit() {
    let mut cases = Vec::new();
    for (what, w, h) in [("8192 × 8192", 8192, 8192), ("4097 × 4096", 4097, 4096)] {
        let (mut d, _) = textured_rig();
        let png = png_header(w, h);
        let view = d.add_view(&png);
        d.json["images"][0]["bufferView"] = json!(view);
        let expect = &["image 0", "16777216 pixels", "4096²"];
        cases.push(gltf_case(
            &format!("{what} PNG in a data: URI buffer"),
            &d,
            err(expect),
        ));
        cases.push(glb_case(
            &format!("{what} PNG in the BIN chunk"),
            d.glb(),
            err(expect),
        ));
        // The same image in a second buffer, a data: URI, beside the GLB's BIN chunk.
        let mut g = d.clone();
        let uri = format!("data:application/octet-stream;base64,{}", base64(&png));
        let b = g.push("buffers", json!({"byteLength": png.len(), "uri": uri}));
        let v = g.push(
            "bufferViews",
            json!({"buffer": b, "byteOffset": 0, "byteLength": png.len()}),
        );
        g.json["images"][0]["bufferView"] = json!(v);
        cases.push(glb_case(
            &format!("{what} PNG in a data: URI beside BIN"),
            g.glb(),
            err(expect),
        ));
    }
    // At the limit it passes the check (and then fails to decode: the pixels are missing).
    let (mut d, _) = textured_rig();
    let view = d.add_view(&png_header(4096, 4096));
    d.json["images"][0]["bufferView"] = json!(view);
    cases.push(gltf_case(
        "4096 × 4096 PNG header without pixels",
        &d,
        err(&["image|png|decod|glTF"]),
    ));
    run(cases);
}
