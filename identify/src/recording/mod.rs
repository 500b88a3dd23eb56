//! Step recordings in and out: the CSV layer, the recording with its checks and units,
//! the error model of quantized channels, and synthetic recordings.

pub mod data;
pub mod quantization;
mod recording_csv;
pub mod synth;
