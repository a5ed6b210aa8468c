//! Named f32 tensors with string metadata in the safetensors layout (an 8-byte
//! little-endian header length, a JSON header `{name: {dtype, shape, data_offsets}, …,
//! "__metadata__": {…}}` padded to 8 bytes, then the raw little-endian data), so
//! checkpoints and frozen priors open in any safetensors reader. Writes are atomic
//! (temporary file, then rename); reads check every offset against the file size.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}: not a valid checkpoint: {msg}", path.display())]
    Invalid { path: PathBuf, msg: String },
}

/// One tensor: shape and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// A set of named tensors and metadata strings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tensors {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
}

#[derive(Serialize, Deserialize)]
struct Entry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// What a training run has done so far, kept in its checkpoints so that a resumed run
/// reports the whole run's figures (time, throughput, last PSNR) and not only those of the
/// process that finished it — one resumed from its last step would otherwise report 0 s
/// and 0 rays/s. Checkpoints written before these keys load as zeros.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunLedger {
    /// Seconds spent training, over every process of the run.
    pub train_seconds: f64,
    /// Rays trained on.
    pub rays: u64,
    /// Samples evaluated (where the stage counts them).
    pub samples: u64,
    /// The latest (smoothed, where the stage smooths it) training PSNR.
    pub psnr: f64,
}

impl RunLedger {
    const KEYS: [&'static str; 4] = ["ledger.train_seconds", "ledger.rays", "ledger.samples", "ledger.psnr"];

    /// This ledger (the run before the current process) continued by what the current
    /// process has done: `seconds` of training, `rays`, `samples`, and the latest `psnr`.
    pub fn continued(&self, seconds: f64, rays: u64, samples: u64, psnr: f64) -> RunLedger {
        RunLedger {
            train_seconds: self.train_seconds + seconds,
            rays: self.rays + rays,
            samples: self.samples + samples,
            psnr,
        }
    }

    /// Writes the ledger into `t`'s metadata.
    pub fn write(&self, t: &mut Tensors) {
        let values =
            [self.train_seconds.to_string(), self.rays.to_string(), self.samples.to_string(), self.psnr.to_string()];
        for (k, v) in Self::KEYS.iter().zip(values) {
            t.metadata.insert((*k).into(), v);
        }
    }

    /// Reads a ledger written by [`RunLedger::write`]; absent keys read as 0, a key that is
    /// not a number is an error naming the file.
    pub fn read(t: &Tensors, path: &Path) -> Result<Self, CheckpointError> {
        fn get<T: std::str::FromStr + Default>(t: &Tensors, k: &str, path: &Path) -> Result<T, CheckpointError> {
            match t.metadata.get(k) {
                None => Ok(T::default()),
                Some(v) => v.parse().map_err(|_| CheckpointError::Invalid {
                    path: path.into(),
                    msg: format!("'{k}' is not a number: {v}"),
                }),
            }
        }
        Ok(RunLedger {
            train_seconds: get(t, Self::KEYS[0], path)?,
            rays: get(t, Self::KEYS[1], path)?,
            samples: get(t, Self::KEYS[2], path)?,
            psnr: get(t, Self::KEYS[3], path)?,
        })
    }
}

impl Tensors {
    pub fn insert(&mut self, name: &str, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.insert(name.to_string(), Tensor { shape, data });
    }

    /// Stores the first and second moments of optimisers as `adam{i}.m` / `adam{i}.v`.
    pub fn insert_adam_moments(&mut self, opts: &[crate::Adam]) {
        for (i, o) in opts.iter().enumerate() {
            self.insert(&format!("adam{i}.m"), vec![o.m.len()], o.m.clone());
            self.insert(&format!("adam{i}.v"), vec![o.v.len()], o.v.clone());
        }
    }

    /// Reads moments written by [`Tensors::insert_adam_moments`] into optimisers of the same sizes.
    pub fn read_adam_moments(&self, opts: &mut [crate::Adam], path: &Path) -> Result<(), CheckpointError> {
        for (i, o) in opts.iter_mut().enumerate() {
            let n = o.m.len();
            o.m.copy_from_slice(self.values(&format!("adam{i}.m"), n, path)?);
            o.v.copy_from_slice(self.values(&format!("adam{i}.v"), n, path)?);
        }
        Ok(())
    }

