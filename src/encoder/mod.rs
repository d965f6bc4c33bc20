//! Learned behaviour descriptors: the autoencoder, its input scaling and its training.

pub mod model;
pub mod network;
pub mod train;
