//! What can go wrong building rays, samplers and metrics from a scene or a configuration.

/// Errors of the render layer. Each names the frame, value or size at fault and what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    #[error("the scene's images are not decoded ({images} images for {frames} frames): load it with decoding enabled")]
    NotDecoded { frames: usize, images: usize },
    #[error("the scene has no training frames: all {frames} are held out, by the dataset's own test split (give it training frames) or by the hold-out spacing")]
    NoTrainingFrames { frames: usize },
    #[error(
        "frame {index} ({name}): the image is {image_width}×{image_height} but its camera is \
         {camera_width}×{camera_height}; the loader must scale intrinsics with the image"
    )]
    ImageSizeMismatch {
        index: usize,
        name: String,
        image_width: u32,
        image_height: u32,
        camera_width: u32,
        camera_height: u32,
    },
    #[error("frame {index} ({name}): invalid camera: {reason}")]
    InvalidCamera { index: usize, name: String, reason: String },
    #[error("the scene normalisation has scale {scale}; it must be a positive finite number")]
    InvalidNormalization { scale: f64 },
    #[error("frame index {index} is out of range: the scene has {frames} frames")]
    FrameOutOfRange { index: usize, frames: usize },
    #[error("pixel ({col}, {row}) lies outside frame {index}, which is {width}×{height}")]
    PixelOutOfRange { index: usize, col: u32, row: u32, width: u32, height: u32 },
    #[error(
        "no training frame fits a {size}×{size} patch at a stride of {stride} px ({span} px wide): \
         use a smaller patch or stride"
    )]
    PatchTooLarge { size: u32, stride: u32, span: u64 },
    #[error("the sampling step is {0}; it must be a positive finite number")]
    InvalidStep(f32),
    #[error("the sampling box {min:?}..{max:?} is empty or not finite")]
    InvalidBox { min: [f32; 3], max: [f32; 3] },
    #[error("the occupancy grid resolution {0:?} must be at least 1 in every axis and at most 2048")]
    InvalidResolution([u32; 3]),
    #[error("the occupancy function returned {got} values for {expected} cell centres")]
    OccupancyLength { expected: usize, got: usize },
    #[error("the images to compare hold {a} and {b} values; both must be {width}×{height}×3 = {expected}")]
    ImageLength { a: usize, b: usize, width: usize, height: usize, expected: usize },
    #[error("SSIM needs images of at least {window}×{window} pixels; this one is {width}×{height}")]
    ImageTooSmall { width: usize, height: usize, window: usize },
}
