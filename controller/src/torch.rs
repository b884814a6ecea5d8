//! The networks in the field's format: safetensors files laid out as PyTorch's
//! `nn.Sequential(Linear, ReLU, …, Linear)`, so that one line loads them in torch
//! (`net.load_state_dict(safetensors.torch.load_file(path))`) and numpy reads them with
//! `safetensors.numpy.load_file`. Each checkpoint folder holds them beside its `.bin` files
//! (the same weights): `actor.safetensors`, `prior_actor.safetensors` for a slider,
//! `critic.safetensors` (`q1.*`, `q2.*`) where the critics are kept; the reward model's
//! folder holds `reward_model.safetensors`. `checkpoint.json` stays the description; each
//! file's `__metadata__` also says what goes in and comes out.
//!
//! Layout: layer i of a network is the Sequential's module 2i (the ReLUs between take the
//! odd indices), its `weight` of shape `[outputs, inputs]` (torch's `Linear`; ours is stored
//! `inputs × outputs`, so it is transposed here) and its `bias` of shape `[outputs]`, f32.

use std::collections::{BTreeMap, HashMap};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::dense::Dense;

/// The actor's weights (`actor.bin`'s) as safetensors.
pub const ACTOR_TENSORS: &str = "actor.safetensors";
/// A slider's π_priori actor (`prior_actor.bin`'s).
pub const PRIOR_ACTOR_TENSORS: &str = "prior_actor.safetensors";
/// Both critics (`critic.bin`'s), as `q1.*` and `q2.*`.
pub const CRITIC_TENSORS: &str = "critic.safetensors";

/// One network to write: the prefix of its keys (`""`, `"q1."`) and its layers.
pub type Network<'a> = (&'a str, &'a [Dense]);

/// The safetensors bytes of `networks`, with `about` as the file's `__metadata__`.
pub fn to_safetensors(networks: &[Network<'_>], about: &BTreeMap<String, String>) -> Result<Vec<u8>, String> {
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (prefix, layers) in networks {
        for (i, l) in layers.iter().enumerate() {
            let mut weight = Vec::with_capacity(l.inputs * l.outputs * 4);
            for o in 0..l.outputs {
                for x in 0..l.inputs {
                    weight.extend_from_slice(&l.weight[x * l.outputs + o].to_le_bytes());
                }
            }
            let bias: Vec<u8> = l.bias.iter().flat_map(|v| v.to_le_bytes()).collect();
            tensors.push((format!("{prefix}{}.weight", 2 * i), vec![l.outputs, l.inputs], weight));
            tensors.push((format!("{prefix}{}.bias", 2 * i), vec![l.outputs], bias));
        }
    }
    let views = tensors
        .iter()
        .map(|(name, shape, bytes)| {
            TensorView::new(Dtype::F32, shape.clone(), bytes).map(|v| (name.clone(), v)).map_err(|e| e.to_string())
        })
        .collect::<Result<Vec<_>, String>>()?;
    let about: HashMap<String, String> = about.clone().into_iter().collect();
    let bytes =
        safetensors::serialize(views, Some(about)).map_err(|e| format!("cannot write the safetensors file: {e}"))?;
    canonical(bytes)
}

/// The file with its JSON header's keys in sorted order: the crate writes `__metadata__`
/// from a `HashMap`, whose order differs between runs, and a checkpoint's bytes (and the
/// digests its `checkpoint.json` records) must be the same for the same training.
fn canonical(bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let bad = |e: &dyn std::fmt::Display| format!("cannot write the safetensors header: {e}");
    let n =
        bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default())).ok_or_else(|| bad(&"empty"))?;
    let end = 8 + usize::try_from(n).map_err(|e| bad(&e))?;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(bytes.get(8..end).ok_or_else(|| bad(&"short"))?).map_err(|e| bad(&e))?;
    let sorted: BTreeMap<&String, serde_json::Value> = header
        .iter()
        .map(|(k, v)| {
            let v = match v.as_object() {
                Some(o) => serde_json::to_value(o.iter().collect::<BTreeMap<_, _>>()).map_err(|e| bad(&e))?,
                None => v.clone(),
            };
            Ok((k, v))
        })
        .collect::<Result<_, String>>()?;
    let mut text = serde_json::to_vec(&sorted).map_err(|e| bad(&e))?;
    // the data starts 8-byte aligned, as the crate writes it
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - end);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[end..]);
    Ok(out)
}

