//! Reading is bounded: only regular files, never more than their size, and a header's
//! claimed size is checked against the memory limit before anything is allocated.

use std::path::{Path, PathBuf};

use brume_exr::{ExrError, read_exr, read_exr_header, read_exr_limited};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("read_limits");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir.join(name)
}

/// A 16x8 RGBA image with three variance channels, as `brume render --variance` writes.
fn small(name: &str) -> PathBuf {
    let path = scratch(name);
    let rgba: Vec<[f32; 4]> = (0..128).map(|i| [i as f32, 0.5, 0.25, 1.0]).collect();
    let var = vec![0.01f32; 128];
    brume_exr::write_exr(
        &path,
        16,
        8,
        &rgba,
        &[("variance.R", &var), ("variance.G", &var), ("variance.B", &var)],
    )
    .expect("write");
    path
}

/// The offset of the value of the attribute `name` of type `kind` (after its i32 size).
fn attribute_value(bytes: &[u8], name: &str, kind: &str) -> usize {
    let key = format!("{name}\0{kind}\0");
    bytes.windows(key.len()).position(|w| w == key.as_bytes()).expect("attribute") + key.len() + 4
}

/// Overwrites the dataWindow attribute's four i32 (xmin, ymin, xmax, ymax), and the
/// chunkCount attribute to agree with it (ZIP16: 16 lines a chunk), so that the lie is
/// consistent and only the size check can catch it.
fn patch_window(path: &Path, window: [i32; 4]) {
    let mut bytes = std::fs::read(path).expect("read");
    let at = attribute_value(&bytes, "dataWindow", "box2i");
    for (i, v) in window.iter().enumerate() {
        bytes[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
    let lines = (i64::from(window[3]) - i64::from(window[1])).abs() + 1;
    let chunks = i32::try_from((lines + 15) / 16).unwrap_or(i32::MAX);
    let at = attribute_value(&bytes, "chunkCount", "int");
    bytes[at..at + 4].copy_from_slice(&chunks.to_le_bytes());
    std::fs::write(path, bytes).expect("write");
}

#[test]
fn the_header_reports_size_channels_and_an_exact_bound() {
    let path = small("header.exr");
    let header = read_exr_header(&path).expect("header");
    assert_eq!((header.width, header.height), (16, 8));
    assert_eq!(header.channels, ["A", "B", "G", "R", "variance.B", "variance.G", "variance.R"]);
    assert!(header.has_channel("variance.G") && !header.has_channel("Y"));
    let file_len = std::fs::metadata(&path).expect("metadata").len();
    assert_eq!(header.file_bytes, file_len);
    // At least the file and the decoded f32 samples.
    assert!(header.decode_bytes >= file_len + 7 * 128 * 4, "{header:?}");
    // The limit is exactly the bound: at it the file reads, one byte below it does not.
    let image = read_exr_limited(&path, header.decode_bytes).expect("read at the bound");
    assert_eq!(image.channel("variance.B").map(<[f32]>::len), Some(128));
    let below = read_exr_limited(&path, header.decode_bytes - 1);
    assert!(
        matches!(below, Err(ExrError::TooLarge { needed, limit, .. }) if needed == header.decode_bytes && limit + 1 == needed),
        "{below:?}"
    );
    // A limit below the file's own size refuses before reading it.
    let err = read_exr_limited(&path, 100).expect_err("tiny limit");
    assert!(err.to_string().contains("the file itself"), "{err}");
}

#[test]
fn a_header_claiming_60000_squared_is_refused_before_allocating() {
    let path = small("claims_60000.exr");
    patch_window(&path, [0, 0, 59_999, 59_999]);
    let header = read_exr_header(&path).expect("the header itself is valid");
    assert_eq!((header.width, header.height), (60_000, 60_000));
    // 7 f32 channels: 100.8 GB of samples alone.
    assert!(header.decode_bytes >= 60_000 * 60_000 * 28, "{header:?}");
    for limit in [64 << 20, brume_exr::DEFAULT_MAX_BYTES] {
        let err = read_exr_limited(&path, limit).expect_err("over the limit");
        let text = err.to_string();
        assert!(matches!(err, ExrError::TooLarge { .. }), "{text}");
        assert!(
            text.contains("claims_60000.exr") && text.contains("60000 x 60000 data window with 7 channels"),
            "{text}"
        );
        assert!(
            text.contains("needs 100.9 GB") && text.contains("over the memory limit of"),
            "{text}"
        );
    }
    assert!(matches!(read_exr(&path), Err(ExrError::TooLarge { .. })));
}

#[test]
fn lying_windows_are_errors_not_panics() {
    // Negative, shifted, inverted, at and beyond the exr crate's ±2^30 bound, i32 extremes,
    // and a larger window under the limit whose chunks are missing.
    let windows = [
        [-5, 0, 15, 7],
        [-100_000, -100_000, 15, 7],
        [0, 0, -1, 7],
        [15, 7, 0, 0],
        [0, 0, (1 << 30) - 2, 7],
        [0, 0, 1 << 30, 1 << 30],
        [-(1 << 30) + 1, 0, 15, 7],
        [i32::MIN, i32::MIN, i32::MAX, i32::MAX],
        [0, 0, i32::MAX, 0],
        [0, 0, 255, 255],
        [1, 1, 16, 8],
    ];
    for (i, window) in windows.into_iter().enumerate() {
        let path = small(&format!("window{i}.exr"));
        patch_window(&path, window);
        let result = read_exr_limited(&path, 64 << 20);
        eprintln!("{window:?}: {result:?}");
        // 16 x 8 samples do not fill any other window; [15, 7, 0, 0] (min and max swapped,
        // which the exr crate sorts) and [1, 1, 16, 8] are the same size.
        if i == 3 || i == 10 {
            assert!(result.is_ok(), "{result:?}");
        } else {
            let err = result.expect_err("a window the data does not fill");
            assert!(err.to_string().contains(&format!("window{i}.exr")), "{err}");
        }
    }
}

#[test]
fn paths_that_are_not_regular_files_are_refused_without_reading() {
    let dir = scratch("a_dir.exr");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let err = read_exr(&dir).expect_err("directory");
    assert!(matches!(err, ExrError::NotAFile { .. }), "{err}");
    assert!(err.to_string().contains("a_dir.exr: a directory"), "{err}");
    let err = read_exr_header(&dir).expect_err("directory");
    assert!(matches!(err, ExrError::NotAFile { .. }), "{err}");

    let err = read_exr(Path::new("/dev/zero")).expect_err("/dev/zero");
    assert!(err.to_string().starts_with("/dev/zero: not a regular file"), "{err}");

    // A FIFO: opening it would block until a writer came; it is refused first.
    let fifo = scratch("a_fifo.exr");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    for result in [read_exr(&fifo).map(|_| ()), read_exr_header(&fifo).map(|_| ())] {
        let err = result.expect_err("fifo");
        assert!(matches!(err, ExrError::NotAFile { .. }), "{err}");
    }

    // A symlink to a regular file is followed.
    let target = small("target.exr");
    let link = scratch("link.exr");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    assert_eq!(read_exr(&link).expect("through the link").width, 16);
}

#[test]
fn a_truncated_file_is_an_exr_error() {
    let path = small("truncated.exr");
    let bytes = std::fs::read(&path).expect("read");
    for len in [0, 3, 40, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..len]).expect("write");
        let err = read_exr(&path).expect_err("truncated");
        assert!(matches!(err, ExrError::Exr { .. }), "{len}: {err}");
    }
}
