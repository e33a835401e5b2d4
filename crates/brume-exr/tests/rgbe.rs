//! The Radiance RGBE (`.hdr`) reader: pixel values by the format's definition, the three
//! scanline encodings agreeing, and hostile files refused with the file named, never a
//! panic or an allocation the file cannot back.

use std::path::Path;

use brume_exr::{ExrError, decode_rgbe};

const LIMIT: u64 = 1 << 30;

fn header(width: usize, height: usize) -> Vec<u8> {
    format!("#?RADIANCE\n# made by a test\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=2.0\n\n-Y {height} +X {width}\n").into_bytes()
}

/// A deterministic pixel pattern with runs in it (so RLE has something to compress).
fn pattern(width: usize, height: usize) -> Vec<[u8; 4]> {
    (0..width * height)
        .map(|i| {
            let (x, y) = (i % width, i / width);
            if x % 7 < 3 {
                [200, 100, 50, 128]
            } else if y % 2 == 0 {
                [0, 0, 0, 0]
            } else {
                [(x * 13 % 256) as u8, (y * 7 % 256) as u8, 255, (120 + x % 20) as u8]
            }
        })
        .collect()
}

fn flat(width: usize, height: usize, pixels: &[[u8; 4]]) -> Vec<u8> {
    let mut bytes = header(width, height);
    pixels.iter().for_each(|p| bytes.extend_from_slice(p));
    bytes
}

/// Per-component RLE, written as a straightforward encoder: runs of >= 3 equal bytes as
/// runs, the rest as literals, at most 127 per packet.
fn rle(width: usize, height: usize, pixels: &[[u8; 4]]) -> Vec<u8> {
    let mut bytes = header(width, height);
    for row in pixels.chunks(width) {
        bytes.extend_from_slice(&[2, 2, (width >> 8) as u8, (width & 0xff) as u8]);
        for c in 0..4 {
            let line: Vec<u8> = row.iter().map(|p| p[c]).collect();
            let mut x = 0;
            while x < width {
                let mut run = 1;
                while x + run < width && run < 127 && line[x + run] == line[x] {
                    run += 1;
                }
                if run >= 3 {
                    bytes.extend_from_slice(&[128 + run as u8, line[x]]);
                    x += run;
                } else {
                    let start = x;
                    while x < width && x - start < 127 {
                        if x + 2 < width && line[x] == line[x + 1] && line[x] == line[x + 2] {
                            break;
                        }
                        x += 1;
                    }
                    bytes.push((x - start) as u8);
                    bytes.extend_from_slice(&line[start..x]);
                }
            }
        }
    }
    bytes
}

/// Old-style RLE: a pixel followed by `1, 1, 1, n` markers repeating it.
fn old_rle(width: usize, height: usize, pixels: &[[u8; 4]]) -> Vec<u8> {
    let mut bytes = header(width, height);
    for row in pixels.chunks(width) {
        let mut x = 0;
        while x < width {
            bytes.extend_from_slice(&row[x]);
            let mut run = 0;
            while x + 1 + run < width && run < 255 && row[x + 1 + run] == row[x] {
                run += 1;
            }
            if run > 0 {
                bytes.extend_from_slice(&[1, 1, 1, run as u8]);
            }
            x += 1 + run;
        }
    }
    bytes
}

fn expected(p: [u8; 4]) -> [f32; 3] {
    if p[3] == 0 {
        return [0.0; 3];
    }
    let scale = 2f64.powi(i32::from(p[3]) - 136);
    [p[0], p[1], p[2]].map(|c| (f64::from(c) * scale) as f32)
}

#[test]
fn the_three_encodings_decode_to_the_format_definition() {
    let (width, height) = (40, 6);
    let pixels = pattern(width, height);
    for (name, bytes) in [
        ("flat", flat(width, height, &pixels)),
        ("rle", rle(width, height, &pixels)),
        ("old_rle", old_rle(width, height, &pixels)),
    ] {
        let image = decode_rgbe(Path::new("sky.hdr"), &bytes, LIMIT).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((image.width, image.height), (width, height), "{name}");
        let rgb = image.rgb().expect("rgb");
        for (i, (got, p)) in rgb.iter().zip(&pixels).enumerate() {
            assert_eq!(*got, expected(*p), "{name}: pixel {i}");
        }
    }
    // 200 · 2^(128 − 136) = 0.78125 exactly; EXPOSURE is ignored.
    let image = decode_rgbe(Path::new("a.hdr"), &flat(1, 1, &[[200, 100, 50, 128]]), LIMIT).expect("decode");
    assert_eq!(image.rgb().expect("rgb")[0], [0.78125, 0.390625, 0.1953125]);
}

