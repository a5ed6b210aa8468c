//! (being written)
use crate::error::Result;
use crate::scene::{LoadOptions, Scene};
use std::path::Path;

pub fn load(path: &Path, _opts: &LoadOptions) -> Result<Scene> {
    let format = crate::formats::detect(path)?;
    crate::formats::read(format, path)
}