    /// The tensor `name`, or an error naming the file and the missing entry.
    pub fn get(&self, name: &str, path: &Path) -> Result<&Tensor, CheckpointError> {
        self.tensors
            .get(name)
            .ok_or_else(|| CheckpointError::Invalid { path: path.into(), msg: format!("missing tensor '{name}'") })
    }

    /// The tensor `name`'s values, checked to have `len` of them.
    pub fn values(&self, name: &str, len: usize, path: &Path) -> Result<&[f32], CheckpointError> {
        let t = self.get(name, path)?;
        if t.data.len() != len {
            return Err(CheckpointError::Invalid {
                path: path.into(),
                msg: format!("tensor '{name}' has {} values, expected {len}", t.data.len()),
            });
        }
        Ok(&t.data)
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        let mut offset = 0;
        for (name, t) in &self.tensors {
            let len = t.data.len() * 4;
            let e = Entry { dtype: "F32".into(), shape: t.shape.clone(), data_offsets: [offset, offset + len] };
            header.insert(name.clone(), serde_json::to_value(e).expect("entries serialise"));
            offset += len;
        }
        if !self.metadata.is_empty() {
            header.insert("__metadata__".into(), serde_json::to_value(&self.metadata).expect("strings serialise"));
        }
        let mut h = serde_json::to_vec(&header).expect("the header serialises");
        while !h.len().is_multiple_of(8) {
            h.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + h.len() + offset);
        out.extend_from_slice(&(h.len() as u64).to_le_bytes());
        out.extend_from_slice(&h);
        for t in self.tensors.values() {
            for v in &t.data {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let bad = |msg: String| CheckpointError::Invalid { path: path.into(), msg };
        if bytes.len() < 8 {
            return Err(bad("shorter than its 8-byte header length (truncated)".into()));
        }
        let hlen = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
        let body_start = 8usize
            .checked_add(hlen)
            .filter(|e| *e <= bytes.len())
            .ok_or_else(|| bad("header runs past the end of the file (truncated)".into()))?;
        let header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..body_start]).map_err(|e| bad(format!("header is not JSON: {e}")))?;
        let body = &bytes[body_start..];
        let mut out = Tensors::default();
        for (name, v) in header {
            if name == "__metadata__" {
                out.metadata = serde_json::from_value(v).map_err(|e| bad(format!("bad metadata: {e}")))?;
                continue;
            }
            let e: Entry = serde_json::from_value(v).map_err(|e| bad(format!("bad entry '{name}': {e}")))?;
            if e.dtype != "F32" {
                return Err(bad(format!("tensor '{name}' has dtype {}, only F32 is supported", e.dtype)));
            }
            let [a, b] = e.data_offsets;
            let n: usize = e.shape.iter().product();
            if a > b || b > body.len() || b - a != n * 4 {
                return Err(bad(format!(
                    "tensor '{name}' has offsets {a}..{b} for shape {:?} in {} data bytes (truncated?)",
                    e.shape,
                    body.len()
                )));
            }
            let data = body[a..b].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
            out.tensors.insert(name, Tensor { shape: e.shape, data });
        }
        Ok(out)
    }

    /// Writes atomically: a temporary file beside `path`, then a rename.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        geom::write_atomic(path, &self.to_bytes())
            .map_err(|source| CheckpointError::Io { path: path.into(), cause: source })
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io { path: path.into(), cause: source })?;
        Self::from_bytes(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let mut t = Tensors::default();
        t.insert("a", vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        t.insert("b", vec![1], vec![-7.5]);
        t.metadata.insert("step".into(), "0.003".into());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.safetensors");
        t.save(&p).unwrap();
        assert_eq!(Tensors::load(&p).unwrap(), t);
        let bytes = std::fs::read(&p).unwrap();
        let err = Tensors::from_bytes(&bytes[..bytes.len() - 4], &p).unwrap_err().to_string();
        assert!(err.contains("x.safetensors") && err.contains("truncated"), "{err}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
    }
}
