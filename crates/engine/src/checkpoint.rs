//! Named f32 tensors with string metadata in the safetensors format, read and written by
//! the `safetensors` crate (which checks the header, every offset and size against the
//! file), so checkpoints and frozen priors open in any safetensors reader. Writes are
//! atomic (temporary file, then rename).

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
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

    /// The tensors (F32, little-endian) and the metadata in the safetensors format.
    pub fn to_bytes(&self) -> Result<Vec<u8>, safetensors::SafeTensorError> {
        let bytes: Vec<(&String, &Tensor, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(name, t)| (name, t, t.data.iter().flat_map(|v| v.to_le_bytes()).collect()))
            .collect();
        let views = bytes
            .iter()
            .map(|(name, t, b)| Ok((name.as_str(), TensorView::new(Dtype::F32, t.shape.clone(), b)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
        let metadata = (!self.metadata.is_empty())
            .then(|| self.metadata.iter().map(|(k, v)| (k.clone(), v.clone())).collect::<HashMap<_, _>>());
        safetensors::serialize(views, metadata)
    }

    /// Reads the safetensors format (the `safetensors` crate checks the header, the offsets
    /// and the sizes); only F32 tensors are taken, and only finite values (a file of a run
    /// that diverged is refused rather than trained on or resumed).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let bad = |msg: String| CheckpointError::Invalid { path: path.into(), msg };
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("not a readable safetensors file (truncated?): {e}")))?;
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("bad header: {e}")))?;
        let mut out = Tensors::default();
        if let Some(m) = meta.metadata() {
            out.metadata = m.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        }
        for (name, view) in st.iter() {
            if view.dtype() != Dtype::F32 {
                return Err(bad(format!("tensor '{name}' has dtype {:?}, only F32 is supported", view.dtype())));
            }
            let data: Vec<f32> =
                view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            let bad_values = data.iter().filter(|v| !v.is_finite()).count();
            if bad_values > 0 {
                return Err(bad(format!(
                    "tensor '{name}' holds {bad_values} values that are not finite (NaN or infinite): the run that wrote it diverged; train again, with a lower learning rate if it happens again"
                )));
            }
            out.tensors.insert(name.to_string(), Tensor { shape: view.shape().to_vec(), data });
        }
        Ok(out)
    }

    /// Writes atomically: a temporary file beside `path`, then a rename.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self
            .to_bytes()
            .map_err(|e| CheckpointError::Invalid { path: path.into(), msg: format!("cannot be written: {e}") })?;
        geom::write_atomic(path, &bytes).map_err(|source| CheckpointError::Io { path: path.into(), cause: source })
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

    /// A file of a run that diverged is refused, naming the tensor.
    #[test]
    fn non_finite_values_are_refused() {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut t = Tensors::default();
            t.insert("fine", vec![2], vec![1.0, 2.0]);
            t.insert("grid", vec![3], vec![0.5, bad, bad]);
            let p = Path::new("run/prior.safetensors");
            let err = Tensors::from_bytes(&t.to_bytes().unwrap(), p).unwrap_err().to_string();
            assert!(err.contains("prior.safetensors") && err.contains("'grid'") && err.contains("2 values"), "{err}");
        }
    }
}
