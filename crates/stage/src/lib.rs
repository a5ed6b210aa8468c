//! What every training stage shares. [`layers`]: a stage's configuration is built in
//! layers (the defaults, a preset, a user's file, the `--quality` trade-off, command-line
//! flags, the prior's survey), each key remembering which layer set it, and the run folder's
//! `config.toml` says so beside every value.

pub mod layers;

pub use layers::Layered;
