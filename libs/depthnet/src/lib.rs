//! Self-supervised monocular depth in candle (AF-SfMLearner / Monodepth2 method): the
//! differentiable pieces candle lacks (bilinear sampling, reflection padding, SSIM's 3×3
//! box filter), the photometric and smoothness losses, and the networks.
//! Also the inference path the `mono_depth` node runs (`inference`).

pub mod appearance_flow;
pub mod depth_net;
pub mod geometry;
pub mod inference;
pub mod layers;
pub mod losses;
pub mod pose_net;
pub mod sampler;
pub mod train;
