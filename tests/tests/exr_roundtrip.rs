//! brume-exr writing and reading: bit-exact round trips, other sample types, atomic
//! replacement, PNG previews, and errors that name the file.

// In a test a panic is how a failure is reported.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};

use brume_exr::{Channel, ExrError, Image, encode_png_preview, read_exr, write_exr, write_png_preview};
use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image as ExrImage, Layer, LayerAttributes, SmallVec, Text, WritableImage as _, f16,
};

/// A small deterministic generator (xorshift64*), so the tests need no `rand`.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    /// Any f32 bit pattern now and then (NaN payloads, infinities, subnormals), else a
    /// radiance-like value.
    fn sample(&mut self) -> f32 {
        let bits = self.next_u64();
        if bits % 7 == 0 {
            f32::from_bits((bits >> 32) as u32)
        } else {
            (bits >> 40) as f32 / 65536.0
        }
    }
}

fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap_or_else(|e| panic!("temp dir: {e}"))
}

/// The names of the files in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{e}"))
        .filter_map(|entry| entry.ok())
        .map(|entry| entry.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn bits(data: &[f32]) -> Vec<u32> {
    data.iter().map(|v| v.to_bits()).collect()
}

/// Writes a random 37 x 23 image with extras to `path` and returns what was written.
fn write_random(path: &Path, seed: u64) -> (Vec<[f32; 4]>, Vec<f32>, Vec<f32>) {
    let (width, height) = (37, 23);
    let mut rng = Rng(seed);
    let rgba: Vec<[f32; 4]> = (0..width * height)
        .map(|_| [rng.sample(), rng.sample(), rng.sample(), rng.sample()])
        .collect();
    let variance: Vec<f32> = (0..width * height).map(|_| rng.sample()).collect();
    let depth: Vec<f32> = (0..width * height).map(|_| rng.sample()).collect();
    write_exr(path, width, height, &rgba, &[("variance.R", &variance), ("aux.depth", &depth)]).unwrap_or_else(|e| panic!("{e}"));
    (rgba, variance, depth)
}

#[test]
fn round_trip_is_bit_exact_with_extra_channels() {
    let dir = temp_dir();
    let path = dir.path().join("round.exr");
    let (rgba, variance, depth) = write_random(&path, 0x9e37_79b9_7f4a_7c15);

    let image = read_exr(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((image.width, image.height), (37, 23));
    assert_eq!(image.source, path);
    assert_eq!(image.channel_names(), ["A", "B", "G", "R", "aux.depth", "variance.R"]);
    for (component, name) in ["R", "G", "B", "A"].into_iter().enumerate() {
        let written: Vec<f32> = rgba.iter().map(|p| p[component]).collect();
        let read = image.channel(name).unwrap_or_else(|| panic!("no {name}"));
        assert_eq!(bits(read), bits(&written), "channel {name}");
    }
    assert_eq!(bits(image.channel("variance.R").unwrap_or_default()), bits(&variance));
    assert_eq!(bits(image.channel("aux.depth").unwrap_or_default()), bits(&depth));
    assert!(image.channel("variance").is_none());

    let rgb = image.rgb().unwrap_or_else(|e| panic!("{e}"));
    for (read, written) in rgb.iter().zip(&rgba) {
        assert_eq!(bits(read), bits(&written[..3]));
    }
    assert_eq!(listing(dir.path()), ["round.exr"], "no temporary file is left behind");
}

#[test]
fn pixel_zero_is_top_left_and_rows_are_contiguous() {
    let dir = temp_dir();
    let path = dir.path().join("order.exr");
    let (width, height) = (4, 3);
    let rgba: Vec<[f32; 4]> = (0..width * height).map(|i| [i as f32, 0.0, 0.0, 1.0]).collect();
    write_exr(&path, width, height, &rgba, &[]).unwrap_or_else(|e| panic!("{e}"));
    // Read back with the exr crate's own pixel API, independent of brume-exr's reader.
    let image = exr::prelude::read_first_flat_layer_from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    let red = image
        .layer_data
        .channel_data
        .list
        .iter()
        .find(|c| c.name.eq("R"))
        .map(|c| c.sample_data.value_by_flat_index(width + 2).to_f32());
    assert_eq!(red, Some((width + 2) as f32), "pixel (x 2, y 1)");
    assert_eq!(image.layer_data.encoding.compression, exr::prelude::Compression::ZIP16);
}

/// Writes an EXR with the exr crate directly: f16, f32 and u32 channels, or two parts.
fn write_with_exr_crate(path: &Path, layers: Vec<Layer<AnyChannels<FlatSamples>>>) {
    let mut list: SmallVec<[Layer<AnyChannels<FlatSamples>>; 2]> = SmallVec::new();
    list.extend(layers);
    ExrImage::from_layers(
        exr::prelude::ImageAttributes::new(exr::prelude::IntegerBounds::from_dimensions((3, 2))),
        list,
    )
    .write()
    .non_parallel()
    .to_file(path)
    .unwrap_or_else(|e| panic!("{e}"));
}

fn layer(name: Option<&str>, channels: Vec<(&str, FlatSamples)>) -> Layer<AnyChannels<FlatSamples>> {
    let list = channels.into_iter().map(|(n, s)| AnyChannel::new(Text::from(n), s)).collect();
    let attributes = match name {
        Some(name) => LayerAttributes::named(Text::from(name)),
        None => LayerAttributes::default(),
    };
    Layer::new((3, 2), attributes, Encoding::UNCOMPRESSED, AnyChannels::sort(list))
}

#[test]
fn f16_and_u32_channels_convert_to_f32() {
    let dir = temp_dir();
    let path = dir.path().join("types.exr");
    let halves = [0.5, -2.0, 65504.0, 0.0, 1.0 / 1024.0, 3.0].map(f16::from_f32).to_vec();
    let counts = vec![0u32, 1, 2, 16_777_216, 7, u32::MAX];
    let floats = vec![1.5f32, 2.5, 3.5, 4.5, 5.5, 6.5];
    write_with_exr_crate(
        &path,
        vec![layer(
            None,
            vec![
                ("Y", FlatSamples::F16(halves)),
                ("id", FlatSamples::U32(counts)),
                ("Z", FlatSamples::F32(floats.clone())),
            ],
        )],
    );
    let image = read_exr(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((image.width, image.height), (3, 2));
    assert_eq!(image.channel_names(), ["Y", "Z", "id"]);
    assert_eq!(image.channel("Y"), Some(&[0.5, -2.0, 65504.0, 0.0, 1.0 / 1024.0, 3.0][..]));
    assert_eq!(image.channel("Z"), Some(&floats[..]));
    assert_eq!(image.channel("id"), Some(&[0.0, 1.0, 2.0, 16_777_216.0, 7.0, u32::MAX as f32][..]));
    // No R, G, B: rgb() falls back to luminance.
    let rgb = image.rgb().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(rgb[1], [-2.0; 3]);
}

#[test]
fn multi_part_files_prefix_channels_with_the_part_name() {
    let dir = temp_dir();
    let path = dir.path().join("parts.exr");
    let ones = || FlatSamples::F32(vec![1.0; 6]);
    let twos = || FlatSamples::F32(vec![2.0; 6]);
    write_with_exr_crate(
        &path,
        vec![
            layer(Some("beauty"), vec![("R", ones()), ("G", ones()), ("B", ones())]),
            layer(Some("normal"), vec![("X", twos())]),
        ],
    );
    let image = read_exr(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(image.channel_names(), ["beauty.B", "beauty.G", "beauty.R", "normal.X"]);
    // The one layer with R, G and B is the colour.
    let rgb = image.rgb().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(rgb, vec![[1.0; 3]; 6]);
}

#[test]
fn rgb_without_colour_channels_names_the_file() {
    let image = Image {
        source: PathBuf::from("renders/normals.exr"),
        width: 1,
        height: 1,
        channels: vec![Channel {
            name: "N.X".to_owned(),
            data: vec![0.0],
        }],
    };
    let error = image.rgb().err().map(|e| e.to_string()).unwrap_or_default();
    assert!(error.contains("renders/normals.exr") && error.contains("N.X"), "{error}");
    assert!(matches!(image.rgb(), Err(ExrError::MissingChannels { .. })));

    // Two layers that both have R, G, B: ambiguous, so no colour either.
    let plane = |name: &str| Channel {
        name: name.to_owned(),
        data: vec![0.0],
    };
    let ambiguous = Image {
        channels: ["a.B", "a.G", "a.R", "b.B", "b.G", "b.R"].map(plane).to_vec(),
        ..image
    };
    assert!(ambiguous.rgb().is_err());
}

#[test]
fn a_failed_write_leaves_the_old_file_intact() {
    let dir = temp_dir();
    let path = dir.path().join("keep.exr");
    write_random(&path, 1);
    let before = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    let good = vec![[1.0f32; 4]; 6];
    let short = vec![0.0f32; 5];

    let attempts: Vec<(&str, Result<(), ExrError>)> = vec![
        ("rgba too short", write_exr(&path, 3, 2, &good[..5], &[])),
        ("extra too short", write_exr(&path, 3, 2, &good, &[("v.R", &short)])),
        ("extra named R", write_exr(&path, 3, 2, &good, &[("R", &[0.0; 6])])),
        (
            "duplicate extra",
            write_exr(&path, 3, 2, &good, &[("v.R", &[0.0; 6]), ("v.R", &[0.0; 6])]),
        ),
        ("empty extra name", write_exr(&path, 3, 2, &good, &[("", &[0.0; 6])])),
        ("non-Latin-1 name", write_exr(&path, 3, 2, &good, &[("dichte.\u{3c3}", &[0.0; 6])])),
        ("zero width", write_exr(&path, 0, 2, &[], &[])),
    ];
    for (what, result) in attempts {
        let message = match result {
            Ok(()) => panic!("{what}: the write succeeded"),
            Err(error) => error.to_string(),
        };
        assert!(message.contains("keep.exr"), "{what}: {message}");
        assert_eq!(std::fs::read(&path).unwrap_or_default(), before, "{what}: file changed");
    }
    assert_eq!(listing(dir.path()), ["keep.exr"], "no temporary file is left behind");
}

#[test]
fn a_failed_rename_removes_its_temporary_file() {
    let dir = temp_dir();
    // The destination is a non-empty folder: the temporary file is written, the rename fails.
    let target = dir.path().join("taken.exr");
    std::fs::create_dir(&target).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(target.join("inside"), b"x").unwrap_or_else(|e| panic!("{e}"));
    let error = write_exr(&target, 1, 1, &[[0.0; 4]], &[])
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(error.contains("taken.exr"), "{error}");
    assert_eq!(listing(dir.path()), ["taken.exr"]);
    assert_eq!(listing(&target), ["inside"]);

    // A folder that does not exist: an error naming the file, nothing created.
    let missing = dir.path().join("no/such/dir/out.exr");
    let error = write_exr(&missing, 1, 1, &[[0.0; 4]], &[])
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(error.contains("out.exr"), "{error}");
}

#[test]
fn a_successful_write_replaces_the_old_file_whole() {
    let dir = temp_dir();
    let path = dir.path().join("replace.exr");
    write_random(&path, 2);
    let (rgba, _, _) = write_random(&path, 3);
    let image = read_exr(&path).unwrap_or_else(|e| panic!("{e}"));
    let red: Vec<f32> = rgba.iter().map(|p| p[0]).collect();
    assert_eq!(bits(image.channel("R").unwrap_or_default()), bits(&red));
    assert_eq!(listing(dir.path()), ["replace.exr"]);
}

fn read_error(path: &Path) -> String {
    match read_exr(path) {
        Ok(_) => panic!("{} read without error", path.display()),
        Err(error) => error.to_string(),
    }
}

#[test]
fn unreadable_and_truncated_files_are_errors_naming_them() {
    let dir = temp_dir();
    let missing = dir.path().join("missing.exr");
    assert!(read_error(&missing).contains("missing.exr"));

    let folder = dir.path().join("folder.exr");
    std::fs::create_dir(&folder).unwrap_or_else(|e| panic!("{e}"));
    assert!(read_error(&folder).contains("folder.exr"));

    let good = dir.path().join("good.exr");
    write_random(&good, 4);
    let bytes = std::fs::read(&good).unwrap_or_else(|e| panic!("{e}"));
    for keep in [0, 3, 4, 20, 100, bytes.len() / 2, bytes.len() - 1] {
        let truncated = dir.path().join(format!("truncated_{keep}.exr"));
        std::fs::write(&truncated, &bytes[..keep]).unwrap_or_else(|e| panic!("{e}"));
        let message = read_error(&truncated);
        assert!(message.contains(&format!("truncated_{keep}.exr")), "{message}");
    }

    // The output policy will not write a PNG named .exr; write its bytes by hand.
    let png = dir.path().join("really_a_png.exr");
    assert!(write_png_preview(&png, 2, 2, &[[0.5; 3]; 4], 0.0).is_err());
    let bytes = encode_png_preview(&png, 2, 2, &[[0.5; 3]; 4], 0.0).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(&png, bytes).unwrap_or_else(|e| panic!("{e}"));
    assert!(read_error(&png).contains("really_a_png.exr"));
}

#[test]
fn corrupted_files_never_panic() {
    let dir = temp_dir();
    let good = dir.path().join("seed.exr");
    write_random(&good, 5);
    let bytes = std::fs::read(&good).unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("mutant.exr");
    let mut rng = Rng(0x5eed);
    for round in 0..300 {
        let mut mutant = bytes.clone();
        for _ in 0..1 + rng.below(8) {
            let at = rng.below(mutant.len());
            mutant[at] = rng.next_u64() as u8;
        }
        if round % 5 == 0 {
            mutant.truncate(rng.below(mutant.len()));
        }
        std::fs::write(&path, &mutant).unwrap_or_else(|e| panic!("{e}"));
        // Either outcome is fine; a panic fails the test.
        if let Err(error) = read_exr(&path) {
            assert!(error.to_string().contains("mutant.exr"), "{error}");
        }
    }
}

/// Decodes an 8-bit RGB PNG with the png crate.
fn decode_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{e}"));
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{e}"));
    let mut pixels = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader.next_frame(&mut pixels).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((info.color_type, info.bit_depth), (png::ColorType::Rgb, png::BitDepth::Eight));
    pixels.truncate(info.buffer_size());
    (info.width, info.height, pixels)
}

#[test]
fn png_preview_tone_maps_and_marks_non_finite_pixels() {
    let dir = temp_dir();
    let path = dir.path().join("preview.png");
    let rgb = [[0.0, 0.18, 1.0], [0.09, 4.0, -1.0], [f32::NAN, 0.0, 0.0], [0.0, f32::INFINITY, 0.0]];
    // Exposure +1 doubles: 0.09 -> 0.18 (sRGB 118), 0.18 -> 0.36 (sRGB 162), 1 and 4 clip.
    write_png_preview(&path, 2, 2, &rgb, 1.0).unwrap_or_else(|e| panic!("{e}"));
    let (width, height, pixels) = decode_png(&path);
    assert_eq!((width, height), (2, 2));
    assert_eq!(&pixels[0..3], &[0, 162, 255]);
    assert_eq!(&pixels[3..6], &[118, 255, 0]);
    assert_eq!(&pixels[6..9], &brume_exr::MAGENTA);
    assert_eq!(&pixels[9..12], &brume_exr::MAGENTA);
    assert_eq!(listing(dir.path()), ["preview.png"]);

    // Bad arguments leave the existing preview as it was.
    let before = std::fs::read(&path).unwrap_or_default();
    for result in [
        write_png_preview(&path, 2, 2, &rgb[..3], 0.0),
        write_png_preview(&path, 2, 2, &rgb, f32::NAN),
        write_png_preview(&path, 0, 0, &[], 0.0),
    ] {
        let message = result.err().map(|e| e.to_string()).unwrap_or_default();
        assert!(message.contains("preview.png"), "{message}");
        assert_eq!(std::fs::read(&path).unwrap_or_default(), before);
    }
    assert_eq!(listing(dir.path()), ["preview.png"]);
}
