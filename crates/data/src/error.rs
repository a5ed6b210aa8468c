//! Errors of the data layer. Every error names the file it is about and says what is
//! wrong with it, so the user can fix the input.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or folder could not be read or written.
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    /// A file was read but its content is wrong (truncated, malformed, bad values).
    #[error("{}: {msg}", path.display())]
    Invalid { path: PathBuf, msg: String },
    /// No loader recognises the path.
    #[error("{}: unknown scene format: {msg}", path.display())]
    UnknownFormat { path: PathBuf, msg: String },
}

impl DataError {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        DataError::Io { path: path.as_ref().to_path_buf(), cause: source }
    }

    pub fn invalid(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        DataError::Invalid { path: path.as_ref().to_path_buf(), msg: msg.into() }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            DataError::Io { path, .. } | DataError::Invalid { path, .. } | DataError::UnknownFormat { path, .. } => {
                path
            }
        }
    }
}

pub type Result<T, E = DataError> = std::result::Result<T, E>;

/// Reads a whole file, naming it in the error.
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| DataError::io(path, e))
}

/// Reads a whole text file, naming it in the error. A UTF-8 byte-order mark at the start
/// (what some Windows editors write) is dropped, so parsers see the text itself.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = read_file(path)?;
    let mut text = String::from_utf8(bytes).map_err(|_| DataError::invalid(path, "file is not valid UTF-8 text"))?;
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// Creates a folder and its parents, naming it in the error.
pub fn create_dir(path: &Path) -> Result<()> {
    geom::create_dir_all(path).map_err(|e| DataError::io(path, e))
}

/// Writes a file atomically (temporary file, then rename), naming it in the error.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    geom::write_atomic(path, bytes).map_err(|e| DataError::io(path, e))
}
