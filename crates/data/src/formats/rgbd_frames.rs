//! (being written)
use crate::error::{DataError, Result};
use crate::scene::Scene;
use std::path::Path;

pub fn detect(_path: &Path) -> bool {
    false
}

pub fn read(path: &Path) -> Result<Scene> {
    Err(DataError::invalid(path, "not yet supported"))
}

pub fn write(_scene: &Scene, dir: &Path) -> Result<()> {
    Err(DataError::invalid(dir, "not yet supported"))
}
