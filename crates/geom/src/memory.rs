//! The memory budget every size limit of the project is derived from.
//!
//! A command that would allocate in proportion to a number the user gives (a mesh
//! resolution, a ray count, an image size, an archive member's declared size) first works
//! out how many bytes that needs and refuses, with both figures, when it is more than the
//! budget, rather than being killed by the system half-way through writing its output.
//!
//! The budget is half of the machine's memory (`MemTotal` in `/proc/meminfo` on Linux),
//! 8 GiB where that cannot be read, or the value of the environment variable
//! [`ENV_VAR`] (`NERFPRIOR_MEMORY_BUDGET`): bytes, or a number with a `K`, `M`, `G` or `T`
//! suffix (binary multiples; `8G`, `1.5G`, `512MiB`).
//!
//! ```
//! use geom::memory::{parse_bytes, MemoryBudget};
//! assert_eq!(parse_bytes("8G"), Some(8 << 30));
//! let budget = MemoryBudget::from_sources(Some("1G"), None).unwrap();
//! assert!(budget.check("a buffer", Some(2 << 30)).unwrap_err().contains("more than the memory budget"));
//! ```

/// The environment variable that sets the budget.
pub const ENV_VAR: &str = "NERFPRIOR_MEMORY_BUDGET";

/// The budget where the machine's memory cannot be read.
pub const FALLBACK_BYTES: u64 = 8 << 30;

/// Where the budget's figure came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BudgetSource {
    /// [`ENV_VAR`].
    Environment,
    /// Half of the machine's memory, `total` bytes.
    HalfOfMemory { total: u64 },
    /// [`FALLBACK_BYTES`]: the machine's memory is unknown.
    Fallback,
}

/// How many bytes a single command may set out to allocate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryBudget {
    pub bytes: u64,
    pub source: BudgetSource,
}

impl MemoryBudget {
    /// The budget of this process: [`ENV_VAR`] when set, else half of the machine's
    /// memory, else [`FALLBACK_BYTES`]. An unreadable value of [`ENV_VAR`] is an error
    /// naming it, not a silent default. Worked out once per process (loaders ask for it
    /// per file).
    pub fn get() -> Result<Self, String> {
        static BUDGET: std::sync::OnceLock<Result<MemoryBudget, String>> = std::sync::OnceLock::new();
        BUDGET
            .get_or_init(|| {
                let var = std::env::var(ENV_VAR).ok();
                let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
                Self::from_sources(var.as_deref(), meminfo.as_deref())
            })
            .clone()
    }

    /// The budget from the variable's value (if set) and the text of `/proc/meminfo` (if
    /// readable).
    pub fn from_sources(var: Option<&str>, meminfo: Option<&str>) -> Result<Self, String> {
        if let Some(v) = var.map(str::trim).filter(|v| !v.is_empty()) {
            return match parse_bytes(v) {
                Some(0) => Err(format!("{ENV_VAR}={v}: the memory budget must be more than 0 bytes")),
                Some(bytes) => Ok(MemoryBudget { bytes, source: BudgetSource::Environment }),
                None => Err(format!(
                    "{ENV_VAR}={v}: expected a number of bytes, or a number with a K, M, G or T suffix (e.g. 8G)"
                )),
            };
        }
        match meminfo.and_then(mem_total) {
            Some(total) => Ok(MemoryBudget { bytes: total / 2, source: BudgetSource::HalfOfMemory { total } }),
            None => Ok(MemoryBudget { bytes: FALLBACK_BYTES, source: BudgetSource::Fallback }),
        }
    }

    /// `Ok` when `needed` bytes fit the budget; else a message saying what (`what`) would
    /// need how much and what the budget is. `None` stands for a size too large to count
    /// (an overflow of the arithmetic that led to it).
    pub fn check(&self, what: &str, needed: Option<u64>) -> Result<(), String> {
        match needed {
            Some(n) if n <= self.bytes => Ok(()),
            Some(n) => Err(format!("{what} would need {}, more than the memory budget of {self}", format_bytes(n))),
            None => Err(format!("{what} would need more than 16 EiB, more than the memory budget of {self}")),
        }
    }
}

impl std::fmt::Display for MemoryBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let b = format_bytes(self.bytes);
        match self.source {
            BudgetSource::Environment => write!(f, "{b} (set by {ENV_VAR})"),
            BudgetSource::HalfOfMemory { total } => {
                write!(f, "{b} (half of this machine's {}; {ENV_VAR} sets another)", format_bytes(total))
            }
            BudgetSource::Fallback => write!(f, "{b} (the machine's memory is unknown; {ENV_VAR} sets another)"),
        }
    }
}

/// The budget of this process in bytes ([`MemoryBudget::get`]).
pub fn memory_budget() -> Result<u64, String> {
    MemoryBudget::get().map(|b| b.bytes)
}

