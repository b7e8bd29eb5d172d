//! Viewer tests: the model against the decoder, the views rendered headless with egui_kittest
//! (labels, track plots, snapshots), bad input, and the `viewer` binary's `--screenshot`.

mod cli;
mod fixture;
mod model;
mod seek;
mod views;