fn message(bytes: &[u8]) -> String {
    match decode_rgbe(Path::new("hostile.hdr"), bytes, LIMIT) {
        Ok(image) => format!("decoded {} x {}", image.width, image.height),
        Err(e) => e.to_string(),
    }
}

#[test]
fn hostile_files_are_refused_naming_the_file() {
    let (width, height) = (16, 4);
    let pixels = pattern(width, height);
    let good = rle(width, height, &pixels);

    let m = message(b"P6\n1 1\n255\n\0\0\0");
    assert!(m.contains("hostile.hdr") && m.contains("#?RADIANCE"), "{m}");
    let m = message(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n");
    assert!(m.contains("hostile.hdr") && m.contains("blank line"), "{m}");
    let m = message(b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 1\n\0\0\0\0");
    assert!(m.contains("hostile.hdr") && m.contains("xyze"), "{m}");
    let m = message(b"#?RADIANCE\n\n+Y 1 +X 1\n\0\0\0\0");
    assert!(m.contains("orientation"), "{m}");
    let m = message(b"#?RADIANCE\n\n-Y 1 +X -3\n\0\0\0\0");
    assert!(m.contains("resolution line"), "{m}");

    // A header that lies about its size: refused before any pixel buffer exists.
    let m = message(b"#?RADIANCE\n\n-Y 4000000000 +X 4000000000\n\0\0\0\0");
    assert!(matches!(
        decode_rgbe(Path::new("hostile.hdr"), b"#?RADIANCE\n\n-Y 4000000000 +X 4000000000\n", LIMIT),
        Err(ExrError::TooLarge { .. })
    ));
    assert!(m.contains("hostile.hdr") && m.contains("memory limit"), "{m}");

    // Truncated anywhere in the pixels: an error naming the scanline, never a panic.
    let header_len = header(width, height).len();
    for cut in header_len..good.len() {
        let m = message(&good[..cut]);
        assert!(m.contains("hostile.hdr") && m.contains("scanline"), "cut at {cut}: {m}");
    }

    // Nine consecutive old-style run markers (the multiplier would overflow 64 bits).
    let mut bytes = header(300, 1);
    bytes.extend_from_slice(&[10, 10, 10, 130]);
    (0..9).for_each(|_| bytes.extend_from_slice(&[1, 1, 1, 0]));
    let m = message(&bytes);
    assert!(m.contains("run markers"), "{m}");

    // A run-length scanline that claims another width, and runs past the row.
    let mut bytes = header(16, 1);
    bytes.extend_from_slice(&[2, 2, 0, 17]);
    assert!(message(&bytes).contains("17 pixels"), "{}", message(&bytes));
    let mut bytes = header(16, 1);
    bytes.extend_from_slice(&[2, 2, 0, 16, 128 + 17, 5]);
    assert!(message(&bytes).contains("overflows"), "{}", message(&bytes));
}

/// Every single-byte corruption and a stream of random multi-byte ones of valid files (all
/// three encodings) decode or fail with an error; none panics. Deterministic.
#[test]
fn corrupted_files_never_panic() {
    let (width, height) = (24, 3);
    let pixels = pattern(width, height);
    let mut state: u64 = 0x2026_1216;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut cases = 0;
    for good in [
        flat(width, height, &pixels),
        rle(width, height, &pixels),
        old_rle(width, height, &pixels),
    ] {
        for at in 0..good.len() {
            for value in [0u8, 1, 2, 127, 128, 255] {
                let mut bytes = good.clone();
                bytes[at] = value;
                let _ = decode_rgbe(Path::new("fuzz.hdr"), &bytes, LIMIT);
                cases += 1;
            }
        }
        for _ in 0..2000 {
            let mut bytes = good.clone();
            for _ in 0..1 + next() % 6 {
                let at = (next() % bytes.len() as u64) as usize;
                bytes[at] = next() as u8;
            }
            let cut = bytes.len() - (next() % 8) as usize;
            let _ = decode_rgbe(Path::new("fuzz.hdr"), &bytes[..cut], LIMIT);
            cases += 1;
        }
    }
    assert!(cases > 6000);
}
