//! Frame patterns (issue 14): a path may hold one run of `#`, replaced by the frame number
//! zero-padded to the run's length (`smoke_####.vdb` at frame 12 is `smoke_0012.vdb`; a
//! number with more digits than the run is written in full).

use std::path::Path;

/// Where a path's run of `#` lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FramePattern {
    /// Byte offset of the run's first `#`.
    pub start: usize,
    /// Length of the run.
    pub len: usize,
}

/// The one `#` run of `path`: `Ok(None)` without any `#`, `Err(n)` with `n` > 1 runs.
pub fn find_pattern(path: &str) -> Result<Option<FramePattern>, usize> {
    let bytes = path.as_bytes();
    let mut runs = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'#' {
            let start = i;
            while i < bytes.len() && bytes[i] == b'#' {
                i += 1;
            }
            runs.push(FramePattern { start, len: i - start });
        } else {
            i += 1;
        }
    }
    match runs.as_slice() {
        [] => Ok(None),
        [one] => Ok(Some(*one)),
        many => Err(many.len()),
    }
}

impl FramePattern {
    /// `path` (the text the pattern was found in) with the run replaced by `frame`.
    pub fn substitute(&self, path: &str, frame: u64) -> String {
        format!(
            "{}{:0width$}{}",
            &path[..self.start],
            frame,
            &path[self.start + self.len..],
            width = self.len
        )
    }

    /// The frames whose files are present in `base` for the pattern `path` (relative to
    /// `base`), ascending: the names of the pattern's folder made of the text before the
    /// run, digits, and the text after it. At most `limit` are returned (the listing stops
    /// reading the folder after 100,000 entries).
    pub fn present(&self, base: &Path, path: &str, limit: usize) -> Vec<u64> {
        let (before, after) = (&path[..self.start], &path[self.start + self.len..]);
        // The run must lie in the file name: a `#` in a folder name matches nothing here.
        if after.contains('/') || after.contains(std::path::MAIN_SEPARATOR) {
            return Vec::new();
        }
        let (folder, prefix) = match before.rfind(['/', std::path::MAIN_SEPARATOR]) {
            Some(slash) => (base.join(&before[..slash]), &before[slash + 1..]),
            None => (base.to_path_buf(), before),
        };
        let folder = if folder.as_os_str().is_empty() {
            Path::new(".").to_path_buf()
        } else {
            folder
        };
        let Ok(entries) = std::fs::read_dir(folder) else {
            return Vec::new();
        };
        let mut frames: Vec<u64> = entries
            .take(100_000)
            .filter_map(|entry| {
                let name = entry.ok()?.file_name().into_string().ok()?;
                let digits = name.strip_prefix(prefix)?.strip_suffix(after)?;
                let all_digits = !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit());
                // The frame's own spelling: padded to the run, or longer without padding.
                let frame: u64 = digits.parse().ok().filter(|_| all_digits)?;
                (format!("{:0width$}", frame, width = self.len) == digits).then_some(frame)
            })
            .collect();
        frames.sort_unstable();
        frames.truncate(limit);
        frames
    }
}

/// `frames` as ranges, e.g. "frames present: 1-12, 15"; "no frame file present" when empty.
pub fn describe_present(frames: &[u64]) -> String {
    if frames.is_empty() {
        return "no frame file of the pattern is present".to_owned();
    }
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let mut j = i;
        while j + 1 < frames.len() && frames[j + 1] == frames[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            frames[i].to_string()
        } else {
            format!("{}-{}", frames[i], frames[j])
        });
        i = j + 1;
    }
    const SHOWN: usize = 8;
    let more = parts.len().saturating_sub(SHOWN);
    parts.truncate(SHOWN);
    let mut text = format!("frames present: {}", parts.join(", "));
    if more > 0 {
        text.push_str(&format!(", and {more} more ranges"));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_run_is_replaced_zero_padded() {
        let p = find_pattern("a/smoke_####.vdb").unwrap().unwrap();
        assert_eq!(p.substitute("a/smoke_####.vdb", 12), "a/smoke_0012.vdb");
        assert_eq!(p.substitute("a/smoke_####.vdb", 123_456), "a/smoke_123456.vdb");
        assert_eq!(find_pattern("plain.vdb"), Ok(None));
        assert_eq!(find_pattern("a_##_b_###.vdb"), Err(2));
    }

    #[test]
    fn ranges_are_described() {
        assert_eq!(describe_present(&[1, 2, 3, 7, 9, 10]), "frames present: 1-3, 7, 9-10");
        assert!(describe_present(&[]).starts_with("no frame"));
    }
}
