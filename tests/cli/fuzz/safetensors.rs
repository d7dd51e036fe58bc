//! Safetensors (weights, latents): the header's length, each tensor's shape, offsets and
//! dtype, the metadata (the decoder config, which the checksum does not cover, the latents'
//! ids, format, version, checksum), and the data with its checksum recomputed.

use arbitrary::Unstructured;
use serde_json::{Map, Value, json};

use super::fnv;
use super::kinds::Flavor;
use super::mutate::{ArbResult, below, generic, pick};

const DIMS: &[u64] = &[
    0,
    1,
    2,
    3,
    7,
    64,
    4096,
    4_294_967_295,
    4_294_967_296,
    1 << 62,
    u64::MAX,
];

const VALUES: &[f32] = &[f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -0.0];

fn checksum(data: &[u8]) -> String {
    format!("{:016x}", fnv(data))
}

fn split(b: &[u8]) -> Option<(Map<String, Value>, usize)> {
    let len = u64::from_le_bytes(b.get(..8)?.try_into().ok()?);
    let end = 8usize.checked_add(usize::try_from(len).ok()?)?;
    match serde_json::from_slice::<Value>(b.get(8..end)?).ok()? {
        Value::Object(header) => Some((header, end)),
        _ => None,
    }
}

fn build(header: &Map<String, Value>, data: &[u8], pad: bool) -> Vec<u8> {
    let mut text = serde_json::to_vec(header).unwrap();
    while pad && !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    [(text.len() as u64).to_le_bytes().as_slice(), &text, data].concat()
}

fn set_checksum(header: &mut Map<String, Value>, data: &[u8]) {
    if let Some(Value::Object(meta)) = header.get_mut("__metadata__") {
        meta.insert("checksum".into(), Value::String(checksum(data)));
    }
}

pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let Some((mut header, end)) = split(src) else {
        return generic(src, u);
    };
    let header_len = (end - 8) as u64;
    let mut data = src[end..].to_vec();
    let names: Vec<String> = header
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect();
    let pad = u.ratio(7u8, 8u8)?;
    Ok(match u.int_in_range(0..=12u8)? {
        // The header's length: 0, one off, past the file, past the cap, u64::MAX.
        0 | 1 => {
            let total = src.len() as u64;
            let values = [
                0,
                1,
                7,
                8,
                header_len.saturating_sub(1),
                header_len + 1,
                header_len + 8,
                total,
                total.saturating_sub(8),
                1 << 24,
                (1 << 24) + 1,
                u64::from(u32::MAX),
                u64::MAX,
                u.arbitrary::<u64>()?,
            ];
            let mut out = src.to_vec();
            out[..8].copy_from_slice(&pick(u, &values)?.to_le_bytes());
            out
        }
        // A tensor's shape: a huge or zero dimension, one more or fewer, reversed.
        2 | 3 => {
            if names.is_empty() {
                return generic(src, u);
            }
            let name = pick(u, &names)?.clone();
            if let Some(Value::Object(entry)) = header.get_mut(&name) {
                let mut shape: Vec<Value> = entry
                    .get("shape")
                    .and_then(Value::as_array)
                    .cloned()
                    .unwrap_or_default();
                match u.int_in_range(0..=5u8)? {
                    0 if !shape.is_empty() => {
                        let i = below(u, shape.len())?;
                        shape[i] = json!(*pick(u, DIMS)?);
                    }
                    0 | 1 => shape.push(json!(*pick(u, DIMS)?)),
                    2 => {
                        shape.pop();
                    }
                    3 => shape.reverse(),
                    4 => shape.clear(),
                    _ => shape = vec![json!(4_294_967_296u64), json!(4_294_967_296u64)],
                }
                entry.insert("shape".into(), Value::Array(shape));
            }
            build(&header, &data, pad)
        }
        // A tensor's byte range: moved, swapped, overlapping another, past the data.
        4 => {
            if names.is_empty() {
                return generic(src, u);
            }
            let name = pick(u, &names)?.clone();
            let other = pick(u, &names)?.clone();
            let other_offsets = header
                .get(&other)
                .and_then(|e| e.get("data_offsets"))
                .cloned();
            if let Some(Value::Object(entry)) = header.get_mut(&name) {
                let offsets: Vec<u64> = entry
                    .get("data_offsets")
                    .and_then(Value::as_array)
                    .map(|a| a.iter().filter_map(Value::as_u64).collect())
                    .unwrap_or_default();
                let (start, stop) = match offsets[..] {
                    [a, b] => (a, b),
                    _ => (0, 0),
                };
                let len = data.len() as u64;
                let value = match u.int_in_range(0..=4u8)? {
                    0 | 1 => {
                        let values = [
                            0,
                            4,
                            start + 4,
                            stop.saturating_sub(4),
                            stop + 4,
                            len,
                            len + 4,
                            1 << 32,
                            1 << 63,
                            u64::MAX,
                        ];
                        let v = *pick(u, &values)?;
                        if u.arbitrary::<bool>()? {
                            json!([v, stop])
                        } else {
                            json!([start, v])
                        }
                    }
                    2 => json!([stop, start]),
                    3 => other_offsets.unwrap_or_else(|| json!([0, 0])),
                    _ => json!([start, stop, stop]),
                };
                entry.insert("data_offsets".into(), value);
            }
            build(&header, &data, pad)
        }
        // A tensor's dtype.
        5 => {
            if names.is_empty() {
                return generic(src, u);
            }
            let name = pick(u, &names)?.clone();
            let dtypes = [
                json!("F16"),
                json!("BF16"),
                json!("F64"),
                json!("I32"),
                json!("U8"),
                json!("BOOL"),
                json!("f32"),
                json!(""),
                json!("F32 "),
                json!(32),
                Value::Null,
            ];
            let dtype = pick(u, &dtypes)?.clone();
            if let Some(Value::Object(entry)) = header.get_mut(&name) {
                if u.ratio(1u8, 8u8)? {
                    entry.remove("dtype");
                } else {
                    entry.insert("dtype".into(), dtype);
                }
            }
            build(&header, &data, pad)
        }
        // Tensors missing, renamed, duplicated (overlapping), added past the data, or not
        // objects at all.
        6 => {
            if names.is_empty() {
                return generic(src, u);
            }
            let name = pick(u, &names)?.clone();
            let len = data.len() as u64;
            match u.int_in_range(0..=5u8)? {
                0 => {
                    header.remove(&name);
                }
                1 => {
                    let entry = header[&name].clone();
                    header.insert(format!("{name}.copy"), entry);
                }
                2 => {
                    let entry = header.remove(&name).unwrap_or(Value::Null);
                    header.insert("renamed".into(), entry);
                }
                3 => {
                    header.insert(
                        "extra".into(),
                        json!({"dtype": "F32", "shape": [u64::MAX, 2], "data_offsets": [len, len + 8]}),
                    );
                }
                4 => {
                    header.insert(
                        "empty".into(),
                        json!({"dtype": "F32", "shape": [0], "data_offsets": [len, len]}),
                    );
                }
                _ => {
                    let junk = [json!(1), json!([]), json!("x"), Value::Null];
                    header.insert(name, pick(u, &junk)?.clone());
                }
            }
            build(&header, &data, pad)
        }
        // The metadata.
        7 | 8 => {
            match u.int_in_range(0..=7u8)? {
                0 => {
                    header.remove("__metadata__");
                }
                1 => {
                    let junk = [json!([1]), json!("x"), Value::Null, json!(7)];
                    header.insert("__metadata__".into(), pick(u, &junk)?.clone());
                }
                op => {
                    if let Some(Value::Object(meta)) = header.get_mut("__metadata__") {
                        metadata(meta, op, u)?;
                    }
                }
            }
            build(&header, &data, pad)
        }
        // A parameter NaN or infinite, the checksum recomputed (so only the loader's own
        // checks can refuse it).
        9 => {
            if data.len() >= 4 {
                let i = below(u, data.len() / 4)? * 4;
                data[i..i + 4].copy_from_slice(&pick(u, VALUES)?.to_le_bytes());
            }
            set_checksum(&mut header, &data);
            build(&header, &data, pad)
        }
        // The data shorter or longer, the checksum recomputed.
        10 => {
            match u.int_in_range(0..=2u8)? {
                0 => data.truncate(data.len().saturating_sub(4 * (1 + below(u, 4)?))),
                1 => data.extend(vec![0u8; 4 * (1 + below(u, 4)?)]),
                _ => data.truncate(below(u, data.len() + 1)?),
            }
            set_checksum(&mut header, &data);
            build(&header, &data, pad)
        }
        // The header's JSON text, mutated as text; its length follows.
        11 => {
            let text = super::text::mutate(&src[8..end], Flavor::Json, u)?;
            [(text.len() as u64).to_le_bytes().as_slice(), &text, &data].concat()
        }
        _ => generic(src, u)?,
    })
}

