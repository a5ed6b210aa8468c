//! Scenes from posed photographs: one [`Scene`] type and a loader per input format,
//! detected automatically.
//!
//! ```no_run
//! let scene = data::load(std::path::Path::new("my_capture"), &data::LoadOptions::default())?;
//! println!("{} frames, {} held out", scene.frames.len(), scene.heldout.len());
//! # Ok::<(), data::DataError>(())
//! ```
//!
//! Every loader reads the format's metadata into a described [`Scene`] (cameras, poses in
//! the OpenCV convention, paths of images and cues); [`load`] then checks it, decodes the
//! pixels in parallel, derives the bounds, the normalisation and the held-out split.

pub mod error;
pub mod formats;
pub mod image;
pub mod inspect;
pub mod load;
pub mod npy;
pub mod scene;
pub mod stereo;

pub use error::{DataError, Result};
pub use formats::detect;
pub use load::load;
pub use scene::{
    Background, DepthEncoding, DepthKind, DepthSource, Format, Frame, LoadOptions, Scene, SceneKind, Split,
};
