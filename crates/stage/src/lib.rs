//! What every training stage shares: [`layers`], the configuration built in layers (the
//! defaults, a preset, a user's file, the `--quality` trade-off, command-line flags, the
//! prior's survey), each key remembering which layer set it, written into the run
//! folder's `config.toml` beside every value; [`runner`], the training loop with the run
//! folder, resume, checkpoints, `log.jsonl`, progress and the time ledger; [`progress`],
//! the progress line.

pub mod layers;
pub mod progress;
pub mod runner;

pub use layers::Layered;
