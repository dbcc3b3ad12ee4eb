//! The segmentation contract of the elevator detection: an image in, one label per pixel
//! out ([`crate::elevator::LABEL_ELEVATOR_DOOR`], [`crate::elevator::LABEL_ROBOT`], 0 for
//! anything else), as the paper's YOLACT network gives (IV.C.1, Fig. 6).
//!
//! Implementations: a network in an ONNX file ([`crate::OnnxSegmenter`], storey's own by
//! default), the simulator's true masks with a network's error model
//! (`storey_sim::SimSegmenter`), and whatever a user brings behind this trait.

use crate::Result;
use crate::apriltag::GrayImage;

/// Per-pixel labels of an image.
pub trait Segmenter {
    /// The labels of `image`, row-major, `width × height` of them.
    fn segment(&mut self, image: &GrayImage) -> Result<Vec<u8>>;
}
