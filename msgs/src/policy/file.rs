//! Reading and writing policy files (safetensors), with the checks that make a bad file a clear
//! error instead of a wrong controller.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use super::{Layer, Normalization, Policy, PolicyMeta, FORMAT, FORMAT_VERSION};

/// Why a policy file was refused. Each variant says which check failed.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("cannot read policy file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("policy file is truncated: {0}")]
    Truncated(String),
    #[error("policy file is corrupted: {0}")]
    Corrupted(String),
    #[error("not a policy file: {0}")]
    NotAPolicy(String),
    #[error("policy file format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion { found: String, supported: u32 },
    #[error("policy file has inconsistent tensor shapes: {0}")]
    Shape(String),
    #[error("policy file has non-finite values in `{0}`")]
    NonFinite(String),
    #[error("policy file is invalid: {0}")]
    Invalid(String),
    #[error("policy does not match this robot: {0}")]
    WrongRobot(String),
}

/// FNV-1a, 64 bit: small, dependency-free, and enough to catch accidental corruption.
fn fnv1a(chunks: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for c in chunks {
        for b in *c {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The tensors of a policy, by name, as little-endian bytes with their shapes.
pub(super) fn tensors(policy: &Policy) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    let mut out = Vec::new();
    for (i, l) in policy.layers.iter().enumerate() {
        out.push((
            format!("layer{i}.weight"),
            vec![l.outputs, l.inputs],
            f64_bytes(&l.weight),
        ));
        out.push((
            format!("layer{i}.bias"),
            vec![l.outputs],
            f64_bytes(&l.bias),
        ));
    }
    let n = &policy.norm;
    for (name, v) in [
        ("input_mean", &n.input_mean),
        ("input_std", &n.input_std),
        ("output_mean", &n.output_mean),
        ("output_std", &n.output_std),
    ] {
        out.push((name.to_string(), vec![v.len()], f64_bytes(v)));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

pub(super) fn checksum(meta_json: &str, tensors: &[(String, &[u8])]) -> String {
    let mut chunks: Vec<&[u8]> = vec![meta_json.as_bytes()];
    chunks.extend(tensors.iter().map(|(_, b)| *b));
    format!("{:016x}", fnv1a(&chunks))
}

impl Policy {
    /// The policy as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let meta_json =
            serde_json::to_string(&self.meta).map_err(|e| PolicyError::Invalid(e.to_string()))?;
        let ts = tensors(self);
        let named: Vec<(String, &[u8])> = ts
            .iter()
            .map(|(n, _, b)| (n.clone(), b.as_slice()))
            .collect();
        let sum = checksum(&meta_json, &named);
        let mut info = HashMap::new();
        info.insert("format".to_string(), FORMAT.to_string());
        info.insert("format_version".to_string(), FORMAT_VERSION.to_string());
        info.insert("meta".to_string(), meta_json);
        info.insert("checksum".to_string(), sum);
        let views = ts
            .iter()
            .map(|(n, shape, b)| {
                TensorView::new(Dtype::F64, shape.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| PolicyError::Shape(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        safetensors::serialize(views, Some(info)).map_err(|e| PolicyError::Invalid(e.to_string()))
    }

    /// Writes the policy to `path` atomically (a temporary file renamed into place), so a
    /// reader never sees half a file.
    pub fn write(&self, path: &Path) -> Result<(), PolicyError> {
        let bytes = self.to_bytes()?;
        let io = |source| PolicyError::Io {
            path: path.display().to_string(),
            source,
        };
        let tmp = path.with_extension("safetensors.tmp");
        std::fs::write(&tmp, bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads and validates a policy file.
    pub fn read(path: &Path) -> Result<Policy, PolicyError> {
        let bytes = std::fs::read(path).map_err(|source| PolicyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Policy::from_bytes(&bytes)
    }

    /// Parses and validates policy bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Policy, PolicyError> {
        // Truncation first, from the 8-byte header length and the header's own offsets.
        if bytes.len() < 8 {
            return Err(PolicyError::Truncated(format!(
                "{} bytes, not even a header length",
                bytes.len()
            )));
        }
        let header_len = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        if header_len > (bytes.len() - 8) as u64 {
            return Err(PolicyError::Truncated(format!(
                "header of {header_len} bytes announced, {} present",
                bytes.len() - 8
            )));
        }
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| classify(e, bytes.len()))?;
        let data_len = header.data_len();
        let have = bytes.len() - 8 - header_len as usize;
        if have < data_len {
            return Err(PolicyError::Truncated(format!(
                "tensor data of {data_len} bytes announced, {have} present"
            )));
        }
        let st = SafeTensors::deserialize(bytes).map_err(|e| classify(e, bytes.len()))?;
        let info = header
            .metadata()
            .as_ref()
            .ok_or_else(|| PolicyError::NotAPolicy("no metadata".into()))?;
        match info.get("format") {
            Some(f) if f == FORMAT => {}
            Some(f) => {
                return Err(PolicyError::NotAPolicy(format!(
                    "format is `{f}`, expected `{FORMAT}`"
                )))
            }
            None => return Err(PolicyError::NotAPolicy("no `format` metadata".into())),
        }
        let version = info.get("format_version").cloned().unwrap_or_default();
        if version != FORMAT_VERSION.to_string() {
            return Err(PolicyError::UnsupportedVersion {
                found: if version.is_empty() {
                    "(none)".into()
                } else {
                    version
                },
                supported: FORMAT_VERSION,
            });
        }
        let meta_json = info
            .get("meta")
            .ok_or_else(|| PolicyError::NotAPolicy("no `meta` metadata".into()))?;
        let mut names: Vec<&str> = st.names();
        names.sort();
        let mut raw: Vec<(String, &[u8])> = Vec::new();
        for name in &names {
            let t = st
                .tensor(name)
                .map_err(|e| PolicyError::Corrupted(e.to_string()))?;
            raw.push((name.to_string(), t.data()));
        }
        let want = checksum(meta_json, &raw);
        match info.get("checksum") {
            Some(c) if *c == want => {}
            Some(c) => {
                return Err(PolicyError::Corrupted(format!(
                    "checksum {c} does not match contents ({want})"
                )))
            }
            None => return Err(PolicyError::Corrupted("no checksum".into())),
        }
        let meta: PolicyMeta = serde_json::from_str(meta_json)
            .map_err(|e| PolicyError::Invalid(format!("metadata: {e}")))?;
        let tensor = |name: &str| -> Result<(Vec<usize>, Vec<f64>), PolicyError> {
            let t = st
                .tensor(name)
                .map_err(|_| PolicyError::Shape(format!("tensor `{name}` is missing")))?;
            if t.dtype() != Dtype::F64 {
                return Err(PolicyError::Shape(format!(
                    "tensor `{name}` is {:?}, expected F64",
                    t.dtype()
                )));
            }
            let v = t
                .data()
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect();
            Ok((t.shape().to_vec(), v))
        };
        let count = names.iter().filter(|n| n.ends_with(".weight")).count();
        let mut layers = Vec::with_capacity(count);
        for i in 0..count {
            let (ws, w) = tensor(&format!("layer{i}.weight"))?;
            let (bs, b) = tensor(&format!("layer{i}.bias"))?;
            if ws.len() != 2 || bs.len() != 1 || bs[0] != ws[0] {
                return Err(PolicyError::Shape(format!(
                    "layer{i}: weight {ws:?}, bias {bs:?}"
                )));
            }
            layers.push(Layer {
                inputs: ws[1],
                outputs: ws[0],
                weight: w,
                bias: b,
            });
        }
        let vector = |name: &str| -> Result<Vec<f64>, PolicyError> {
            let (s, v) = tensor(name)?;
            if s.len() != 1 {
                return Err(PolicyError::Shape(format!(
                    "`{name}` has shape {s:?}, expected a vector"
                )));
            }
            Ok(v)
        };
        let norm = Normalization {
            input_mean: vector("input_mean")?,
            input_std: vector("input_std")?,
            output_mean: vector("output_mean")?,
            output_std: vector("output_std")?,
        };
        Policy::new(meta, layers, norm)
    }
}

/// Maps a safetensors error to truncated or corrupted.
fn classify(e: safetensors::SafeTensorError, len: usize) -> PolicyError {
    use safetensors::SafeTensorError as E;
    match e {
        E::MetadataIncompleteBuffer | E::HeaderTooSmall => {
            PolicyError::Truncated(format!("{e} ({len} bytes)"))
        }
        other => PolicyError::Corrupted(other.to_string()),
    }
}