/// `MemTotal` of a `/proc/meminfo` text, in bytes.
fn mem_total(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let mut words = line["MemTotal:".len()..].split_whitespace();
    let n: u64 = words.next()?.parse().ok()?;
    let unit = match words.next() {
        None => 1,
        Some(u) if u.eq_ignore_ascii_case("kb") => 1024,
        Some(_) => return None,
    };
    n.checked_mul(unit).filter(|&b| b > 0)
}

/// A byte count: digits (a decimal fraction too) with an optional binary suffix `K`, `M`,
/// `G` or `T` (`KiB`, `KB` … alike). `None` for anything else or a count beyond `u64`.
pub fn parse_bytes(text: &str) -> Option<u64> {
    let t = text.trim();
    let digits_end = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (number, suffix) = t.split_at(digits_end);
    let shift = match suffix.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        "T" | "TB" | "TIB" => 40,
        _ => return None,
    };
    if number.is_empty() {
        return None;
    }
    if let Ok(n) = number.parse::<u64>() {
        return n.checked_mul(1u64 << shift);
    }
    let x: f64 = number.parse().ok()?;
    let bytes = x * (1u64 << shift) as f64;
    (bytes.is_finite() && bytes >= 0.0 && bytes < u64::MAX as f64).then_some(bytes.round() as u64)
}

/// Bytes for people: `512 B`, `3.0 KiB`, `9.8 GiB`, `1.2 TiB`.
pub fn format_bytes(bytes: u64) -> String {
    const UNITS: [&str; 6] = ["KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    if bytes < 1024 {
        return format!("{bytes} B");
    }
    let mut v = bytes as f64 / 1024.0;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    format!("{v:.1} {}", UNITS[unit])
}

/// The product of sizes, `None` on overflow (for [`MemoryBudget::check`]).
pub fn checked_product(factors: &[u64]) -> Option<u64> {
    factors.iter().try_fold(1u64, |acc, &f| acc.checked_mul(f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_and_without_suffixes() {
        assert_eq!(parse_bytes("1073741824"), Some(1 << 30));
        assert_eq!(parse_bytes("8G"), Some(8 << 30));
        assert_eq!(parse_bytes("8g"), Some(8 << 30));
        assert_eq!(parse_bytes("512M"), Some(512 << 20));
        assert_eq!(parse_bytes("512MiB"), Some(512 << 20));
        assert_eq!(parse_bytes("1.5G"), Some(3 << 29));
        assert_eq!(parse_bytes(" 2 T "), Some(2 << 40));
        for bad in ["", "G", "lots", "-1G", "1.2.3", "8X", "99999999999999999999999T"] {
            assert_eq!(parse_bytes(bad), None, "{bad}");
        }
    }

    #[test]
    fn the_budget_is_half_the_machine_or_the_variable() {
        let meminfo = "MemTotal:       24576000 kB\nMemFree:         1000 kB\n";
        let b = MemoryBudget::from_sources(None, Some(meminfo)).unwrap();
        assert_eq!(b.bytes, 24576000 * 1024 / 2);
        assert_eq!(b.source, BudgetSource::HalfOfMemory { total: 24576000 * 1024 });
        assert!(b.to_string().contains("half of this machine's 23.4 GiB"), "{b}");
        let b = MemoryBudget::from_sources(Some("2G"), Some(meminfo)).unwrap();
        assert_eq!((b.bytes, b.source), (2 << 30, BudgetSource::Environment));
        assert!(b.to_string().contains(ENV_VAR), "{b}");
        let b = MemoryBudget::from_sources(None, Some("garbage")).unwrap();
        assert_eq!((b.bytes, b.source), (FALLBACK_BYTES, BudgetSource::Fallback));
        for bad in ["lots", "0", "0G"] {
            let e = MemoryBudget::from_sources(Some(bad), Some(meminfo)).unwrap_err();
            assert!(e.contains(ENV_VAR) && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn check_says_what_is_needed_and_what_the_budget_is() {
        let b = MemoryBudget { bytes: 1 << 30, source: BudgetSource::Environment };
        assert!(b.check("x", Some(1 << 30)).is_ok());
        let e = b.check("the mesh", Some(10 << 30)).unwrap_err();
        assert!(e.contains("the mesh would need 10.0 GiB") && e.contains("budget of 1.0 GiB"), "{e}");
        let e = b.check("the grid", checked_product(&[u64::MAX, 2])).unwrap_err();
        assert!(e.contains("more than 16 EiB"), "{e}");
        assert_eq!(format_bytes(512), "512 B");
        assert_eq!(format_bytes(10 * (1 << 30) + (1 << 29)), "10.5 GiB");
    }
}
