//! Progress of long runs on stderr: a bar with the step, rate, ETA and the current figures
//! (loss, PSNR, …). On a terminal one line is redrawn in place; otherwise (logs, CI) a
//! line is printed every `log_every` seconds and at the end.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

pub struct Progress {
    label: String,
    total: usize,
    start: Instant,
    last_draw: Instant,
    start_step: usize,
    tty: bool,
    log_every: Duration,
    /// Work items (rays, samples) per step, for the rate.
    unit: &'static str,
    quiet: bool,
}

impl Progress {
    /// A progress report of `total` steps, starting at `start_step` (non-zero on resume).
    pub fn new(label: &str, total: usize, start_step: usize, unit: &'static str) -> Self {
        let now = Instant::now();
        Progress {
            label: label.to_string(),
            total,
            start: now,
            last_draw: now - Duration::from_secs(3600),
            start_step,
            tty: std::io::stderr().is_terminal(),
            log_every: Duration::from_secs(10),
            unit,
            quiet: false,
        }
    }

    /// No output at all (tests).
    pub fn quiet(mut self) -> Self {
        self.quiet = true;
        self
    }

    /// Reports step `step` (1-based count of finished steps), `items` work items done since
    /// the start, and `figures` such as `[("loss", 0.01), ("PSNR", 27.3)]`.
    pub fn update(&mut self, step: usize, items: f64, figures: &[(&str, f64)]) {
        if self.quiet {
            return;
        }
        let now = Instant::now();
        let done = step >= self.total;
        let interval = if self.tty { Duration::from_millis(200) } else { self.log_every };
        if !done && now - self.last_draw < interval {
            return;
        }
        self.last_draw = now;
        let elapsed = (now - self.start).as_secs_f64().max(1e-9);
        let steps = (step - self.start_step.min(step)) as f64;
        let rate = items / elapsed;
        let eta = if steps > 0.0 { (self.total.saturating_sub(step)) as f64 * elapsed / steps } else { f64::NAN };
        let frac = step as f64 / self.total.max(1) as f64;
        let width = 24;
        let filled = ((frac * width as f64).round() as usize).min(width);
        let bar: String = "#".repeat(filled) + &"-".repeat(width - filled);
        let figs: Vec<String> = figures.iter().map(|(k, v)| format!("{k} {}", fmt_figure(*v))).collect();
        let line = format!(
            "{} [{bar}] {step}/{} {} {:.0} {}/s  elapsed {}  ETA {}",
            self.label,
            self.total,
            figs.join("  "),
            rate,
            self.unit,
            fmt_duration(elapsed),
            if eta.is_finite() { fmt_duration(eta) } else { "?".into() }
        );
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{line}");
            if done {
                let _ = writeln!(err);
            }
        } else {
            let _ = writeln!(err, "{line}");
        }
        let _ = err.flush();
    }
}

fn fmt_figure(v: f64) -> String {
    if v == 0.0 || (1e-3..1e4).contains(&v.abs()) {
        format!("{v:.4}")
    } else {
        format!("{v:.3e}")
    }
}

/// `1h02m`, `3m07s`, `12.3s`.
pub fn fmt_duration(s: f64) -> String {
    if s >= 3600.0 {
        format!("{}h{:02}m", (s / 3600.0) as u64, ((s % 3600.0) / 60.0) as u64)
    } else if s >= 60.0 {
        format!("{}m{:02}s", (s / 60.0) as u64, (s % 60.0) as u64)
    } else {
        format!("{s:.1}s")
    }
}
