//! bf16 convolutions on AMX tiles (1×1, 3×3, learned upsampling), each with the
//! signature of its fp32 kernel and a scalar reference that emulates it.
//!
//! A tile job computes 32 pixels × 32 output channels (two A blocks × two B
//! blocks, four accumulators) over `steps` K steps of 32 channels; a 3×3 layer's
//! steps run tap by tap (dy, then dx), each over the staged channels. The
//! references sum in that order too, but the tile unit's internal order and
//! rounding are not documented bit for bit (measured: sequential fp32 sums
//! differ in the last bits for ~20 % of outputs), so random data compare within
//! a dot-product bound and multiples of 0.25 compare exactly.

mod conv1x1;
mod conv3x3;
mod jobs;
mod pack;
pub(crate) use pack::other_bf16_neighbour;

pub use super::layout::{LayerOut, reserve_staging, staged_flat_len, staged_row_len};
pub use conv1x1::*;
pub use conv3x3::*;
