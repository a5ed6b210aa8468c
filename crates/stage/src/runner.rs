//! The training loop every stage shares: the run folder, resume from its checkpoint, the
//! resolved configuration in `config.toml`, one line of `log.jsonl` every [`LOG_EVERY`]
//! steps, a checkpoint every so often, a progress line with the rate, the ETA and the
//! stage's figures, and the run's time ledger across processes.
//!
//! A stage implements [`Trainable`]; [`train`] drives it to its last step with the run's
//! [`RunOptions`].

use crate::progress::Progress;
use crate::Layered;
use engine::checkpoint::RunLedger;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Steps between lines of `log.jsonl` (the last step, and any step the stage marks as
/// notable, are logged too).
pub const LOG_EVERY: usize = 25;

/// What one step reports to the loop.
pub struct StepReport<L> {
    /// The step's record for `log.jsonl`.
    pub log: L,
    /// Work of the step: rays and samples (0 where the stage does not count them).
    pub rays: u64,
    pub samples: u64,
    /// The step's training PSNR (NaN: none, e.g. a step that was rolled back).
    pub psnr: f64,
    /// Figures for the progress line, after the smoothed PSNR.
    pub figures: Vec<(&'static str, f64)>,
    /// Log this step whatever its number (a roll-back).
    pub notable: bool,
}

/// A stage's trainer as the loop sees it.
pub trait Trainable {
    type Log: Serialize;
    type Error;
    /// Finished steps.
    fn step(&self) -> usize;
    fn train_step(&mut self) -> Result<StepReport<Self::Log>, Self::Error>;
    /// The run's figures kept in the checkpoint.
    fn ledger(&self) -> RunLedger;
    fn set_ledger(&mut self, ledger: RunLedger);
    fn save_checkpoint(&self, path: &Path) -> Result<(), Self::Error>;
    fn load_checkpoint(&mut self, path: &Path) -> Result<(), Self::Error>;
    /// An error about a file of the run folder.
    fn io_error(path: &Path, e: std::io::Error) -> Self::Error;
}

/// A stage's run: its folder, its configuration and how the loop runs it.
#[derive(Debug, Clone)]
pub struct RunOptions<C> {
    pub out: PathBuf,
    /// The configuration with the layer that set each key (written into `config.toml`).
    pub config: Layered<C>,
    pub seed: u64,
    /// Continue from `out/checkpoint.safetensors` when it exists.
    pub resume: bool,
    /// Steps between checkpoints (0: only the last).
    pub checkpoint_every: usize,
    /// Write PNG renders of the held-out views.
    pub renders: bool,
    pub quiet: bool,
}

impl<C> RunOptions<C> {
    /// A progress report of `total` steps from `start_step`, silent when `quiet`.
    pub fn progress(&self, label: &str, total: usize, start_step: usize, unit: &'static str) -> Progress {
        let p = Progress::new(label, total, start_step, unit);
        if self.quiet {
            p.quiet()
        } else {
            p
        }
    }
}

/// Refuses to start over on a folder holding a checkpoint unless resuming (the earlier
/// run would be lost), creates the run folder, resumes, writes `config.toml`, trains to the last step with
/// its log, checkpoints and progress, and writes the last checkpoint. The trainer was
/// built (and so its configuration and scene checked) before this, so a refused run
/// leaves the folder as it was.
/// `name` is the stage's on the progress line, `total` the run's steps.
pub fn train<T: Trainable, C: Serialize + DeserializeOwned + Clone>(
    t: &mut T,
    name: &str,
    total: usize,
    o: &RunOptions<C>,
) -> Result<(), T::Error> {
    let ckpt = o.out.join("checkpoint.safetensors");
    if !o.resume && ckpt.is_file() {
        let why = "holds the checkpoint of an earlier run, which starting over would overwrite: add --resume to continue it, or remove it (or choose another --out) to start over";
        return Err(T::io_error(&ckpt, std::io::Error::new(std::io::ErrorKind::AlreadyExists, why)));
    }
    geom::create_dir_all(&o.out).map_err(|e| T::io_error(&o.out, e))?;
    geom::remove_stale_temporaries(&o.out);
    if o.resume && ckpt.is_file() {
        t.load_checkpoint(&ckpt)?;
        if !o.quiet {
            eprintln!("{name}: resumed from {} at step {}", ckpt.display(), t.step());
        }
    }
    // Written once the checkpoint (if any) has been accepted, so it always describes it.
    let cfg_path = o.out.join("config.toml");
    geom::write_atomic(&cfg_path, o.config.annotated_toml().as_bytes()).map_err(|e| T::io_error(&cfg_path, e))?;
    let log_path = o.out.join("log.jsonl");
    let mut log =
        std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(|e| T::io_error(&log_path, e))?;
    let mut progress = o.progress(name, total, t.step(), "rays");
    let start = Instant::now();
    // The figures of the run before this process (zero unless resumed).
    let before = t.ledger();
    let (mut rays, mut samples, mut psnr) = (0u64, 0u64, before.psnr);
    let ledger_now =
        |rays: u64, samples: u64, psnr: f64| before.continued(start.elapsed().as_secs_f64(), rays, samples, psnr);
    while t.step() < total {
        let r = t.train_step()?;
        rays += r.rays;
        samples += r.samples;
        if r.psnr.is_finite() {
            psnr = if psnr == 0.0 { r.psnr } else { 0.95 * psnr + 0.05 * r.psnr };
        }
        let step = t.step();
        let mut figures = vec![("PSNR", psnr)];
        figures.extend(r.figures.iter().copied());
        progress.update(step, rays as f64, &figures);
        if step.is_multiple_of(LOG_EVERY) || step == total || r.notable {
            let line = serde_json::to_string(&r.log).unwrap_or_default();
            writeln!(log, "{line}").map_err(|e| T::io_error(&log_path, e))?;
        }
        if o.checkpoint_every > 0 && step.is_multiple_of(o.checkpoint_every) && step < total {
            t.set_ledger(ledger_now(rays, samples, psnr));
            t.save_checkpoint(&ckpt)?;
        }
    }
    t.set_ledger(ledger_now(rays, samples, psnr));
    t.save_checkpoint(&ckpt)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stage whose state is a counter; its checkpoint holds the step and the ledger.
    struct Counter {
        step: usize,
        ledger: RunLedger,
        fail_at: Option<usize>,
    }

    impl Trainable for Counter {
        type Log = serde_json::Value;
        type Error = String;
        fn step(&self) -> usize {
            self.step
        }
        fn train_step(&mut self) -> Result<StepReport<Self::Log>, String> {
            if Some(self.step) == self.fail_at {
                return Err(format!("stopped at {}", self.step));
            }
            self.step += 1;
            Ok(StepReport {
                log: serde_json::json!({ "step": self.step }),
                rays: 10,
                samples: 20,
                psnr: 20.0,
                figures: vec![],
                notable: self.step == 3,
            })
        }
        fn ledger(&self) -> RunLedger {
            self.ledger
        }
        fn set_ledger(&mut self, ledger: RunLedger) {
            self.ledger = ledger;
        }
        fn save_checkpoint(&self, path: &Path) -> Result<(), String> {
            let text = format!("{} {} {}", self.step, self.ledger.rays, self.ledger.samples);
            std::fs::write(path, text).map_err(|e| e.to_string())
        }
        fn load_checkpoint(&mut self, path: &Path) -> Result<(), String> {
            let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
            let v: Vec<u64> = text.split(' ').map(|w| w.parse().unwrap()).collect();
            self.step = v[0] as usize;
            self.ledger = RunLedger { rays: v[1], samples: v[2], ..Default::default() };
            Ok(())
        }
        fn io_error(path: &Path, e: std::io::Error) -> String {
            format!("{}: {e}", path.display())
        }
    }

    #[test]
    fn a_run_logs_checkpoints_and_resumes_where_it_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        #[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
        struct Config {
            iterations: usize,
        }
        let o = RunOptions {
            out: out.clone(),
            config: Layered::new(Config { iterations: 60 }),
            seed: 0,
            resume: true,
            checkpoint_every: 20,
            renders: false,
            quiet: true,
        };
        // Killed after step 45: the checkpoint holds step 40.
        let mut c = Counter { step: 0, ledger: RunLedger::default(), fail_at: Some(45) };
        assert_eq!(train(&mut c, "test", 60, &o).unwrap_err(), "stopped at 45");
        assert_eq!(std::fs::read_to_string(out.join("config.toml")).unwrap(), "iterations = 60  # default\n");
        assert_eq!(std::fs::read_to_string(out.join("checkpoint.safetensors")).unwrap(), "40 400 800");
        // Resumed: from step 40, with the ledger of the first 40 steps, to the end.
        let mut c = Counter { step: 0, ledger: RunLedger::default(), fail_at: None };
        train(&mut c, "test", 60, &o).unwrap();
        assert_eq!(c.step, 60);
        assert_eq!((c.ledger.rays, c.ledger.samples), (600, 1200));
        // Every 25th step, the notable step 3 and the last, from both processes.
        let log = std::fs::read_to_string(out.join("log.jsonl")).unwrap();
        let steps: Vec<u64> = log
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap())
            .collect();
        assert_eq!(steps, [3, 25, 50, 60]);
        // Without resume the earlier run's checkpoint is not overwritten: the run is refused.
        let mut c = Counter { step: 0, ledger: RunLedger::default(), fail_at: None };
        let err = train(&mut c, "test", 5, &RunOptions { resume: false, ..o.clone() }).unwrap_err().to_string();
        assert!(err.contains("checkpoint.safetensors") && err.contains("--resume"), "{err}");
        assert_eq!(c.step, 0);
        // Once it is removed, a fresh run starts over.
        std::fs::remove_file(out.join("checkpoint.safetensors")).unwrap();
        train(&mut c, "test", 5, &RunOptions { resume: false, ..o }).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("checkpoint.safetensors")).unwrap(), "5 50 100");
    }
}