fn metadata(meta: &mut Map<String, Value>, op: u8, u: &mut Unstructured) -> ArbResult<()> {
    match op {
        // The decoder config: a size past the caps, zero, not a multiple of 8, negative,
        // fractional, of the wrong type; a field missing or unknown.
        2 | 3 => {
            let mut config: Value = match meta.get("config") {
                Some(Value::String(s)) => serde_json::from_str(s).unwrap_or(Value::Null),
                _ => json!({"latent_dim": 8}),
            };
            if let Value::Object(fields) = &mut config {
                let keys: Vec<String> = fields.keys().cloned().collect();
                let values = [
                    json!(0),
                    json!(1),
                    json!(7),
                    json!(8),
                    json!(4096),
                    json!(4104),
                    json!(65_536),
                    json!(1u64 << 32),
                    json!(1u64 << 40),
                    json!(u64::MAX),
                    json!(-1),
                    json!(1.5),
                    json!("8"),
                    Value::Null,
                    json!([8]),
                ];
                match u.int_in_range(0..=5u8)? {
                    0..=3 if !keys.is_empty() => {
                        let key = pick(u, &keys)?.clone();
                        fields.insert(key, pick(u, &values)?.clone());
                    }
                    4 if !keys.is_empty() => {
                        fields.remove(pick(u, &keys)?);
                    }
                    _ => {
                        fields.insert("unknown".into(), json!(1));
                    }
                }
            }
            meta.insert("config".into(), Value::String(config.to_string()));
        }
        // The latents' ids: one twice, none, one fewer, a thousand more, not strings.
        4 => {
            let mut ids: Vec<Value> = match meta.get("ids") {
                Some(Value::String(s)) => serde_json::from_str(s).unwrap_or_default(),
                _ => vec![json!("a")],
            };
            match u.int_in_range(0..=4u8)? {
                0 => {
                    if let Some(first) = ids.first().cloned() {
                        ids.push(first);
                    }
                }
                1 => ids.clear(),
                2 => {
                    ids.pop();
                }
                3 => ids.extend((0..1000).map(|i| json!(format!("fuzz_{i}")))),
                _ => {
                    if let Some(first) = ids.first_mut() {
                        *first = json!(1);
                    }
                }
            }
            meta.insert("ids".into(), Value::String(Value::Array(ids).to_string()));
        }
        // Format and version.
        5 => {
            let key = *pick(u, &["format", "version"])?;
            let values = [
                json!(""),
                json!("1"),
                json!("2"),
                json!("nerfgrasp-decoders"),
                json!("nerfgrasp-latents"),
                json!("safetensors"),
                json!(1),
            ];
            meta.insert(key.into(), pick(u, &values)?.clone());
        }
        // The checksum.
        6 => {
            let values = [json!(""), json!("0000000000000000"), json!("zz"), json!(1)];
            if u.arbitrary::<bool>()? {
                meta.remove("checksum");
            } else {
                meta.insert("checksum".into(), pick(u, &values)?.clone());
            }
        }
        // A megabyte of metadata.
        _ => {
            meta.insert("note".into(), Value::String("a".repeat(1 << 20)));
        }
    }
    Ok(())
}
