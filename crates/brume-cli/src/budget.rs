//! The memory budget (`--max-memory`): every allocation whose size comes from an input (a
//! film's width × height, an EXR header's data window, a thread count) is checked against it
//! before anything is allocated, so a file or a flag that asks for too much is an error that
//! says how much was asked and why, never an abort.
//!
//! The default is half of the machine's physical memory (`MemTotal` in `/proc/meminfo`;
//! 8 GiB where that cannot be read): a render that needs more than that would swap or be
//! killed, and a header that claims more is much more likely a lie than a real image.

/// Bytes in a GiB.
const GIB: u64 = 1 << 30;

/// The fallback when the physical memory cannot be read.
const FALLBACK_BYTES: u64 = 8 * GIB;

/// A memory budget in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Budget {
    /// The most bytes one request may take.
    pub bytes: u64,
    /// Where the figure came from, for messages ("--max-memory", "half of physical memory").
    pub source: &'static str,
}

impl Budget {
    /// `--max-memory` if given, else half of physical memory.
    pub fn from_flag(flag: Option<&str>) -> Result<Self, String> {
        match flag {
            Some(text) => Ok(Self {
                bytes: parse_bytes(text)?,
                source: "--max-memory",
            }),
            None => Ok(Self {
                bytes: physical_memory_bytes().map_or(FALLBACK_BYTES, |b| b / 2),
                source: "the default --max-memory (half of physical memory)",
            }),
        }
    }

    /// Checks that `what` may take `bytes` (`None`: the size overflowed u64).
    pub fn check(&self, what: &str, bytes: Option<u64>) -> Result<(), String> {
        match bytes {
            Some(b) if b <= self.bytes => Ok(()),
            Some(b) => Err(format!(
                "{what} needs {} but {} allows {}",
                human(b),
                self.source,
                human(self.bytes)
            )),
            None => Err(format!("{what} needs more than 2^64 bytes")),
        }
    }
}

/// Parses `123`, `64K`, `512M`, `8G`, `1T` (binary multiples; an optional `B`/`iB` suffix).
pub fn parse_bytes(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let upper = t.to_ascii_uppercase();
    let stem = upper.strip_suffix("IB").or_else(|| upper.strip_suffix('B')).unwrap_or(&upper);
    let (digits, shift) = match stem.chars().last() {
        Some('K') => (&stem[..stem.len() - 1], 10),
        Some('M') => (&stem[..stem.len() - 1], 20),
        Some('G') => (&stem[..stem.len() - 1], 30),
        Some('T') => (&stem[..stem.len() - 1], 40),
        _ => (stem, 0),
    };
    let bad = || format!("--max-memory: expected a size such as 512M, 8G or 1073741824, got {text:?}");
    let value: f64 = digits.trim().parse().map_err(|_| bad())?;
    let bytes = value * (1u64 << shift) as f64;
    if !(bytes.is_finite() && bytes >= 1.0 && bytes < u64::MAX as f64) {
        return Err(bad());
    }
    Ok(bytes as u64)
}

/// `MemTotal` of `/proc/meminfo`, in bytes (Linux only).
pub fn physical_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    text.lines().find_map(|line| {
        let rest = line.strip_prefix("MemTotal:")?;
        let kb: u64 = rest.trim().trim_end_matches("kB").trim().parse().ok()?;
        kb.checked_mul(1024)
    })
}

/// A byte count for messages: `14.4 GB (14400000000 bytes)`.
pub fn human(bytes: u64) -> String {
    let b = bytes as f64;
    let (value, unit) = if b >= 1e12 {
        (b / 1e12, "TB")
    } else if b >= 1e9 {
        (b / 1e9, "GB")
    } else if b >= 1e6 {
        (b / 1e6, "MB")
    } else {
        (b / 1e3, "kB")
    };
    format!("{value:.1} {unit} ({bytes} bytes)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_bytes("1024"), Ok(1024));
        assert_eq!(parse_bytes("64K"), Ok(64 << 10));
        assert_eq!(parse_bytes("512m"), Ok(512 << 20));
        assert_eq!(parse_bytes("8GiB"), Ok(8 << 30));
        assert_eq!(parse_bytes("1.5G"), Ok(3 << 29));
        for bad in ["", "G", "-1G", "nan", "1e40", "0", "12X"] {
            assert!(parse_bytes(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn check_names_the_request_and_the_budget() {
        let budget = Budget {
            bytes: 1000,
            source: "--max-memory",
        };
        assert!(budget.check("the film", Some(1000)).is_ok());
        let err = budget.check("the film", Some(1001)).unwrap_err();
        assert!(
            err.contains("the film") && err.contains("1001 bytes") && err.contains("--max-memory"),
            "{err}"
        );
        assert!(budget.check("the film", None).is_err());
    }
}