/// A value's JSON text for a file's `__metadata__` (plain structs of numbers and strings,
/// which always serialise).
pub fn json_text<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// The layers of the network under `prefix` in safetensors `bytes` (the inverse of
/// [`to_safetensors`]), checked against the expected `[inputs, outputs]` shapes.
pub fn read_network(bytes: &[u8], prefix: &str, shapes: &[[usize; 2]]) -> Result<Vec<Dense>, String> {
    let file = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
    let floats = |name: &str, shape: &[usize]| -> Result<Vec<f32>, String> {
        let t = file.tensor(name).map_err(|e| format!("{name}: {e}"))?;
        if t.dtype() != Dtype::F32 || t.shape() != shape {
            return Err(format!("{name} is {:?} {:?}, expected F32 {shape:?}", t.dtype(), t.shape()));
        }
        Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    };
    shapes
        .iter()
        .enumerate()
        .map(|(i, &[inputs, outputs])| {
            let w = floats(&format!("{prefix}{}.weight", 2 * i), &[outputs, inputs])?;
            let bias = floats(&format!("{prefix}{}.bias", 2 * i), &[outputs])?;
            let mut weight = vec![0.0; inputs * outputs];
            for o in 0..outputs {
                for x in 0..inputs {
                    weight[x * outputs + o] = w[o * inputs + x];
                }
            }
            Ok(Dense { inputs, outputs, weight, bias })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layers() -> Vec<Dense> {
        let dense = |inputs: usize, outputs: usize, k: f32| Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(|i| k * (i as f32 + 1.0)).collect(),
            bias: (0..outputs).map(|i| -(i as f32) - k).collect(),
        };
        vec![dense(3, 2, 0.5), dense(2, 1, -0.25)]
    }

    #[test]
    fn layers_round_trip_through_torch_s_layout() {
        let l = layers();
        let about = BTreeMap::from([("network".to_string(), "test".to_string())]);
        let bytes = to_safetensors(&[("", &l), ("q2.", &l[..1])], &about).expect("write");
        assert_eq!(read_network(&bytes, "", &[[3, 2], [2, 1]]).expect("read"), l);
        assert_eq!(read_network(&bytes, "q2.", &[[3, 2]]).expect("read"), l[..1]);
        let file = SafeTensors::deserialize(&bytes).expect("parse");
        // torch's Linear: weight [outputs, inputs]; ours is inputs × outputs, row-major
        let w = file.tensor("0.weight").expect("0.weight");
        assert_eq!(w.shape(), [2, 3]);
        let first_row: Vec<f32> =
            w.data()[..12].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        assert_eq!(first_row, [l[0].weight[0], l[0].weight[2], l[0].weight[4]]);
        assert!(file.tensor("2.bias").is_ok() && file.tensor("1.weight").is_err(), "ReLUs take the odd indices");
        let (_, meta) = SafeTensors::read_metadata(&bytes).expect("metadata");
        assert_eq!(meta.metadata().as_ref().and_then(|m| m.get("network")).map(String::as_str), Some("test"));
        // the same networks give the same bytes, whatever order the metadata map iterates in
        let many = BTreeMap::from_iter((0..12).map(|i| (format!("key{i}"), format!("value {i}"))));
        let first = to_safetensors(&[("", &l)], &many).expect("write");
        assert!((0..20).all(|_| to_safetensors(&[("", &l)], &many).expect("write") == first));
        let header = u64::from_le_bytes(first[..8].try_into().expect("8 bytes"));
        assert_eq!(header % 8, 0, "the data stays 8-byte aligned");
        assert_eq!(read_network(&first, "", &[[3, 2], [2, 1]]).expect("read back"), l);
        let e = read_network(&bytes, "", &[[4, 2]]).expect_err("wrong shape");
        assert!(e.contains("0.weight") && e.contains("[2, 4]"), "{e}");
    }
}
