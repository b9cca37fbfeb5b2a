//! Canonical JSON output: object keys sorted, floats printed as the shortest
//! decimal that round-trips the `f32` value. Independent of serde_json's
//! `preserve_order` feature, so the bytes never depend on feature unification.

use serde_json::Value;

/// A JSON number for an `f32`, printed with its shortest round-trip decimal
/// (`0.95f32` becomes `0.95`, not `0.949999988079071`).
pub fn num(x: f32) -> Value {
    assert!(x.is_finite(), "non-finite number in an asset");
    let x = if x == 0.0 { 0.0 } else { x }; // no "-0.0"
    let f: f64 = format!("{x}").parse().expect("f32 display parses as f64");
    Value::from(f)
}

pub fn arr(xs: &[f32]) -> Value {
    Value::Array(xs.iter().map(|&x| num(x)).collect())
}

/// Same as [`num`] but as an `f64` for serde-derived structs.
pub fn f(x: f32) -> f64 {
    let x = if x == 0.0 { 0.0 } else { x };
    format!("{x}").parse().expect("f32 display parses as f64")
}

/// Compact canonical serialization (sorted keys).
pub fn to_canonical(v: &Value) -> String {
    let mut s = String::new();
    write(v, &mut s);
    s
}

fn write(v: &Value, out: &mut String) {
    match v {
        Value::Null => out.push_str("null"),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => out.push_str(&n.to_string()),
        Value::String(s) => out.push_str(&serde_json::to_string(s).expect("string")),
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write(x, out);
            }
            out.push(']');
        }
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&serde_json::to_string(k).expect("key"));
                out.push(':');
                write(&m[k], out);
            }
            out.push('}');
        }
    }
}
